"""Lockstep's speed (issue 22, item 6). Prints its figures and writes benchmarks/results/lockstep.json.

Flies, in lockstep at speed max (the simulator started by `fly_all`, no ULog download, no ground tlog), one
algorithm (--algorithm, default proposed) on three fleets:

    paper   missions/paper_experiment.toml, 3 followers
    8       missions/formation_8.toml, 8 followers
    25      formation_8's mission on a 5 x 5 grid: 25 followers, each row a chain behind the leader

--repeat times each (median reported), on a quiet machine and again with two CPU-bound processes running
(`--load`: one busy loop per core, as the acceptance asks). Per flight: the wall time of the flight (fly's own,
`outcome.wall_s`), the whole call's wall time (simulator start-up and shutdown included) and the vehicle seconds
the simulator ran per wall second (its stop record: vehicle_time_s / wall_s, standing still included), and the
summary's mean consensus error and events, whose spread across repeats and load must be zero (lockstep repeats
to the last bit).

With --realtime-speed S (default 5) the paper flight is also flown in real time at speed S, --repeat times: the
ratio of its median whole-call wall time to lockstep's at speed max is the acceptance's factor (> 1: lockstep
is faster).

Run: .venv/bin/python benchmarks/lockstep.py [--fleets paper,8,25] [--repeat 3] [--no-load] [--algorithm proposed]
                                              [--realtime-speed 5] [--out benchmarks/results]
(the fleets flown are updated in an existing lockstep.json, the others kept: `--fleets 25 --repeat 1` adds the
slow one to a file of the others' medians of 3)
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

import pandas as pd

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


def grid_mission(folder: Path, rows: int = 5, cols: int = 5) -> Path:
    """formation_8's mission with rows x cols followers: column 0 hears the leader, the others the one ahead."""
    import tomli_w

    data = tomllib.loads((MISSIONS / "formation_8.toml").read_text())
    data["sim"]["wind"] = str((MISSIONS / data["sim"]["wind"]).resolve())
    n = rows * cols
    adjacency = [[0] * n for _ in range(n)]
    leader = [0] * n
    delta, spawn = [], []
    x0, y0 = data["sequence"]["leader_start"][:2]
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            if c == 0:
                leader[k] = 1
            else:
                adjacency[k][k - 1] = 1
            d = [1.0 + c, float(r - rows // 2), 0.0]
            delta.append(d)
            spawn.append([x0 - d[0] + 0.1, y0 - d[1]])      # each at its slot (x_i = x0 - delta_i)
    data["name"] = f"grid_{n}"
    data["description"] = f"{n} QAV250 followers on a {rows} x {cols} grid (benchmarks/lockstep.py)"
    data["graph"] = {"adjacency": adjacency, "leader": leader}
    data["formation"] = {"delta": delta}
    data["sim"]["spawn"] = spawn
    path = folder / f"grid_{n}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def _burn() -> None:
    while True:
        pass


def fly(mission_path: Path, algorithm: str, speed: float, lockstep: bool) -> dict:
    mission = load_mission(mission_path)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run"
        t0 = time.monotonic()
        result = fly_all(mission, [algorithm], out, speed=speed, progress=False, logs=False, tlog=False,
                         lockstep=lockstep)
        call_s = time.monotonic() - t0
        (o,) = result.outcomes
        stop = json.loads((out / f"sim-{algorithm}.json").read_text())
        summary = pd.read_csv(out / "summary.csv")
    return {"completed": o.completed, "reason": o.reason, "clock": o.clock, "flight_wall_s": round(o.wall_s, 3),
            "call_wall_s": round(call_s, 3), "vehicle_s": stop["vehicle_time_s"],
            "vehicle_s_per_wall_s": round(stop["vehicle_time_s"] / stop["wall_s"], 3),
            "mean_consensus_error_m": [round(float(v), 9) for v in summary["mean_consensus_error_m"]],
            "events": [int(v) for v in summary["events"]], "load_1min": round(os.getloadavg()[0], 2)}


def series(runs: list[dict]) -> dict:
    keys = ("flight_wall_s", "call_wall_s", "vehicle_s_per_wall_s")
    out = {k: statistics.median(r[k] for r in runs) for k in keys}
    out["all_completed"] = all(r["completed"] for r in runs)
    out["repeats_agree"] = all(r["events"] == runs[0]["events"]
                               and r["mean_consensus_error_m"] == runs[0]["mean_consensus_error_m"] for r in runs)
    out["runs"] = runs
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fleets", default="paper,8,25")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-load", action="store_true", help="skip the runs with two CPU-bound jobs")
    ap.add_argument("--algorithm", default="proposed")
    ap.add_argument("--realtime-speed", type=float, default=5.0, help="0: skip the real-time comparison")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        paths = {"paper": MISSIONS / "paper_experiment.toml", "8": MISSIONS / "formation_8.toml",
                 "25": grid_mission(Path(d))}
        fleets = [f.strip() for f in args.fleets.split(",") if f.strip()]
        results: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
                         "algorithm": args.algorithm, "repeat": args.repeat, "lockstep_max": {}}
        for load in ([False] if args.no_load else [False, True]):
            burners = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(2 if load else 0)]
            for b in burners:
                b.start()
            try:
                for fleet in fleets:
                    runs = [fly(paths[fleet], args.algorithm, math.inf, True) for _ in range(args.repeat)]
                    s = series(runs)
                    results["lockstep_max"][f"{fleet}{' loaded' if load else ''}"] = s
                    print(f"lockstep max, {fleet:>5} followers{' + 2 CPU-bound jobs' if load else ''}: flight "
                          f"{s['flight_wall_s']:.1f} s wall (whole call {s['call_wall_s']:.1f} s), "
                          f"{s['vehicle_s_per_wall_s']:.2f} vehicle s per wall s, repeats agree: "
                          f"{s['repeats_agree']}", flush=True)
            finally:
                for b in burners:
                    b.terminate()
        for fleet in fleets:
            quiet, loaded = results["lockstep_max"].get(fleet), results["lockstep_max"].get(f"{fleet} loaded")
            if quiet and loaded:
                same = (quiet["runs"][0]["events"] == loaded["runs"][0]["events"] and
                        quiet["runs"][0]["mean_consensus_error_m"] == loaded["runs"][0]["mean_consensus_error_m"])
                results["lockstep_max"][fleet]["same_loaded_and_quiet"] = same
                print(f"  {fleet}: the same result loaded and quiet: {same}")
        if args.realtime_speed > 0 and "paper" in fleets:
            runs = [fly(paths["paper"], args.algorithm, args.realtime_speed, False) for _ in range(args.repeat)]
            s = series(runs)
            ls = results["lockstep_max"]["paper"]
            s["lockstep_max_faster_by"] = round(s["call_wall_s"] / ls["call_wall_s"], 3)
            s["lockstep_max_faster_by_flight"] = round(s["flight_wall_s"] / ls["flight_wall_s"], 3)
            results[f"realtime_speed_{args.realtime_speed:g}"] = s
            print(f"real time speed {args.realtime_speed:g}, paper: flight {s['flight_wall_s']:.1f} s wall (whole "
                  f"call {s['call_wall_s']:.1f} s); lockstep max / real time: x{s['lockstep_max_faster_by']:.2f} "
                  f"faster by the whole call, x{s['lockstep_max_faster_by_flight']:.2f} by the flight (< 1: slower)")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "lockstep.json"
    if path.is_file():          # the fleets not flown this time keep their figures (each series has its own runs)
        old = json.loads(path.read_text())
        results["lockstep_max"] = old.get("lockstep_max", {}) | results["lockstep_max"]
        results = old | results
    path.write_text(json.dumps(results, indent=2))
    print(f"written: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
