"""analysis.flight_figures (with flight_records and flight_views) and analysis.compare on small synthetic flight run
folders (fan on, with the simulator's wind map, and fan off)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import compare, flight_figures as ff, flight_views
from analysis.plotting import styled
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import windmap

from flight_folders import FAN, THRESHOLD, make_flight_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flights")
    on = make_flight_run(tmp, "fan_on", "fan", str(FAN), {"proposed": 1.0, "alg37": 1.5}, truth=True)
    off = make_flight_run(tmp, "fan_off", "calm", "", {"proposed": 0.5, "alg37": 0.6})
    return on, off


def test_the_top_down_view_draws_the_wind_map_of_the_run_folder(runs):
    """The jet drawn is the wind map's (the simulator's own field), marked where it blows hardest; a run folder
    without a map is drawn without the wind and says so."""
    from matplotlib.contour import QuadContourSet

    records, _, mission = compare.load_run(runs[0])
    by_alg = {a: records[records["algorithm"] == a] for a in ("proposed", "alg37")}
    maps = {a: windmap.read_wind_map(windmap.wind_map_path(runs[0], a)) for a in by_alg}
    with styled():
        fig = flight_views.topdown(by_alg, mission, maps)
        calm = flight_views.topdown(by_alg, mission, {})
    panels = fig.axes[:2]
    assert all(any(isinstance(c, QuadContourSet) for c in ax.collections) for ax in panels)
    source = next(ln for ln in panels[0].lines if ln.get_marker() == "s")
    # the fan of aircraft/wind/fan.toml stands at (0, 3) paper and blows along -y at 6 m/s for its first 1.5 m
    assert abs(source.get_xdata()[0]) < 0.3 and 2.5 < source.get_ydata()[0] <= 3.0
    assert panels[0].get_ylim()[1] >= 3.0                   # the fan's outlet is in view
    assert any(t.get_text() == "6.0 m/s" for t in panels[0].texts)
    assert "wind map" in fig.axes[-1].get_ylabel()          # the colour bar
    assert "no wind map" in calm.get_suptitle()
    assert not any(isinstance(c, QuadContourSet) for ax in calm.axes for c in ax.collections)


def test_phases_from_the_leader_velocity(runs):
    g = compare.load_run(runs[0])[0]
    names = [(n, round(a, 2), round(b, 2)) for n, a, b in ff.phases(g[g["algorithm"] == "proposed"])]
    assert [n for n, _, _ in names] == ["form-up", "leader moving", "hover"]
    assert names[1][1] == pytest.approx(5.05) and names[1][2] == pytest.approx(8.95)


def test_the_threshold_drawn_is_the_one_the_records_carry(runs):
    """Fig. 18's dashed line is `threshold_m_s` of the records (tau, rho_b), not a mission's parameters."""
    records = compare.load_run(runs[0])[0]
    for alg, thr in THRESHOLD.items():
        with styled():
            fig = ff.measurement_error(records[records["algorithm"] == alg], alg)
        for ax in fig.axes:
            assert any(np.allclose(ln.get_ydata(), thr) for ln in ax.lines)
            assert ax.get_ylim()[1] == pytest.approx(1.05 * 2 * thr)
        assert f"= {thr:g} m/s" in fig.axes[0].texts[0].get_text()
    old = records[records["algorithm"] == "alg37"].drop(columns="threshold_m_s")      # a folder of before
    with styled():
        fig = ff.measurement_error(old, "alg37")
    assert "no threshold in the records" in fig.axes[0].texts[0].get_text()


def test_fig19_is_the_norm_of_the_commanded_velocity(runs):
    g = compare.load_run(runs[0])[0]
    g = g[g["algorithm"] == "proposed"]
    with styled():
        fig = ff.control_input(g, "proposed")
    h = g[g["follower"] == 1]
    want = np.linalg.norm(h[["cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"]].to_numpy(), axis=1)
    line = next(ln for ln in fig.axes[0].lines if ln.get_label() == "UAV1")
    np.testing.assert_allclose(line.get_ydata(), want)
    assert line.get_drawstyle() == "steps-post"
    assert fig.axes[0].get_ylabel() == "|u_i| (m/s)"


def test_gains_lines_are_labelled_in_the_uav_colours(runs):
    from analysis.plotting import follower_color

    g = compare.load_run(runs[0])[0]
    with styled():
        fig = ff.gains(g[g["algorithm"] == "proposed"])
    for ax in fig.axes:
        assert [ln.get_label() for ln in ax.lines] == ["UAV1", "UAV2", "UAV3"]
        assert [ln.get_color() for ln in ax.lines] == [follower_color(i) for i in (1, 2, 3)]
        assert ax.get_ylabel().endswith(")")


def test_measurement_error_scale_is_not_set_by_the_first_sample(runs):
    g = compare.load_run(runs[0])[0]
    with styled():
        fig = ff.measurement_error(g[g["algorithm"] == "proposed"], "proposed")
    for ax in fig.axes:
        assert ax.get_ylim()[1] == pytest.approx(1.05 * 0.1)      # 2 tau, not the 0.9 of the first sample
        assert any(np.allclose(ln.get_ydata(), 0.05) for ln in ax.lines)


def test_tracking_figures_share_the_error_scale(runs, tmp_path):
    records, _, mission = compare.load_run(runs[0])
    written = ff.write_all(records, tmp_path, "r", mission=mission, run_dir=runs[0])
    names = [f.name for f in written]
    assert {"r_fig13_graph.png", "r_topdown.png", "r_fig15_tracking_proposed.png", "r_fig20_tracking_alg37.png",
            "r_fig16_gains_proposed.png", "r_fig17_disturbance_uav1_proposed.png",
            "r_fig18_measurement_error_proposed.png", "r_fig19_control_input_proposed.png", "r_event_raster.png",
            "r_consensus_overlay.png"} <= set(names)
    assert {f.paper for f in written} >= {"Fig. 13", "Fig. 15", "Fig. 16", "Fig. 17", "Fig. 18", "Fig. 19", "Fig. 20"}
    with styled():
        a = ff.tracking(records[records["algorithm"] == "proposed"], "proposed", 2.0)
        b = ff.tracking(records[records["algorithm"] == "alg37"], "alg37", 2.0)
    assert a.axes[3].get_ylim() == b.axes[3].get_ylim()


def test_compare_groups_by_mission_and_writes_a_verdict(runs, tmp_path):
    path = compare.write_report(list(runs), tmp_path / "cmp", fmt="svg")
    text = path.read_text()
    assert "## Mission fan (1 run)" in text and "## Mission calm (1 run)" in text
    assert "## Missions compared (each against fan)" in text
    assert text.rstrip().splitlines()[-1].startswith("- **calm against fan**")
    verdict = text[text.index("## Verdict\n"):]
    assert "In the fan zone the proposed law's mean error is" in verdict
    assert "*Figure 1 (paper Fig. 13).*" in text and "(paper Fig. 19)" in text
    assert "Alg 37 designed for D = 0.3 m/s: K1 = " in text and "rho_b = 0.075 (as flown)" in text
    fan, calm = text.index("### fan_on"), text.index("### fan_off")
    top = [line for line in text.splitlines() if line.startswith("*Figure") and "Top-down view" in line]
    assert len(top) == 2 and ("no wind map" in top[0]) == (fan > calm) and ("no wind map" in top[1]) == (fan < calm)
    raster = [line for line in text.splitlines() if line.startswith("*Figure") and "Events of every UAV" in line]
    assert len(raster) == 2 and all("under proposed ET-ASMC and Alg 37 (Nair et al.)," in c for c in raster)
    assert (tmp_path / "cmp" / "events_vs_error.svg").is_file()
    d = pd.read_csv(tmp_path / "cmp" / "mission_differences.csv")
    assert set(d["mission"]) == {"calm"} and set(d["against"]) == {"fan"}
    # calm halves the proposed law's error in these synthetic runs: the change is negative
    assert (d[d["algorithm"] == "proposed"]["mean_error_change_m"] < 0).all()


def test_compare_refuses_an_unknown_format(runs, tmp_path):
    with pytest.raises(ConfigError, match="is not one of png, svg, pdf"):
        compare.write_report(list(runs), tmp_path, fmt="gif")


def test_cli_format_option(runs, tmp_path):
    exe = Path(sys.executable).with_name("etasmc-sitl")
    bad = subprocess.run([str(exe), "compare", str(runs[0]), "--out", str(tmp_path), "--format", "jpg"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "png" in bad.stderr and "svg" in bad.stderr


NAN_WORD = re.compile(r"(?i:\bnan\b)|\bNone\b")


def _summary_line(text: str, mission: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(f"- **{mission}**"))


def _captions(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("*Figure")]


def test_a_run_of_the_proposed_law_alone_gets_its_own_report(tmp_path):
    """One law flown: its figures (none comparing two laws) and a summary of its own numbers, the runlog's,
    instead of "nothing to compare"; captions name the law and claim no second one; no nan anywhere."""
    run = make_flight_run(tmp_path, "alone", "fan", str(FAN), {"proposed": 1.0}, truth=True)
    text = compare.write_report([run], tmp_path / "report").read_text()
    _, summary, _ = compare.load_run(run)
    assert text.startswith("# Flight report: proposed ET-ASMC\n")
    assert "nothing to compare" not in text and "## Verdict" not in text and "error_vs_alg37" not in text
    assert "## Summary" in text and not NAN_WORD.search(text)
    line = _summary_line(text, "fan")
    events = summary["events"]
    assert (f"only proposed ET-ASMC flown: {events.sum()} events ({events.min()} to {events.max()} per follower)"
            in line)
    assert f"mean consensus error {summary['mean_consensus_error_m'].mean():.3f} m" in line
    assert f"the largest {summary['max_consensus_error_m'].max():.3f} m" in line
    zone = summary["fan_zone_mean_error_m"]
    assert f"In the fan zone the mean error is {zone.mean():.3f} m" in line and f"{zone.count()} of 3 followers" in line
    # the observer: the fan blows along paper y, so x (and z) have no wind; y's correlation is observer_tracking's
    tracking = pd.read_csv(tmp_path / "report" / "observer_tracking.csv")
    assert (tracking["rms_d_x_m_s"] == 0).all() and (tracking["rms_d_y_m_s"] > 0).all()
    corr = tracking["corr_d_dh_y"]
    assert f"corr {corr.min():.2f} to {corr.max():.2f} on y; no wind on x, z" in line
    written = {p.name for p in (tmp_path / "report").iterdir()}
    assert {"alone_topdown.png", "alone_fig15_tracking_proposed.png", "alone_fig16_gains_proposed.png",
            "alone_fig17_disturbance_uav1_proposed.png", "alone_observer_tracking_proposed.png",
            "alone_fig18_measurement_error_proposed.png", "alone_fig19_control_input_proposed.png",
            "alone_event_raster.png", "events_vs_error.png"} <= written
    assert not any("alg37" in name or "consensus_overlay" in name for name in written)
    captions = _captions(text)
    assert not any(w in c for c in captions for w in ("both", "every algorithm", "each flight", "same error scale"))
    assert any(c.startswith("*Figure") and "Events of every UAV under proposed ET-ASMC" in c for c in captions)
    assert any("Top-down view of the flight of proposed ET-ASMC" in c for c in captions)


def test_a_run_of_alg37_alone_in_calm_air(tmp_path):
    run = make_flight_run(tmp_path, "alone37", "calm", "", {"alg37": 1.0}, fan_zone=False)
    text = compare.write_report([run], tmp_path / "report").read_text()
    assert text.startswith("# Flight report: Alg 37 (Nair et al.)\n") and not NAN_WORD.search(text)
    line = _summary_line(text, "calm")
    assert "only Alg 37 (Nair et al.) flown" in line and "The mission has no fan zone." in line
    assert "observer" not in line                        # Alg 37 has none
    assert "Observer diagnostics: none (no proposed-law flight)." in text
    assert "Alg 37 designed for D = 0.3 m/s: K1 = " in text
    raster = next(c for c in _captions(text) if "Events of every UAV" in c)
    assert "under Alg 37 (Nair et al.)" in raster and "the mission has no fan zone" in raster
    top = next(c for c in _captions(text) if "Top-down" in c)
    assert "fan zone" not in top and "no wind map" in top
    events = next(c for c in _captions(text) if "Events against mean consensus error" in c)
    assert "inside the fan zone" not in events


def test_a_comparison_with_a_mission_flown_by_one_law(runs, tmp_path):
    """A mission of both laws gets its verdict, one of a single law its summary, in one Verdict section."""
    alone = make_flight_run(tmp_path, "alone", "solo", str(FAN), {"proposed": 1.0})
    text = compare.write_report([runs[0], alone], tmp_path / "report", figures=False).read_text()
    assert text.startswith("# Flight comparison: proposed ET-ASMC vs Alg 37 (Nair et al.)\n")
    verdict = text[text.index("## Verdict\n"):]
    assert "- **fan** (1 run): the proposed law's mean consensus error is lower" in verdict
    assert "- **solo** (1 run, 3 followers), only proposed ET-ASMC flown" in verdict
    assert "nothing to compare" not in text and not NAN_WORD.search(text)


def test_two_runs_of_one_mission_each_of_one_law_are_compared_by_mission(tmp_path):
    """No run flew both laws, but the mission was flown with both: its verdict compares them (over the runs)."""
    a = make_flight_run(tmp_path, "a", "fan", str(FAN), {"proposed": 1.0})
    b = make_flight_run(tmp_path, "b", "fan", str(FAN), {"alg37": 1.5})
    text = compare.write_report([a, b], tmp_path / "report", figures=False).read_text()
    assert text.startswith("# Flight comparison: ") and "## Verdicts" not in text
    verdict = text[text.index("## Verdict\n"):]
    assert "- **fan** (1 run): the proposed law's mean consensus error is lower than Alg 37's for 3 of 3" in verdict
    assert "only" not in verdict


def test_the_compare_command_on_one_law_prints_no_ratio(tmp_path, capsys):
    from etasmc_sitl.cli import main

    run = make_flight_run(tmp_path, "alone", "calm", "", {"proposed": 1.0})
    assert main(["compare", str(run), "--no-figures", "--out", str(tmp_path / "report")]) == 0
    out = capsys.readouterr().out
    assert "error_vs_alg37" not in out and "NaN" not in out and "report:" in out


def test_a_mission_without_the_bound_says_so(runs):
    records = compare.load_run(runs[0])[0]
    lines = compare.design_lines(records, {"alg37": {}})
    assert lines[0].startswith("Alg 37 (the run's mission states no D): K1 = ") and "None" not in lines[0]


def test_observer_panels_say_why_there_is_no_correlation(runs):
    """On an axis without wind the panel says so instead of "corr nan"; elsewhere it gives the correlation of
    the applied wind-induced disturbance (runlog.observer) with dh, as observer_tracking.csv does."""
    from etasmc_sitl.runlog.observer import d_wind_at_ticks

    records, _, mission = compare.load_run(runs[0])
    tracking, d_wind, why = compare.observer_diagnostics(runs[0], records, mission)
    assert not why
    g = records[records["algorithm"] == "proposed"]
    with styled():
        fig = ff.observer_tracking_figure(g, d_wind)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    for f in (1, 2, 3):
        h = g[g["follower"] == f]
        dw = d_wind_at_ticks(h, d_wind)
        assert np.ptp(dw[:, 0]) == 0 and np.ptp(dw[:, 1]) > 0          # the fan blows along y
        want = np.corrcoef(dw[:, 1], h["dh_y_m_s"])[0, 1]
        assert f"UAV{f}, x: no wind on this axis" in titles
        assert f"UAV{f}, y: corr {want:.2f}" in titles
        assert f"{want:.2f}" == f"{tracking.set_index('follower').loc[f, 'corr_d_dh_y']:.2f}"
    assert not any(NAN_WORD.search(t) for t in titles)


@pytest.mark.parametrize("d_wind, dh, says", [
    (np.zeros(5), np.arange(5.0), "no wind on this axis"),
    (np.full(5, 0.4), np.arange(5.0), "the wind is constant on this axis"),
    (np.array([0.0, 1.0, np.nan, 1.0, 0.0]), np.arange(5.0), "no wind record of this UAV"),
    (np.arange(5.0), np.full(5, 0.2), "dh constant"),
    (np.arange(5.0), np.full(5, np.nan), "no dh recorded"),
    (np.arange(5.0), 2 * np.arange(5.0), "corr 1.00"),
    (np.arange(5.0), -np.arange(5.0), "corr -1.00"),
])
def test_correlation_text(d_wind, dh, says):
    assert ff.correlation_text(d_wind, dh) == says


def test_the_overlay_title_of_a_uav_without_an_error_recorded(runs):
    records = compare.load_run(runs[1])[0].copy()
    lost = (records["algorithm"] == "alg37") & (records["follower"] == 2)
    records.loc[lost, ["xt_x_m", "xt_y_m", "xt_z_m"]] = np.nan
    by_alg = {a: records[records["algorithm"] == a] for a in ("proposed", "alg37")}
    with styled():
        fig = flight_views.overlay(by_alg["proposed"], by_alg["alg37"], {})
    title = fig.axes[1].get_title(loc="left")
    assert title.startswith("UAV2: proposed ET-ASMC mean ")
    assert title.endswith("Alg 37 (Nair et al.): no error recorded")
