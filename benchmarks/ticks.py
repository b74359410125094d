"""Ticks on time (issue 11, item 6): does the law tick at its rate on the vehicle clock? Prints its figures and
writes benchmarks/results/ticks.json. Flown in real time (`fly --realtime`): in lockstep, fly's default, every tick is
on its time by construction.

Flies `missions/paper_experiment.toml` (simulator started by `fly_all`, no ULog download, no ground tlog) at
each speed factor, --repeat flights at speed 1 and --repeat-fast at the others, both algorithms (or
--algorithms), each algorithm in a flight of its own (`fly` stops a mission at a flight that did not complete,
which would leave the next algorithm unflown), and reads each flight's records.parquet: per follower the tick intervals in vehicle time
(`vehicle_time_s`, the time each tick is for) over the law's period. Per speed and algorithm it reports, as
medians over the flights (each flight's figures pooled over its followers):

    interval / period   median, p1, p99
    within_10pct        the fraction of intervals within 10 % of the period (the target: >= 0.99)
    skipped             the ticks missing between two records (an interval of k periods skips k - 1)
    ticks_per_follower  the ticks recorded per follower, and the expected count (law duration x rate + 1)

and the flight's summary (mean consensus error, events per follower), the ticks served before their own
sample (`extrapolated`, from outcome.json), the ticks served after a later tick's sample was in (`caught_up`:
the ground station late, each tick on its own time's sample from the history), the ticks' ground latency (wall
ms from the own sample's arrival to the command, median and p99: what catching up costs) and the simulator's real-time factor against the speed asked
(its stop record). The machine's load average (1 min) is recorded before and after each flight: the
machine is shared, and the figures depend on it.

--telemetry-per-tick N sets ODOMETRY to at most N x the law's rate (links.TELEMETRY_PER_LAW_TICK, default 2:
the flight's own choice, which at speed 5 is the law's rate, the ground station's budget) to compare 1 and 2.
--velocity-loops A,B flies the simulator's vehicles on each of those velocity-loop profiles instead of the
mission's ("" = the mission's; the proposed law's design oscillates at speed 3-5 on the stock PX4 loop the paper's
missions name, docs/plant.md).

Run: .venv/bin/python benchmarks/ticks.py [--speeds 1,5] [--repeat 2] [--repeat-fast 3]
                                           [--algorithms proposed,alg37] [--telemetry-per-tick 2]
                                           [--velocity-loops stiff,px4_default] [--out benchmarks/results]
                                           [--name ticks]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.fleet import links
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "paper_experiment.toml"
WITHIN = 0.1


def interval_stats(records: pd.DataFrame, rate_hz: float, duration_s: float) -> dict:
    """One flight, one algorithm: the tick intervals of every follower, pooled."""
    period = 1.0 / rate_hz
    ratios, ticks = [], []
    for _, g in records.groupby("follower"):
        t = np.sort(g["vehicle_time_s"].to_numpy(float))
        ratios.append(np.diff(t) / period)
        ticks.append(len(t))
    r = np.concatenate(ratios) if ratios else np.zeros(0)
    skipped = int(np.sum(np.maximum(np.rint(r) - 1, 0))) if r.size else 0
    return {"intervals": int(r.size),
            "median": float(np.median(r)) if r.size else math.nan,
            "p1": float(np.percentile(r, 1)) if r.size else math.nan,
            "p99": float(np.percentile(r, 99)) if r.size else math.nan,
            "max": float(r.max()) if r.size else math.nan,
            "within_10pct": float(np.mean(np.abs(r - 1.0) <= WITHIN)) if r.size else math.nan,
            "skipped": skipped,
            "ticks_per_follower": float(np.mean(ticks)) if ticks else 0.0,
            "expected_ticks": int(math.floor(duration_s * rate_hz + 1e-9)) + 1}


def latency_stats(records: pd.DataFrame) -> dict:
    """A flight's ticks' ground latency (wall ms from the own sample's arrival to the tick's command: a tick
    caught up shows how late it was), pooled over the followers."""
    lat = records["ground_latency_wall_s"].to_numpy(float) * 1e3 if len(records) else np.zeros(0)
    lat = lat[np.isfinite(lat)]
    return {"latency_ms_median": float(np.median(lat)) if lat.size else math.nan,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else math.nan}


def fly_once(speed: float, algorithms: list[str], seed: int, tmp: Path, velocity_loop: str = "") -> list[dict]:
    mission = load_mission(MISSION)
    sim = dataclasses.replace(mission.sim, seed=seed)
    if velocity_loop:
        sim = dataclasses.replace(sim, velocity_loop=velocity_loop)
    mission = dataclasses.replace(mission, sim=sim)
    rows = []
    for alg in algorithms:              # each on its own: `fly` stops a mission at a flight that did not complete
        rows += _fly_alone(mission, alg, speed, seed, tmp / f"{velocity_loop or 'mission'}-s{speed:g}-{seed}-{alg}")
    return rows


def _fly_alone(mission, algorithm: str, speed: float, seed: int, out: Path) -> list[dict]:
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    # ticks on time is a question of real time: in lockstep every tick is on its time by construction
    result = fly_all(mission, [algorithm], out, speed=speed, progress=False, logs=False, tlog=False, lockstep=False)
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()[0]
    records = read_records(out)
    rows = []
    for o in result.outcomes:
        rec = records[records.algorithm == o.algorithm]
        s = result.summary[result.summary.algorithm == o.algorithm] if result.summary is not None else None
        stop_path = out / f"sim-{o.algorithm}.json"
        stop = json.loads(stop_path.read_text()) if stop_path.is_file() else {}
        ticks = getattr(o, "ticks", {}) or {}
        rows.append({"speed": speed, "seed": seed, "algorithm": o.algorithm, "completed": bool(o.completed),
                     "velocity_loop": getattr(mission.sim, "velocity_loop", ""),
                     "reason": o.reason if not o.completed else "", "wall_s": wall,
                     "telemetry_rate_hz": getattr(o, "telemetry_rate_hz", 50.0),
                     "sim_real_time_factor": stop.get("real_time_factor", math.nan),
                     "sim_lag_resets": stop.get("lag_resets", -1),
                     "extrapolated_per_follower": (statistics.mean(t["extrapolated"] for t in ticks.values())
                                                   if ticks else math.nan),
                     "caught_up_per_follower": (statistics.mean(t.get("caught_up", 0) for t in ticks.values())
                                                if ticks else math.nan),
                     **latency_stats(rec),
                     "load_1min_before": load_before, "load_1min_after": load_after,
                     **interval_stats(rec, mission.law.rate_hz, mission.sequence.law_duration_s),
                     "mean_consensus_error_m": float(s["mean_consensus_error_m"].mean()) if s is not None else math.nan,
                     "events_per_follower": float(s["events"].mean()) if s is not None else math.nan})
    return rows


MEDIAN_KEYS = ("median", "p1", "p99", "max", "within_10pct", "skipped", "ticks_per_follower",
               "extrapolated_per_follower", "caught_up_per_follower", "latency_ms_median", "latency_ms_p99",
               "mean_consensus_error_m", "events_per_follower", "sim_real_time_factor", "load_1min_before",
               "load_1min_after")


def table(flights: list[dict]) -> list[dict]:
    out = []
    df = pd.DataFrame(flights)
    for (loop, speed, alg), g in df.groupby(["velocity_loop", "speed", "algorithm"], sort=True):
        row = {"velocity_loop": loop, "speed": float(speed), "algorithm": alg, "flights": len(g),
               "completed": int(g["completed"].sum()), "expected_ticks": int(g["expected_ticks"].iloc[0]),
               "telemetry_rate_hz": float(g["telemetry_rate_hz"].iloc[0])}
        row |= {k: float(statistics.median(g[k])) for k in MEDIAN_KEYS}
        row["within_10pct_min"] = float(g["within_10pct"].min())
        out.append(row)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="1,5")
    ap.add_argument("--repeat", type=int, default=2, help="flights at speed 1")
    ap.add_argument("--repeat-fast", type=int, default=3, help="flights at every other speed")
    ap.add_argument("--algorithms", default="proposed,alg37")
    ap.add_argument("--telemetry-per-tick", type=int, default=links.__dict__.get("TELEMETRY_PER_LAW_TICK", 1))
    ap.add_argument("--velocity-loops", default="", help="velocity-loop profiles, comma separated ('': the mission's)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--name", default="ticks", help="the result file's name: OUT/NAME.json")
    args = ap.parse_args()
    links.TELEMETRY_PER_LAW_TICK = args.telemetry_per_tick
    speeds = [float(s) for s in args.speeds.split(",")]
    algorithms = args.algorithms.split(",")
    flights = []
    with tempfile.TemporaryDirectory() as d:
        for loop, speed in ((loop, speed) for loop in args.velocity_loops.split(",") for speed in speeds):
            for k in range(args.repeat if speed == 1 else args.repeat_fast):
                rows = fly_once(speed, algorithms, 2000 + k, Path(d), loop)
                flights += rows
                for r in rows:
                    print(f"{r['velocity_loop'] or 'mission'} loop, speed {speed:g} seed {r['seed']} "
                          f"{r['algorithm']:>8}: interval/period median "
                          f"{r['median']:.3f} p1 {r['p1']:.3f} p99 {r['p99']:.3f}, within 10 % "
                          f"{100 * r['within_10pct']:.1f} %, {r['skipped']} skipped, "
                          f"{r['ticks_per_follower']:.0f}/{r['expected_ticks']} ticks per follower "
                          f"({r['caught_up_per_follower']:.0f} caught up; latency median "
                          f"{r['latency_ms_median']:.1f} ms, p99 {r['latency_ms_p99']:.1f} ms wall); "
                          f"error {r['mean_consensus_error_m']:.3f} m, {r['events_per_follower']:.0f} events; "
                          f"ODOMETRY {r['telemetry_rate_hz']:g} Hz, simulator at {r['sim_real_time_factor']:.2f}x; "
                          f"load {r['load_1min_before']:.2f} -> {r['load_1min_after']:.2f}"
                          + ("" if r["completed"] else f"  NOT COMPLETED: {r['reason']}"), flush=True)
    rows = table(flights)
    print("medians over the flights:")
    print(pd.DataFrame(rows).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "mission": str(MISSION.relative_to(ROOT)), "within": WITHIN,
              "telemetry_per_tick": args.telemetry_per_tick,
              "table": rows, "flights": flights}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{args.name}.json"
    path.write_text(json.dumps(result, indent=2, default=float))
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
