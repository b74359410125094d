"""Event-triggered broadcast against continuous communication (issue 14's benchmark): broadcasts per follower-second
at (nearly) equal consensus error, in the numerical study and in SITL, and the middleware's latency in flight.
Prints its figures and writes benchmarks/results/broadcast.json.

Numerics: missions/broadcast_threshold.py's sweep (missions/numerical_study_broadcast.toml, 30 s at 1 ms, the
paper's coupling mu = 0.1 and ten times it, a fixed and a decaying threshold), and its answer: per algorithm the
largest c0 whose mean consensus error after 5 s is within 10 % of continuous communication's, and the
broadcasts per follower-second it costs.

SITL: the paper experiment (missions/paper_experiment.toml) flown decentralized (`fly --decentralized`, one
process per follower, Zenoh on loopback), continuous and event with a fixed threshold c0 over --c0-m, both
algorithms, --repeat flights each at --speed; the same answer from the flights (medians over the repeats of
the error after 5 s over the followers, and of the broadcasts per follower-second of the followers someone
hears); and the state latency on the middleware the followers measured in flight (median over flights of each
follower's median and p95, wall ms).

Run: .venv/bin/python benchmarks/broadcast.py [--repeat 2] [--speed 1] [--realtime] [--c0-m 0.01,0.02,0.05,0.1]
     [--skip-numerics] [--skip-sitl]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "missions"))

import broadcast_threshold as bt  # noqa: E402
import decentralized_comparison as dc  # noqa: E402

from etasmc_sitl.fleet.mission import load_mission  # noqa: E402
from etasmc_sitl.numerics.scenario import load_scenario  # noqa: E402

WITHIN = 0.10
RESULTS = ROOT / "benchmarks" / "results" / "broadcast.json"


def numerics() -> list[dict]:
    df = bt.sweep(load_scenario(bt.MISSION))
    ans = bt.answers(df)
    return ans.replace({np.nan: None}).to_dict("records")


def sitl(c0s: list[float], repeat: int, speed: float, algorithms: list[str],
         realtime: bool = False) -> tuple[list[dict], list[dict]]:
    base = load_mission(dc.MISSION)
    rows = []
    with tempfile.TemporaryDirectory(prefix="broadcast-") as tmp:
        for r in range(repeat):
            cells = [("continuous", None)] + [("event", c0) for c0 in c0s]
            for way, c0 in cells:
                m = dc.way_mission(base, way, c0 if c0 is not None else base.communication.c0_m, seed=r + 1)
                for alg in algorithms:
                    got = dc.fly_way(m, way, [alg], Path(tmp) / f"{way}-{c0}-{alg}-{r}", speed, realtime)
                    for g in got:
                        g.update(repeat=r, c0_m=c0)
                    rows += got
                    print(f"repeat {r} {way} c0={c0} {alg}: {'ok' if got[0]['completed'] else got[0]['reason']}",
                          flush=True)
    flights = pd.DataFrame(rows)
    cells = []
    for (alg, way, c0), g in flights.groupby(["algorithm", "way", flights["c0_m"].fillna(-1.0)], sort=False):
        ok = g[g["completed"]]
        per = ok.groupby("repeat")
        heard = ok[ok["heard"]].groupby("repeat")
        rate = heard["broadcasts"].sum() / heard["law_s"].sum()
        cells.append({"algorithm": alg, "communication": way, "c0_m": None if c0 < 0 else c0,
                      "flights": int(g["repeat"].nunique()), "completed": int(per.ngroups),
                      "error_after_5s_m": float(per["error_after_5s_m"].mean().median()) if per.ngroups else None,
                      "worst_follower_error_after_5s_m":
                          float(per["error_after_5s_m"].max().median()) if per.ngroups else None,
                      "broadcasts_per_follower_s": float(rate.median()) if len(rate) else None,
                      "events": float(per["events"].sum().median()) if per.ngroups else None,
                      "latency_median_ms": float(ok["state_latency_median_ms"].median()),
                      "latency_p95_ms": float(ok["state_latency_p95_ms"].median())})
    answer = []
    table = pd.DataFrame(cells)
    for alg, g in table.groupby("algorithm", sort=False):
        ref = g[g["communication"] == "continuous"].iloc[0]
        ev = g[(g["communication"] == "event") & g["error_after_5s_m"].notna()]
        ok = ev[ev["error_after_5s_m"] <= (1 + WITHIN) * ref["error_after_5s_m"]]
        best = ok.loc[ok["c0_m"].idxmax()] if len(ok) else None
        answer.append({"algorithm": alg, "continuous_error_after_5s_m": ref["error_after_5s_m"],
                       "continuous_broadcasts_per_follower_s": ref["broadcasts_per_follower_s"],
                       "largest_c0_within_m": None if best is None else best["c0_m"],
                       "error_after_5s_m": None if best is None else best["error_after_5s_m"],
                       "broadcasts_per_follower_s": None if best is None else best["broadcasts_per_follower_s"]})
    return cells, answer


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--realtime", action="store_true",
                    help="fly in real time (the committed results were; the default is lockstep)")
    ap.add_argument("--c0-m", default="0.01,0.02,0.05,0.1")
    ap.add_argument("--algorithms", default="proposed,alg37")
    ap.add_argument("--skip-numerics", action="store_true")
    ap.add_argument("--skip-sitl", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    result = json.loads(args.out.read_text()) if args.out.is_file() else {}
    result["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                         "load_1min": os.getloadavg()[0]}
    if not args.skip_numerics:
        result["numerics"] = numerics()
        print(pd.DataFrame(result["numerics"]).to_string(index=False))
    if not args.skip_sitl:
        cells, answer = sitl([float(c) for c in args.c0_m.split(",")], args.repeat, args.speed,
                             args.algorithms.split(","), args.realtime)
        result["sitl"] = {"repeat": args.repeat, "speed": args.speed, "clock": "realtime" if args.realtime else
                          "lockstep", "cells": cells, "answer": answer}
        print(pd.DataFrame(cells).to_string(index=False))
        print(pd.DataFrame(answer).to_string(index=False))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2, default=float))
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
