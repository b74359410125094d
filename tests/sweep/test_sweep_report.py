"""analysis.sweep_report: hand-checked shares, medians and parameter effects on a made-up set of rows, and the
report of a real tiny run."""

import numpy as np
import pandas as pd
import pytest

from analysis import sweep_report as sr


def made_up_rows():
    """4 scenarios x 2 algorithms x 2 followers. Alg 37 beats the proposed law on error only at D factor 2."""
    rows = []
    for s, (d_factor, ev_p, ev_a, er_p, er_a) in enumerate([(0.5, 100, 300, 0.05, 0.20), (0.5, 110, 280, 0.06, 0.15),
                                                            (2.0, 120, 250, 0.05, 0.03), (2.0, 90, 80, 0.05, 0.02)]):
        for alg, ev, er in (("proposed", ev_p, er_p), ("alg37", ev_a, er_a)):
            for f in (1, 2):
                rows.append({"chunk": "n002-c00000", "algorithm": alg, "follower": f, "scenario": s, "seed": s,
                             "n_followers": 2, "edges": 1 + s % 2, "alg37_D_factor": d_factor, "tau": 0.35,
                             "events": ev + (10 if f == 2 else -10), "mean_consensus_error_m": er,
                             "min_inter_event_s": 0.01, "max_inter_event_s": 1.0,
                             "min_inter_event_after_transient_s": 0.02, "max_consensus_error_m": 2 * er})
    return pd.DataFrame(rows)


def test_shares_distributions_and_effects_by_hand():
    ps = sr.per_scenario(made_up_rows())
    assert len(ps) == 8
    p0 = ps[(ps["scenario"] == 0) & (ps["algorithm"] == "proposed")].iloc[0]
    assert p0["total_events"] == 200 and p0["events_per_follower"] == 100 and p0["mean_consensus_error_m"] == 0.05
    comp = sr.comparisons(ps, ["proposed", "alg37"])
    assert comp["proposed_vs_alg37_events"].tolist() == [True, True, True, False]
    assert comp["proposed_vs_alg37_error"].tolist() == [True, True, False, False]
    h2h = sr.head_to_head(comp).set_index("metric")["share"]
    assert (h2h["events"], h2h["error"], h2h["both"]) == (0.75, 0.5, 0.5)
    dist = sr.distribution(ps, ["proposed", "alg37"]).set_index(["algorithm", "metric"])
    assert dist.loc[("proposed", "events_per_follower"), "median"] == 105
    assert dist.loc[("alg37", "mean_consensus_error_m"), "median"] == pytest.approx(0.09)
    params = sr.varied_parameters(ps, {"varied": ["alg37_D_factor"]})
    assert params == ["edges", "alg37_D_factor"]         # tau and N do not vary
    eff = sr.parameter_effects(ps, comp, params, ["proposed", "alg37"])
    d = eff[eff["parameter"] == "alg37_D_factor"].set_index("level")
    assert d.loc[0.5, "share_proposed_vs_alg37_both"] == 1.0 and d.loc[2.0, "share_proposed_vs_alg37_both"] == 0.0
    assert d.loc[2.0, "alg37_mean_consensus_error_m_median"] == pytest.approx(0.025)
    text = "\n".join(sr.answer_on_D(eff))
    assert "holds in most scenarios for D in 0.5 x max |d| and fails for D in 2 x max |d|" in text


def test_many_distinct_values_are_binned_by_quantile():
    v = pd.Series(np.linspace(0, 1, 100))
    lev, order = sr.levels(v)
    assert len(order) == sr.QUANTILE_BINS and lev.nunique() == sr.QUANTILE_BINS
    assert order[0] == pytest.approx(np.median(v[:20]))


def test_report_of_a_tiny_run(tiny_study, tmp_path):
    from etasmc_sitl.sweep.runner import run_sweep

    study, raw = tiny_study
    run_sweep(study, raw, tmp_path / "run", in_process=True, progress=False)
    path = sr.write_report(tmp_path / "run", tmp_path / "report")
    text = path.read_text()
    assert text.startswith("# Sweep report: `tiny`")
    assert "12 scenarios, algorithms: proposed, Alg 37" in text
    assert "the proposed law fires fewer events than Alg 37 in **" in text
    assert "How wrong may Alg 37's D be?" in text and "### Alg 37's D / true max |d|" in text
    h2h = pd.read_csv(tmp_path / "report" / "head_to_head.csv")
    assert set(h2h["metric"]) == {"events", "error", "both"} and h2h["share"].between(0, 1).all()
    assert sr.main([str(tmp_path / "run"), "--out", str(tmp_path / "r2"), "--no-plots"]) == 0
    assert (tmp_path / "r2" / "report.md").exists() and not (tmp_path / "r2" / "distributions.png").exists()
