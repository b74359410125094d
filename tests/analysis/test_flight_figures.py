"""analysis.flight_figures (with flight_records and flight_views) and analysis.compare on small synthetic flight run
folders (fan on, with the simulator's wind map, and fan off)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from analysis import compare, flight_figures as ff, flight_views
from analysis.plotting import styled
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import load_wind, sample_paper_grid
from etasmc_sitl.runlog import windmap

ROOT = Path(__file__).resolve().parents[2]
FAN = ROOT / "aircraft" / "wind" / "fan.toml"
DELTA = np.array([[0.0, 1.75, 0.0], [0.0, -0.75, 0.0], [1.0, 0.5, 0.0]])
THRESHOLD = {"proposed": 0.05, "alg37": 0.075}      # tau; rho_b = 0.5 (1.5 - 1) 0.3


def _records(alg: str, scale: float, n: int = 400, dt: float = 0.05) -> pd.DataFrame:
    """A leader that waits 5 s, moves 4 m along x in 4 s, hovers; followers offset by a decaying error."""
    t = np.arange(n) * dt
    s = np.clip((t - 5.0) / 4.0, 0.0, 1.0)
    lead = np.stack((-2.5 + 4.0 * s, 0 * t, 0.5 + 0 * t), axis=1)
    lead_v = np.stack((np.where((t > 5.0) & (t < 9.0), 1.0, 0.0), 0 * t, 0 * t), axis=1)
    rows = []
    for i in range(3):
        xt = scale * np.exp(-t / 3.0)[:, None] * np.array([0.5, -0.5, 0.02]) * (i + 1)
        pos = xt + lead - DELTA[i]
        cmd = lead_v + 0.3 * np.cos(t + i)[:, None]
        vel = cmd + 0.1                                     # v != u: Fig. 19 must plot u
        event = (np.arange(n) % (5 + i)) == 0
        frame = {"algorithm": alg, "follower": i + 1, "sysid": i + 1, "t_s": t, "vehicle_time_s": t + 12.0,
                 "position_source": "px4", "event": event, "e_norm_m_s": np.where(event, 0.0, 0.04) + 0.9 * (t == 0),
                 "rho_m_s": 0.5 + 0.1 * t, "K0_m_s": 1 + 0.01 * t, "K1_1_s": 0.1 + 0 * t, "K2_1_m_s": 0.1 + 0 * t,
                 "threshold_m_s": THRESHOLD[alg] + 0 * t}
        for k, c in enumerate("xyz"):
            frame |= {f"pos_{c}_m": pos[:, k], f"vel_{c}_m_s": vel[:, k], f"leader_pos_{c}_m": lead[:, k],
                      f"leader_vel_{c}_m_s": lead_v[:, k], f"xt_{c}_m": xt[:, k], f"cmd_{c}_m_s": cmd[:, k],
                      f"dh_{c}_m_s": 0.01 * t}
        rows.append(pd.DataFrame(frame))
    return pd.concat(rows, ignore_index=True)


def _run(tmp: Path, name: str, mission: str, wind: str, scales: dict[str, float]) -> Path:
    d = tmp / name
    (d / "records.parquet").mkdir(parents=True)
    recs = pd.concat([_records(a, s) for a, s in scales.items()], ignore_index=True)
    recs.to_parquet(d / "records.parquet" / "part-00000.parquet")
    m = {"name": mission, "description": f"synthetic {mission}", "fan_zone": [[-1.0, 1.0], [-2.5, 3.0]],
         "graph": {"adjacency": [[0, 0, 1], [1, 0, 1], [0, 0, 0]], "leader": [1, 1, 1]},
         "sim": {"wind": wind}, "proposed": {"tau": 0.05},
         "alg37": {"disturbance_bound": 0.3, "k1_factor": 1.5, "rho_b_fraction": 0.5}}
    (d / "mission.toml").write_bytes(tomli_w.dumps(m).encode())
    if wind:        # what the simulator writes when it opens (sim.server with --wind-map)
        grid = windmap.WindMapGrid((-4.5, 2.5), (-3.5, 4.0), (0.5,), step_m=0.25)
        for alg in scales:
            windmap.write_wind_map(windmap.wind_map_path(d, alg), grid.points(),
                                   sample_paper_grid(load_wind(wind), grid.points()).tolist())
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flights")
    on = _run(tmp, "fan_on", "fan", str(FAN), {"proposed": 1.0, "alg37": 1.5})
    off = _run(tmp, "fan_off", "calm", "", {"proposed": 0.5, "alg37": 0.6})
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
