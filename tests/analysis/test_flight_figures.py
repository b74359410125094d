"""analysis.flight_figures and analysis.compare on small synthetic flight run folders (fan on and fan off)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from analysis import compare, flight_figures as ff
from analysis.figures import styled
from etasmc_sitl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
FAN = ROOT / "aircraft" / "wind" / "fan.toml"
DELTA = np.array([[0.0, 1.75, 0.0], [0.0, -0.75, 0.0], [1.0, 0.5, 0.0]])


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
                 "rho_m_s": 0.5 + 0.1 * t, "K0_m_s": 1 + 0.01 * t, "K1_1_s": 0.1 + 0 * t, "K2_1_m_s": 0.1 + 0 * t}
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
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flights")
    on = _run(tmp, "fan_on", "fan", str(FAN), {"proposed": 1.0, "alg37": 1.5})
    off = _run(tmp, "fan_off", "calm", "", {"proposed": 0.5, "alg37": 0.6})
    return on, off


def test_fan_jet_matches_the_plant_model():
    """The drawing's jet is the simulator's: the same speeds as etasmc_sitl.plant.wind on and off the axis."""
    from etasmc_sitl.frames import paper_to_ned
    from etasmc_sitl.plant.wind import load_wind

    jet = ff.fan_jet(FAN)
    plant = load_wind(FAN).fan
    pts = np.array([[0.0, 1.0, 0.5], [0.3, 2.0, 0.5], [-2.5, 1.0, 0.5], [0.0, -5.0, 0.6], [0.0, 3.5, 0.5],
                    [0.5, 0.0, 0.4]])
    want = [np.linalg.norm(plant.at(paper_to_ned(p))) for p in pts]
    np.testing.assert_allclose(jet.speed(pts), want, rtol=1e-9, atol=1e-12)
    assert jet.speed(np.array([0.0, 1.0, 0.5])) == pytest.approx(4.5)      # the table's comment


def test_phases_from_the_leader_velocity(runs):
    g = compare.load_run(runs[0])[0]
    names = [(n, round(a, 2), round(b, 2)) for n, a, b in ff.phases(g[g["algorithm"] == "proposed"])]
    assert [n for n, _, _ in names] == ["form-up", "leader moving", "hover"]
    assert names[1][1] == pytest.approx(5.05) and names[1][2] == pytest.approx(8.95)


def test_thresholds_from_the_mission():
    m = {"proposed": {"tau": 0.05}, "alg37": {"disturbance_bound": 0.3, "k1_factor": 1.5, "rho_b_fraction": 0.5}}
    assert ff.thresholds(m) == pytest.approx({"proposed": 0.05, "alg37": 0.075})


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
    from analysis.figures import follower_color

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
        fig = ff.measurement_error(g[g["algorithm"] == "proposed"], "proposed", 0.05)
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
