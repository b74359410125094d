"""Mission files: the shipped ones load; bad ones are refused with the key named, before anything flies."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import tomli_w

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.mark.parametrize("name", ["paper_experiment", "paper_experiment_nowind", "formation_8"])
def test_shipped_missions_load(name):
    m = load_mission(MISSIONS / f"{name}.toml")
    assert m.n_followers == (8 if name == "formation_8" else 3)
    assert m.algorithms == ["proposed", "alg37"]
    assert (m.resolve(m.sim.wind) is None) == (name == "paper_experiment_nowind")
    if m.sim.wind:
        assert m.resolve(m.sim.wind).is_file()


def test_paper_experiment_is_the_papers():
    m = load_mission(MISSIONS / "paper_experiment.toml")
    g = m.graph.graph
    # L = [[1,0,-1],[-1,2,-1],[0,0,0]], B = I
    assert g.laplacian.tolist() == [[1, 0, -1], [-1, 2, -1], [0, 0, 0]]
    assert g.leader.tolist() == [1, 1, 1]
    assert m.formation.delta == [[0.0, 1.75, 0.0], [0.0, -0.75, 0.0], [1.0, 0.5, 0.0]]
    assert m.sequence.leader_start == [-2.5, 0.0, 0.5] and m.sequence.leader_end == [1.5, 0.0, 0.5]
    assert m.sequence.takeoff_alt_m == 0.5 and m.sequence.leader_speed_m_s == 2.0
    p = m.proposed
    assert (p.tau, p.mu, p.eta, p.K_init, p.alpha_g, p.G_init) == (0.05, 0.1, "5/7", [1.0, 0.1, 0.1], 0.1, 0.1)
    # Alg 37 designed by its rule for the windless bound stated in the file
    assert m.alg37.K1 == pytest.approx(1.5 * 0.3) and m.alg37.rho_b == pytest.approx(0.5 * (1.5 * 0.3 - 0.3))


def _edited(tmp_path: Path, edit) -> Path:
    data = tomllib.loads((MISSIONS / "paper_experiment.toml").read_text())
    edit(data)
    data["sim"]["wind"] = str(MISSIONS.parent / "aircraft" / "wind" / "fan.toml")
    p = tmp_path / "m.toml"
    p.write_text(tomli_w.dumps(data))
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(speed=3), r"unknown key 'speed'; accepted: .*algorithms"),
    (lambda d: d["sequence"].update(leader_sped_m_s=2.0), r"\[sequence\]: unknown key 'leader_sped_m_s'"),
    (lambda d: d["graph"].update(leader=[1, 0, 0], adjacency=[[0, 0, 0], [1, 0, 0], [0, 0, 0]]),
     r"the leader does not reach followers \[3\]"),
    (lambda d: d["formation"].update(delta=[[0, 0, 0], [0, 1, 0]]), r"formation.delta has 2 rows, the graph has 3"),
    (lambda d: d["sim"].update(spawn=[[0, 0]]), r"sim.spawn has 1 rows, the graph has 3"),
    (lambda d: d.update(algorithms=["proposed", "alg99"]), r"algorithms = 'alg99': accepted values are"),
    (lambda d: d["law"].update(rate_hz=0), r"\[law\]: rate_hz = 0: expected a finite number > 0"),
    (lambda d: d["proposed"].update(c4=1e-6), r"break condition \(6\)"),
    # each law's table is found through the registry: another table, or another key in one, is refused
    (lambda d: d.update(alg99={"tau": 0.1}), r"unknown key 'alg99'; accepted: alg27, alg37, algorithms, "),
    (lambda d: d["alg37"].update(rho_b=0.1), r"\[alg37\]: unknown key 'rho_b'; accepted: K2, beta, disturbance_bound"),
    (lambda d: d["alg37"].update(k1_factor=0.9), r"k1_factor = 0.9: must be > 1"),
    (lambda d: d["frame"].update(mode="gps"), r"mode = 'gps': accepted values are 'home_offsets', 'shared_local'"),
    # the reference point is stated, one way or the other, never assumed
    (lambda d: d["frame"].pop("reference_lat_deg"), r"needs the paper frame's origin stated: missing reference_lat_deg"),
    (lambda d: d["frame"].update(reference_follower=2), r"either reference_lat_deg.* or reference_follower, not both"),
    (lambda d: [d["frame"].pop(k) for k in ("reference_lat_deg", "reference_lon_deg", "reference_alt_m")]
     + [d["frame"].update(reference_follower=4)], r"frame.reference_follower = 4: the graph has 3 followers"),
    (lambda d: d["frame"].update(mode="shared_local"), r"'shared_local' uses no reference point: remove reference_lat"),
    (lambda d: d["frame"].update(reference_lat_deg=95.0), r"reference_lat_deg = 95.0: expected a number in \(-90"),
    # every safety number has an upper bound
    (lambda d: d.setdefault("safety", {}).update(max_speed_m_s=1e9), r"max_speed_m_s = 1000000000.0: at most 20"),
    (lambda d: d.setdefault("safety", {}).update(land_timeout_s=1e6), r"land_timeout_s = 1000000.0: at most 600"),
    (lambda d: d.setdefault("safety", {}).update(max_start_distance_m=500), r"max_start_distance_m = 500: at most 100"),
    (lambda d: d.setdefault("safety", {}).update(geofence_radius_m=-1), r"geofence_radius_m = -1: expected a finite"),
    (lambda d: d.setdefault("safety", {}).update(min_battery_percent=120), r"min_battery_percent = 120: expected"),
    (lambda d: d.setdefault("safety", {}).update(takeover_policy="ignore"),
     r"takeover_policy = 'ignore': accepted values are 'hold', 'continue'"),
    (lambda d: d.setdefault("safety", {}).update(geofence_box=[[1, 0], [0, 1], [0, 1]]), r"geofence_box = .*min < max"),
])
def test_bad_missions_refused_with_the_key(tmp_path, edit, match):
    with pytest.raises(ConfigError, match=match):
        load_mission(_edited(tmp_path, edit))
