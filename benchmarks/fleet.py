"""Speed of the SITL flight experiment. Prints its figures and writes benchmarks/results/fleet.json.

1. Wall time of `fly missions/paper_experiment.toml` (both algorithms, simulator started by `fly`) at
   speed factors 1, 5, 10 (and higher, --speeds), and how far each summary is from the speed-1 one:
   the largest relative difference, over algorithms and followers, of the mean consensus error and
   of the event count. The highest speed whose summary stays within 20 % is reported.
2. The law tick's cost per follower (FollowerLaw.tick, the code the fleet runs), per algorithm, median
   of several runs of 2000 ticks.

Run: .venv/bin/python benchmarks/fleet.py [--speeds 1,5,10,15] [--repeat 3] [--out benchmarks/results]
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

from etasmc_sitl.fleet.law import FollowerLaw
from etasmc_sitl.laws import registry
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "paper_experiment.toml"


def fly_once(speed: float, velocity_loop: str | None = None, realtime: bool = False) -> tuple[float, pd.DataFrame, bool]:
    mission = load_mission(MISSION)
    if velocity_loop:
        mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, velocity_loop=velocity_loop))
    # each algorithm on its own fly_all: a flight that a safety stop ends does not leave the other unflown
    # (fly_all stops at the first failed flight)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        results = [fly_all(mission, [alg], Path(d) / f"run-{alg}", speed=speed, progress=False,
                           lockstep=False if realtime else None)
                   for alg in mission.algorithms]
        wall = time.perf_counter() - t0
        ok = all(o.completed for r in results for o in r.outcomes)
        return wall, pd.concat([r.summary for r in results], ignore_index=True), ok


def verdict(summary: pd.DataFrame) -> dict:
    """Is the proposed law's mean consensus error below Alg 37's for every follower? (False when either law
    has no summary: its flight did not get that far.)"""
    s = summary.set_index(["algorithm", "follower"])["mean_consensus_error_m"]
    pair = (registry.proposed_law().name, registry.flight_baseline().name)
    missing = sorted(set(pair) - set(summary["algorithm"]))
    if missing:
        return {"proposed_better_for_every_follower": False, "missing": missing}
    p, b = s[pair[0]], s[pair[1]]
    return {"proposed_better_for_every_follower": bool((p < b).all()),
            f"{pair[0]}_mean_error_m": [round(float(x), 4) for x in p],
            f"{pair[1]}_mean_error_m": [round(float(x), 4) for x in b]}


def deviation(summary: pd.DataFrame, reference: pd.DataFrame) -> dict:
    """The largest relative difference from the reference flight (inf where a row of it is missing)."""
    a = summary.set_index(["algorithm", "follower"]).reindex(reference.set_index(["algorithm", "follower"]).index)
    b = reference.set_index(["algorithm", "follower"])
    err = (a["mean_consensus_error_m"] / b["mean_consensus_error_m"] - 1).abs().fillna(math.inf).max()
    ev = (a["events"] / b["events"] - 1).abs().fillna(math.inf).max()
    return {"max_rel_diff_mean_error": float(err), "max_rel_diff_events": float(ev)}


def tick_cost(repeat: int) -> dict:
    mission = load_mission(MISSION)
    out = {}
    rng = np.random.default_rng(0)
    for alg in ("proposed", "alg37", "alg27"):
        runs = []
        for _ in range(repeat):
            law = FollowerLaw(registry.law(alg), mission.params(alg), mission.graph.graph, 0)
            xts = rng.normal(0, 0.2, (2000, 3, 3))
            t0 = time.perf_counter()
            for xt in xts:
                law.tick(xt, 0.02, np.zeros(3), 3.0)
            runs.append((time.perf_counter() - t0) / len(xts))
        out[alg] = {"median_us": 1e6 * statistics.median(runs), "runs_us": [1e6 * r for r in runs]}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="1,5,10,15")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--velocity-loop", default=None,
                    help="override the mission's [sim] velocity_loop (the README's table: stiff; the mission's own: "
                         "px4_default, to be flown at speed 1)")
    ap.add_argument("--realtime", action="store_true",
                    help="fly in real time (as before lockstep): how far the speed factor moves the summaries; in "
                         "lockstep, fly's default, every speed gives the same flight")
    args = ap.parse_args()
    speeds = [float(s) for s in args.speeds.split(",")]
    costs = tick_cost(max(args.repeat, 3))
    for alg, c in costs.items():
        print(f"law tick, {alg}: median {c['median_us']:.0f} us per follower")
    rows = []
    reference = None
    for speed in speeds:
        walls, devs, oks = [], [], []
        for _ in range(args.repeat):
            wall, summary, ok = fly_once(speed, args.velocity_loop, args.realtime)
            walls.append(wall)
            oks.append(ok)
            if reference is None:
                reference = summary          # the first speed-1 flight is the reference
            devs.append(deviation(summary, reference) | verdict(summary))
        row = {"speed": speed, "wall_s_median": statistics.median(walls), "wall_s": walls, "completed": oks,
               "max_rel_diff_mean_error_median": statistics.median(d["max_rel_diff_mean_error"] for d in devs),
               "max_rel_diff_events_median": statistics.median(d["max_rel_diff_events"] for d in devs),
               "proposed_better_every_follower_runs": sum(d["proposed_better_for_every_follower"] for d in devs),
               "runs": devs}
        rows.append(row)
        print(f"speed {speed:4g}: wall {row['wall_s_median']:6.1f} s (median of {args.repeat}); against speed 1: "
              f"mean error within {100 * row['max_rel_diff_mean_error_median']:.0f} %, events within "
              f"{100 * row['max_rel_diff_events_median']:.0f} %; proposed below Alg 37 for every follower in "
              f"{row['proposed_better_every_follower_runs']} of {args.repeat} flights", flush=True)
    within = [r["speed"] for r in rows if r["max_rel_diff_mean_error_median"] <= 0.2 and all(r["completed"])]
    best = max(within) if within else None
    print(f"highest speed with the summary (mean error) within 20 % of speed 1: {best}")
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "mission": str(MISSION.relative_to(ROOT)), "law_tick_cost": costs, "speeds": rows,
              "highest_speed_within_20pct": best}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fleet.json").write_text(json.dumps(result, indent=2))
    print(f"written {args.out / 'fleet.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
