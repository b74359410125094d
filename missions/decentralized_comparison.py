"""The paper's flight experiment flown three ways (issue 14, item 4): centralized (the paper's own set-up: one
ground station runs every follower's law and reads every position from telemetry), decentralized with
continuous communication (one process per follower, its neighbours' states over Zenoh every tick), and
decentralized with event-triggered broadcast (`[communication] mode = "event"`, laws.broadcast), both
algorithms, in SITL.

Reported per way and algorithm (the mean over the flights, each a fresh simulator): the consensus error (Table
1's all-samples mean and the mean after 5 s, over the followers), control events and setpoint messages (over
the followers), states broadcast (over the followers someone hears: 1 and 3 in the paper's graph; follower 2
sends none), broadcasts per follower-second, the payload bytes each follower put on the middleware (its states
and its statuses), the leader's bytes each follower received, and the state latency on the middleware (median
and p95 over the followers' medians and p95s, loopback, wall ms). A flight that did not complete is listed and
left out of the means.

Output (--out, default analysis/examples/decentralized/): flights.csv (one row per flight and follower),
comparison.csv (one row per way and algorithm), README.md (the table, the command, the machine's load).

Every way flies in the simulator's lockstep (fly's default; decentralized, every follower process and the ground
station are participants), so a flight's numbers do not depend on the machine's load and `--speed max` runs as
fast as the machine allows; `--realtime` flies every way in real time (analysis/examples/decentralized/ was
written so, before lockstep covered decentralized flights).

Run: .venv/bin/python missions/decentralized_comparison.py [--repeat 3] [--speed 1|max] [--realtime]
     [--c0-m 0.02] [--out analysis/examples/decentralized] [--mission missions/paper_experiment.toml]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.markdown import markdown_table  # noqa: E402
from etasmc_sitl.fleet.mission import Mission, load_mission  # noqa: E402
from etasmc_sitl.fleet.sitl import fly_all  # noqa: E402
from etasmc_sitl.laws import broadcast  # noqa: E402
from etasmc_sitl.runlog.flight import read_records  # noqa: E402
from etasmc_sitl.runlog.stats import LATE_S  # noqa: E402

MISSION = ROOT / "missions" / "paper_experiment.toml"
WAYS = ("centralized", "continuous", "event")


def way_mission(mission: Mission, way: str, c0_m: float, seed: int) -> Mission:
    comm = dataclasses.replace(mission.communication, mode="event" if way == "event" else "continuous", c0_m=c0_m)
    return dataclasses.replace(mission, communication=comm, sim=dataclasses.replace(mission.sim, seed=seed),
                               mesh=dataclasses.replace(mission.mesh, seed=seed))


def fly_way(mission: Mission, way: str, algorithms: list[str], out: Path, speed: float,
            realtime: bool = False) -> list[dict]:
    """The algorithms flown `way` into one run folder, one row per algorithm and follower (lockstep unless
    `realtime`)."""
    fly_all(mission, algorithms, out, speed=speed, progress=False, logs=False, tlog=False,
            decentralized=way != "centralized", lockstep=False if realtime else None)
    return flight_rows(out, way, mission)


def flight_rows(out: Path, way: str, mission: Mission) -> list[dict]:
    outcomes = {o["algorithm"]: o for o in json.loads((out / "outcome.json").read_text())}
    records = read_records(out)
    heard = broadcast.listened(np.asarray(mission.graph.graph.adjacency))
    rows = []
    for alg, o in outcomes.items():
        r = records[records["algorithm"] == alg] if not records.empty else records
        for f in range(1, mission.n_followers + 1):
            g = r[r["follower"] == f] if len(r) else r
            err = np.linalg.norm(g[["xt_x_m", "xt_y_m", "xt_z_m"]].to_numpy(float), axis=1) if len(g) else np.array([])
            late = err[g["t_s"].to_numpy() >= LATE_S] if len(g) else err
            duration = float(g["t_s"].max() - g["t_s"].min()) if len(g) > 1 else np.nan
            mesh = (o.get("mesh") or {}).get(str(f), {})
            sent = mesh.get("sent", {})
            lat = mesh.get("state_latency_ms", {})
            rows.append({
                "way": way, "algorithm": alg, "follower": f, "completed": bool(o["completed"]),
                "reason": o["reason"], "law_s": duration,
                "mean_error_m": float(err.mean()) if len(err) else np.nan,
                "error_after_5s_m": float(late.mean()) if len(late) else np.nan,
                "events": int(g["event"].sum()) if len(g) else 0,
                "setpoint_messages": (o.get("setpoint_messages") or {}).get(str(f), np.nan),
                "heard": bool(heard[f - 1]),
                "broadcasts": int(g["broadcast"].sum()) if "broadcast" in g and len(g) else np.nan,
                "state_bytes": np.nan if way == "centralized" else sent.get("state", {}).get("bytes", 0),
                "status_bytes": sent.get("status", {}).get("bytes", np.nan),
                "leader_bytes_received": mesh.get("received", {}).get("leader", {}).get("bytes", np.nan),
                "state_latency_median_ms": lat.get("median", np.nan), "state_latency_p95_ms": lat.get("p95", np.nan),
            })
    return rows


def comparison(flights: pd.DataFrame) -> pd.DataFrame:
    ok = flights[flights["completed"]]
    rows = []
    for (way, alg), g in ok.groupby(["way", "algorithm"], sort=False):
        per_flight = g.groupby("repeat")
        heard = g[g["heard"]]
        seconds = heard.groupby("repeat")["law_s"].sum()
        rows.append({
            "way": way, "algorithm": alg, "flights": per_flight.ngroups,
            "mean_error_m": per_flight["mean_error_m"].mean().mean(),
            "error_after_5s_m": per_flight["error_after_5s_m"].mean().mean(),
            "events": per_flight["events"].sum().mean(),
            "setpoint_messages": per_flight["setpoint_messages"].sum().mean(),
            "broadcasts": heard.groupby("repeat")["broadcasts"].sum(min_count=1).mean(),
            "broadcasts_per_follower_s": (heard.groupby("repeat")["broadcasts"].sum(min_count=1) / seconds).mean(),
            "state_kB": per_flight["state_bytes"].sum(min_count=1).mean() / 1e3,
            "status_kB": per_flight["status_bytes"].sum(min_count=1).mean() / 1e3,
            "leader_kB_received": per_flight["leader_bytes_received"].sum(min_count=1).mean() / 1e3,
            "latency_median_ms": g["state_latency_median_ms"].median(),
            "latency_p95_ms": g["state_latency_p95_ms"].median(),
        })
    return pd.DataFrame(rows)


def report(flights: pd.DataFrame, table: pd.DataFrame, args: argparse.Namespace, load: str) -> str:
    failed = flights[~flights["completed"]].drop_duplicates(["way", "algorithm", "repeat"])
    lines = ["# The paper experiment: centralized, decentralized-continuous, decentralized-event", "",
             f"Written by `missions/decentralized_comparison.py --repeat {args.repeat} --speed "
             f"{'max' if math.isinf(args.speed) else f'{args.speed:g}'}{' --realtime' if args.realtime else ''} "
             f"--c0-m {args.c0_m:g}` on mission `{Path(args.mission).name}` (load average at the start: {load}).",
             "Means over the flights that completed; errors are the means over the followers, events, setpoint "
             "messages and bytes the sums over them; broadcasts are those of the followers someone hears (1 and "
             "3). Bytes are payload bytes (Zenoh's framing adds a few per message); the centralized way sends "
             "nothing between the followers.", "", markdown_table(table.round(4)), ""]
    if len(failed):
        lines += ["Flights that did not complete (left out of the means):", ""]
        lines += [f"- {r.way} {r.algorithm} (repeat {r.repeat}): {r.reason}" for r in failed.itertuples()]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=MISSION)
    ap.add_argument("--algorithms", default="proposed,alg37")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--speed", type=lambda v: math.inf if v == "max" else float(v), default=1.0,
                    help="the simulator's speed factor, or max (lockstep only)")
    ap.add_argument("--realtime", action="store_true", help="fly every way in real time, not in lockstep")
    ap.add_argument("--c0-m", type=float, default=0.02, help="the event mode's broadcast threshold c0 (m)")
    ap.add_argument("--ways", default=",".join(WAYS))
    ap.add_argument("--out", type=Path, default=ROOT / "analysis" / "examples" / "decentralized")
    args = ap.parse_args(argv)
    base = load_mission(args.mission)
    algorithms = args.algorithms.split(",")
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    rows = []
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="decentral-") as tmp:
        for repeat in range(args.repeat):
            for way in args.ways.split(","):
                m = way_mission(base, way, args.c0_m, seed=repeat + 1)
                for alg in algorithms:        # each on its own: fly_all stops at a flight that did not complete
                    got = fly_way(m, way, [alg], Path(tmp) / f"{way}-{alg}-{repeat}", args.speed, args.realtime)
                    for r in got:
                        r["repeat"] = repeat
                    rows += got
                    print(f"repeat {repeat} {way} {alg}: {'ok' if got[0]['completed'] else got[0]['reason']}",
                          flush=True)
                    pd.DataFrame(rows).to_csv(args.out / "flights.csv", index=False)     # kept as it goes
    flights = pd.DataFrame(rows)
    table = comparison(flights)
    table.to_csv(args.out / "comparison.csv", index=False)
    text = report(flights, table, args, load)
    (args.out / "README.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
