"""Small synthetic flight run folders for the analysis tests (what `etasmc-sitl fly` writes: records, mission,
the simulator's wind map, truth and stop record), so that the flight reports are tested without flying."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

from etasmc_sitl.frames import paper_to_ned
from etasmc_sitl.plant.wind import load_wind, sample_paper_grid
from etasmc_sitl.runlog import windmap

ROOT = Path(__file__).resolve().parents[2]
FAN = ROOT / "aircraft" / "wind" / "fan.toml"
DELTA = np.array([[0.0, 1.75, 0.0], [0.0, -0.75, 0.0], [1.0, 0.5, 0.0]])
THRESHOLD = {"proposed": 0.05, "alg37": 0.075}      # tau; rho_b = 0.5 (1.5 - 1) 0.3
VEHICLE_CLOCK_S = 12.0                              # the vehicles' clock at the law's t = 0
# a velocity loop's answer to a 1 m/s wind step (runlog.observer): 60 % of it reaches the ground in 0.5 s, then
# the loop takes it back
WIND_RESPONSE = {"sample_s": 0.05, "north": [0.0, 0.3, 0.5, 0.6, 0.5, 0.3, 0.1, 0.0],
                 "east": [0.0, 0.3, 0.5, 0.6, 0.5, 0.3, 0.1, 0.0]}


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
        frame = {"algorithm": alg, "follower": i + 1, "sysid": i + 1, "t_s": t, "vehicle_time_s": t + VEHICLE_CLOCK_S,
                 "position_source": "px4", "event": event, "e_norm_m_s": np.where(event, 0.0, 0.04) + 0.9 * (t == 0),
                 "rho_m_s": 0.5 + 0.1 * t, "K0_m_s": 1 + 0.01 * t, "K1_1_s": 0.1 + 0 * t, "K2_1_m_s": 0.1 + 0 * t,
                 "threshold_m_s": THRESHOLD[alg] + 0 * t}
        for k, c in enumerate("xyz"):
            frame |= {f"pos_{c}_m": pos[:, k], f"vel_{c}_m_s": vel[:, k], f"leader_pos_{c}_m": lead[:, k],
                      f"leader_vel_{c}_m_s": lead_v[:, k], f"xt_{c}_m": xt[:, k], f"cmd_{c}_m_s": cmd[:, k],
                      f"dh_{c}_m_s": 0.01 * t + 0.02 * np.sin(t + k)}
        rows.append(pd.DataFrame(frame))
    return pd.concat(rows, ignore_index=True)


def _truth(records: pd.DataFrame, wind: str) -> pd.DataFrame:
    """The simulator's truth of a flight (world NED): each vehicle's position and the wind of `wind` there."""
    field = load_wind(wind)
    parts = []
    for (f, sysid), g in records.groupby(["follower", "sysid"]):
        paper = g[["pos_x_m", "pos_y_m", "pos_z_m"]].to_numpy(float)
        ned = paper_to_ned(paper)
        w = paper_to_ned(sample_paper_grid(field, paper))
        v = paper_to_ned(g[["vel_x_m_s", "vel_y_m_s", "vel_z_m_s"]].to_numpy(float))
        part = pd.DataFrame({"vehicle_time_s": g["vehicle_time_s"].to_numpy(), "instance": int(sysid) - 1,
                             "sysid": int(sysid), "follower": int(f)})
        for k, a in enumerate(("north", "east", "down")):
            part[f"pos_{a}_m"], part[f"vel_{a}_m_s"], part[f"wind_{a}_m_s"] = ned[:, k], v[:, k], w[:, k]
            part[f"wind_force_{a}_n"] = 0.1 * w[:, k]
        part["mode"] = "OFFBOARD"
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def make_flight_run(tmp: Path, name: str, mission: str, wind: str, scales: dict[str, float], *,
                    truth: bool = False, fan_zone: bool = True) -> Path:
    """A run folder of one flight per algorithm of `scales` (algorithm -> the size of its consensus error):
    records.parquet/, mission.toml (with the paper's fan zone, unless not `fan_zone`), and with a wind table the
    simulator's wind maps; with `truth` also each flight's truth-ALG.csv and the stop record sim-ALG.json with its
    wind response (the observer's diagnostics)."""
    d = tmp / name
    (d / "records.parquet").mkdir(parents=True)
    recs = pd.concat([_records(a, s) for a, s in scales.items()], ignore_index=True)
    recs.to_parquet(d / "records.parquet" / "part-00000.parquet")
    m = {"name": mission, "description": f"synthetic {mission}",
         "graph": {"adjacency": [[0, 0, 1], [1, 0, 1], [0, 0, 0]], "leader": [1, 1, 1]},
         "sim": {"wind": wind}, "proposed": {"tau": 0.05},
         "alg37": {"disturbance_bound": 0.3, "k1_factor": 1.5, "rho_b_fraction": 0.5}}
    if fan_zone:
        m["fan_zone"] = [[-1.0, 1.0], [-2.5, 3.0]]
    (d / "mission.toml").write_bytes(tomli_w.dumps(m).encode())
    if wind:        # what the simulator writes when it opens (sim.server with --wind-map)
        grid = windmap.WindMapGrid((-4.5, 2.5), (-3.5, 4.0), (0.5,), step_m=0.25)
        for alg in scales:
            windmap.write_wind_map(windmap.wind_map_path(d, alg), grid.points(),
                                   sample_paper_grid(load_wind(wind), grid.points()).tolist())
    if truth and wind:
        for alg in scales:
            _truth(recs[recs["algorithm"] == alg], wind).to_csv(d / f"truth-{alg}.csv", index=False)
            (d / f"sim-{alg}.json").write_text(json.dumps({"wind_response": WIND_RESPONSE}))
    return d
