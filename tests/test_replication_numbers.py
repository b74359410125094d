"""docs/replication.md's numbers against their committed files (issue 23, item 6): each check renders a phrase of
the doc from the file behind it, and the phrase must stand in the doc (whitespace and line breaks aside). A number
changed in the doc, or a file regenerated with other numbers, fails here with the phrase expected and its file.
No flying, no simulation: only committed summaries are read."""

import json
import re
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "replication.md"
EX = ROOT / "analysis" / "examples"
SENS = EX / "sensitivity" / "event_budget.csv"
OBS = EX / "observer_adaptation" / "observer_adaptation.csv"
FAN = EX / "fan_study" / "fan_summary.csv"
LOOP = ROOT / "benchmarks" / "results" / "velocity_loop.json"
FRONTS = EX / "fronts" / "fronts_budget.csv"


def doc_text(path: Path = DOC) -> str:
    return re.sub(r"\s+", " ", path.read_text())


def missing_phrases(name: str, path: Path = DOC) -> list[str]:
    """The phrases of check `name` that the doc at `path` does not contain."""
    text = doc_text(path)
    return [p for p in CHECKS[name]() if re.sub(r"\s+", " ", p) not in text]


def _budgets(measure: str) -> pd.DataFrame:
    b = pd.read_csv(SENS)
    b = b[(b["measure"] == measure) & b["proposed_over_alg37"].notna()]
    return b


def _list(values) -> str:
    v = [f"{x:g}" for x in values]
    return ", ".join(v[:-1]) + " and " + v[-1] if len(v) > 1 else v[0]


def sensitivity_table1_measure() -> list[str]:
    b = _budgets("mean_consensus_error_m")
    r = b["proposed_over_alg37"]
    lower = b[r < 1]["event_budget"]
    return [f"{100 * (r.min() - 1):+.0f} % to {100 * (r.max() - 1):+.0f} % of Alg 37",
            f"lower at {len(lower)} of {len(b)} budgets: {_list(lower)} events"]


def sensitivity_after_5s() -> list[str]:
    b = _budgets("mean_consensus_error_after_5s_m")
    r = b["proposed_over_alg37"]
    low = b[r < 1]
    by = 100 * (1 - r[r < 1])
    return [f"lower at {len(low)} of {len(b)} budgets (by {by.min():.0f}-{by.max():.0f} %, "
            f"{low['event_budget'].min():g}-{low['event_budget'].max():g} events)"]


def _obs() -> pd.DataFrame:
    return pd.read_csv(OBS).set_index("variant")


def observer_range() -> list[str]:
    p = _obs().loc["paper (as printed)"]
    return [f"holds G between {p['G_min']:.2f} and {p['G_max']:.2f} after the 2 s transient"]


def observer_floor_fixed() -> list[str]:
    f = _obs().loc["floor 2 (ours)"]
    return [f"under the floor G never exceeds {f['G_max_from_0s']:.3f} (from t = 0; {f['G_max']:.3f} after 2 s)"]


def observer_constant_beats_adaptive() -> list[str]:
    t = _obs()
    p = t.loc["paper (as printed)"]
    m = t[t.index.str.startswith("paper (as printed): G held at its mean")].iloc[0]
    return [f"(the paper's: {m['mean_consensus_error_after_5s_m']:.4f} against "
            f"{p['mean_consensus_error_after_5s_m']:.4f} m, {m['mean_abs_d_minus_dh_after_2s_m_s']:.3f} against "
            f"{p['mean_abs_d_minus_dh_after_2s_m_s']:.3f} m/s)"]


def observer_table() -> list[str]:
    t = _obs()
    p, f = t.loc["paper (as printed)"], t.loc["floor 2 (ours)"]
    return [f"| `paper` (as printed) | {p['total_events']} / {p['mean_consensus_error_m']:.4f} | "
            f"{p['mean_abs_d_minus_dh_after_2s_m_s']:.3f} /",
            f"| `floor` (gains from max(G, 2); ours) | {f['total_events']} / {f['mean_consensus_error_m']:.4f} | "
            f"{f['mean_abs_d_minus_dh_after_2s_m_s']:.3f} /"]


def observer_error_above_signal() -> list[str]:
    p = _obs().loc["paper (as printed)"]
    s = {ax: round(100 * p[f"share_error_above_signal_{ax}_after_2s"]) for ax in "xyz"}
    return [f"exceeds the signal itself at {s['z']} % of the samples on z ({s['y']} % on y, {s['x']} % on x;"]


def _loop(profile: str) -> dict:
    return json.loads(LOOP.read_text())["flights"]["medians"][f"paper_experiment/{profile}/speed 1"]


def flight_loop_table() -> list[str]:
    out = []
    for profile in ("px4_default", "stiff"):
        m = _loop(profile)
        cells = [f"{m[a]['mean_consensus_error_m']:.3f} / {m[a]['fan_zone_mean_error_m']:.3f}, {m[a]['events']}"
                 for a in ("proposed", "alg37")]
        out.append(f"| {cells[0]} | {cells[1]} |")
    return out


def flight_alg37_fan_zone() -> list[str]:
    return [f"its fan-zone error {_loop('px4_default')['alg37']['fan_zone_mean_error_m']:.3f} m on the stock loop"]


def fan_study() -> list[str]:
    f = pd.read_csv(FAN)
    calm = f[f["fan_outlet_speed_m_s"] == 0].set_index("algorithm")["fan_zone_mean_error_m_median"]

    def at(speed, diameter, alg):
        r = f[(f["fan_outlet_speed_m_s"] == speed) & (f["fan_outlet_diameter_m"] == diameter) & (f["algorithm"] == alg)]
        return float(r["fan_zone_mean_error_m_median"].iloc[0])

    a12, a15, p15 = at(12, 1, "alg37"), at(15, 1, "alg37"), at(15, 1, "proposed")
    return [f"({a12:.3f} m at 12 m/s, {a15:.3f} m = {a15 / calm['alg37']:.1f} x calm at 15 m/s)",
            f"({p15:.3f} m, {p15 / calm['proposed']:.1f} x calm)",
            f"({at(15, 0.5, 'alg37'):.3f} / {at(15, 0.5, 'proposed'):.3f} m)"]


def _fronts(measure: str) -> pd.DataFrame:
    b = pd.read_csv(FRONTS)
    return b[(b["measure"] == measure) & (b["verdict"] != "one law has no setting")]


def fronts_mean_error() -> list[str]:
    b = _fronts("mean_consensus_error_m")
    lower = b[b["verdict"] == "proposed lower"]
    assert len(lower) == len(b), "the doc says: lower at every budget"
    d, sp, e = -lower["difference_m"], lower["spread_m"], lower["event_budget_per_follower"]
    return [f"lower at all {len(b)} budgets where both laws have a setting ({e.min()}-{e.max()} events per "
            f"follower), by {d.min():.3f}-{d.max():.3f} m against a spread between repeats of {sp.min():.3f}-"
            f"{sp.max():.3f} m"]


def fronts_fan_zone() -> list[str]:
    b = _fronts("fan_zone_mean_error_m")
    lower, within = b[b["verdict"] == "proposed lower"], b[b["verdict"] == "within spread"]
    d = -lower["difference_m"]
    out = [f"it is lower at {len(lower)} of the {len(b)} by {d.min():.3f}-{d.max():.3f} m"]
    for r in within.itertuples():
        out.append(f"at {r.event_budget_per_follower} events per follower the difference ({r.proposed_best_error_m:.3f}"
                   f" against {r.alg37_best_error_m:.3f} m) is within the spread ({r.spread_m:.3f} m)")
    return out


def fronts_equal_error() -> list[str]:
    q = pd.read_csv(EX / "fronts" / "fronts_equal_error.csv").set_index(["measure", "law"])
    a = q.loc[("mean_consensus_error_m", "alg37")]
    return [f"Alg 37's best mean error over all its settings, {a['best_error_m']:.3f} m, needs "
            f"{a['events_per_follower']:.0f} events per follower; the proposed law reaches {a['other_error_m']:.3f} "
            f"m at {a['other_fewest_events_per_follower']:.0f}"]


def fan_fair() -> list[str]:
    d = EX / "fan_fair"
    c = pd.read_csv(d / "fan_fair_cells.csv")
    f = pd.read_csv(d / "fan_fair_flights.csv")
    verdict = json.loads((d / "fan_fair.json").read_text())

    def cell(alg, speed, diameter=1.0):
        return c[(c["algorithm"] == alg) & (c["fan_outlet_speed_m_s"] == speed)
                 & (c["fan_outlet_diameter_m"] == diameter)].iloc[0]

    calm = f[f["fan_outlet_speed_m_s"] == 0].groupby("algorithm")["fan_zone_mean_error_m"]
    a12, a15, p12, p15 = cell("alg37", 12), cell("alg37", 15), cell("proposed", 12), cell("proposed", 15)
    assert verdict["verdict"] == "Alg 37 degrades first" and verdict["onset_speed_m_s"] == {"proposed": None,
                                                                                            "alg37": 12.0}
    return [f"its fan-zone error is already {calm.min()['alg37']:.3f}-{calm.max()['alg37']:.3f} m against the "
            f"proposed law's {calm.min()['proposed']:.3f}-{calm.max()['proposed']:.3f} m",
            f"at 12 m/s (increase {a12['increase_m_median']:.3f} m, just over the limit; range over repeats "
            f"{a12['increase_m_range']:.3f} m) and clearly at 15 m/s ({a15['increase_m_median']:.3f} m, "
            f"{a15['ratio_median']:.2f} x calm)",
            f"({p12['increase_m_median']:.3f} m at 12 m/s, {p15['increase_m_median']:.3f} m = "
            f"{p15['ratio_median']:.2f} x calm at 15 m/s)"]


def committed_flight() -> list[str]:
    d = EX / "flight"
    t = pd.read_csv(d / "observer_tracking.csv").set_index("follower")
    c = pd.read_csv(d / "comparison.csv")
    jet, graze = t.loc[3], t.loc[[1, 2]]
    err = c.groupby("algorithm")["mean_consensus_error_m"].mean()
    ev = c.groupby("algorithm")["events"].sum()
    return [f"gives a correlation of {jet['corr_d_dh_y']:.2f} on the jet's axis, RMS residual "
            f"{jet['rms_d_minus_dh_y_m_s']:.3f} against "
            f"{jet['rms_d_y_m_s']:.3f} m/s for the follower in the jet and {graze['corr_d_dh_y'].min():.2f}-"
            f"{graze['corr_d_dh_y'].max():.2f} ({graze['rms_d_minus_dh_y_m_s'].min():.3f}-"
            f"{graze['rms_d_minus_dh_y_m_s'].max():.3f} against {graze['rms_d_y_m_s'].min():.3f}-"
            f"{graze['rms_d_y_m_s'].max():.3f} m/s)",
            f"its formation errors {err['proposed']:.3f} m (proposed, {ev['proposed']} events) and "
            f"{err['alg37']:.3f} m (Alg 37, {ev['alg37']} events)"]


def _latency_study(folder: str) -> tuple[pd.DataFrame, dict, dict]:
    """A committed latency study's cells and its two laws' margins; the design misses the target, Alg 37 meets it."""
    d = EX / folder
    m = json.loads((d / "latency.json").read_text())
    c = pd.read_csv(d / "latency_cells.csv").set_index(["algorithm", "latency_ms"])
    p, a = m["margins"]["proposed"], m["margins"]["alg37"]
    assert not m["design_meets_target"] and not p["holds_at_target"] and a["holds_at_target"]
    return c, p, a


def latency_margin() -> list[str]:
    c, p, a = _latency_study("latency")

    def cell(v):
        return f"{v[0]:g} ms +- {v[1]:g} ms with {100 * v[2]:g} % loss"

    return [f"the proposed law holds up to {cell(p['holds_up_to'])}** (error "
            f"{c.loc[('proposed', p['holds_up_to'][0]), 'error_ratio_max']:.2f} x its twin's at most)",
            f"Alg 37 holds up to the target ({c.loc[('alg37', 100.0), 'error_ratio_max']:.2f} x) and not at 150 ms "
            f"({c.loc[('alg37', 150.0), 'error_ratio_max']:.2f} x)",
            f"at most {100 * c['skipped_tick_share_max'].max():.1f} % at 200 ms"]


def latency_lockstep() -> list[str]:
    c, p, a = _latency_study("latency_lockstep")
    _, p_rt, a_rt = _latency_study("latency")
    assert p["holds_up_to"] == p_rt["holds_up_to"] and a["holds_up_to"] == a_rt["holds_up_to"]   # as in real time
    return [f"holds up to 50 ms +- 10 ms with 2 % loss ({c.loc[('proposed', 50.0), 'error_ratio_max']:.2f} x its "
            "twin's at most)",
            f"Alg 37 holds up to the target ({c.loc[('alg37', 100.0), 'error_ratio_max']:.2f} x) and not at 150 ms\n"
            f"({c.loc[('alg37', 150.0), 'error_ratio_max']:.2f} x)"]


def latency30() -> list[str]:
    s = pd.read_csv(EX / "latency30" / "summary.csv")
    t = pd.read_csv(EX / "latency30" / "observer_tracking.csv")
    e = {a: g["mean_consensus_error_m"] for a, g in s.groupby("algorithm")}
    corr = " / ".join(f"{c:.2f}" for c in t.sort_values("follower")["corr_d_dh_y"])
    return [f"the formation holds ({e['proposed'].min():.2f}-{e['proposed'].max():.2f} m per follower, Alg 37 "
            f"{e['alg37'].min():.2f}-{e['alg37'].max():.2f} m) and the tracking is {corr}"]


def latency_beta() -> list[str]:
    f = pd.read_csv(EX / "latency_beta" / "flights.csv").set_index(["latency_ms", "beta"])
    held, base, stock = f.loc[(100.0, 0.3)], f.loc[(0.0, 0.3)], f.loc[(0.0, 1.0)]
    assert not f.loc[(100.0, 1.0)]["completed"] and f.loc[(100.0, 1.0)]["ending"] == "divergence"
    assert held["completed"]
    return [f"a mean error of {held['mean_consensus_error_m']:.3f} m against {base['mean_consensus_error_m']:.3f} m "
            f"without latency ({held['mean_consensus_error_m'] / base['mean_consensus_error_m']:.2f} x",
            f"({base['mean_consensus_error_m']:.3f} m against beta = 1's {stock['mean_consensus_error_m']:.3f} m)"]


CHECKS = {
    "why the margin stops, lockstep (analysis/examples/latency_beta/)": latency_beta,
    "30 ms more latency, lockstep (analysis/examples/latency30/)": latency30,
    "the latency margin (analysis/examples/latency/)": latency_margin,
    "the latency margin in lockstep (analysis/examples/latency_lockstep/)": latency_lockstep,
    "the committed lockstep flight (analysis/examples/flight/)": committed_flight,
    "the fair fan study (analysis/examples/fan_fair/)": fan_fair,
    "the fronts in flight, mean error (fronts_budget.csv)": fronts_mean_error,
    "the fronts in flight, fan-zone error (fronts_budget.csv)": fronts_fan_zone,
    "the fronts in flight, at equal error (fronts_equal_error.csv)": fronts_equal_error,
    "sensitivity, Table 1's measure (event_budget.csv)": sensitivity_table1_measure,
    "sensitivity, error after 5 s (event_budget.csv)": sensitivity_after_5s,
    "the printed observer's G (observer_adaptation.csv)": observer_range,
    "the floor observer is fixed-gain (observer_adaptation.csv)": observer_floor_fixed,
    "a constant G beats the adaptive one (observer_adaptation.csv)": observer_constant_beats_adaptive,
    "the observer table (observer_adaptation.csv)": observer_table,
    "the estimate's error above the signal (observer_adaptation.csv)": observer_error_above_signal,
    "the flight table (benchmarks/results/velocity_loop.json)": flight_loop_table,
    "section 5's Alg 37 fan-zone error (velocity_loop.json)": flight_alg37_fan_zone,
    "the fan study (analysis/examples/fan_study/fan_summary.csv)": fan_study,
}


@pytest.mark.parametrize("name", list(CHECKS))
def test_the_docs_numbers_match_their_committed_file(name):
    missing = missing_phrases(name)
    assert not missing, f"docs/replication.md no longer says what its file says ({name}); expected: {missing}"


def test_a_changed_number_is_caught(tmp_path):
    """The check can fail: the doc with one number changed no longer passes."""
    name = "the floor observer is fixed-gain (observer_adaptation.csv)"
    phrase = CHECKS[name]()[0]
    text = doc_text()
    assert phrase in text and "0.263" in phrase
    changed = tmp_path / "replication.md"
    changed.write_text(text.replace(phrase, phrase.replace("0.263", "0.264")))
    assert missing_phrases(name, changed) == [phrase]
