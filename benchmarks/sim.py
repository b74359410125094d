"""Speed of `etasmc-sitl sim`: wall time and real-time factor with 3, 10, 25 vehicles hovering.

Each run builds the simulator in-process exactly as the CLI does (plants, shims, one UDP socket
per vehicle, telemetry streaming at the default rates to bound sink sockets on the API ports),
arms and takes off every vehicle through MAVLink bytes, lets them settle, then runs `--duration`
seconds of vehicle time as fast as the machine allows (speed 'max'). Real-time factor = vehicle
seconds / wall seconds; the median of `--repeats` runs is reported. Goal: 25 vehicles >= 1x.

    .venv/bin/python benchmarks/sim.py --out benchmarks/results
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import socket
import statistics
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.sim.config import SimOptions
from etasmc_sitl.sim.server import Simulator

NAN = math.nan


def _free_base(n: int) -> int:
    for base in range(41000, 60000, 200):
        socks = []
        try:
            for p in [*range(base, base + n), *range(base + 40, base + 40 + n), base + 150]:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


def one_run(aircraft: str, n: int, duration_s: float, settle_s: float) -> dict:
    base = _free_base(n)
    opts = SimOptions(vehicles=n, aircraft=aircraft, speed=math.inf, base_port=base, gcs_port=base + 150,
                      duration_s=settle_s)
    sinks = []
    for i in range(n):                          # a listener on every API port, as MAVSDK would be
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        sinks.append(s)
    try:
        with Simulator(opts) as sim:
            gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
            for sv in sim.vehicles:
                sv.shim.receive(gcs.param_set_encode(sv.sysid, 1, b"MIS_TAKEOFF_ALT", 0.5, 9).pack(gcs))
                sv.shim.receive(gcs.param_set_encode(sv.sysid, 1, b"COM_DISARM_PRFLT", -1.0, 9).pack(gcs))
                sv.shim.receive(gcs.command_long_encode(sv.sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs))
                sv.shim.receive(gcs.command_long_encode(sv.sysid, 1, 22, 0, *[NAN] * 7).pack(gcs))
            sim.run()                           # settle into the hover (not timed)
            hovering = all(sv.shim.armed and not sv.shim.vehicle.state().landed for sv in sim.vehicles)
            sim.options = _with_duration(opts, duration_s)
            tx0 = sum(sv.shim.counters.tx_messages for sv in sim.vehicles)
            stats = sim.run()
            tx = sum(sv.shim.counters.tx_messages for sv in sim.vehicles) - tx0
    finally:
        for s in sinks:
            s.close()
    return {"wall_s": stats.wall_s, "vehicle_s": stats.vehicle_time_s, "rtf": stats.real_time_factor,
            "hovering": hovering, "tx_messages_per_vehicle_s": tx / (n * stats.vehicle_time_s)}


def _with_duration(opts: SimOptions, duration_s: float) -> SimOptions:
    import dataclasses

    return dataclasses.replace(opts, duration_s=duration_s)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for sim.json")
    ap.add_argument("--vehicles", default="3,10,25")
    ap.add_argument("--aircraft", default="qav250,kinematic")
    ap.add_argument("--duration", type=float, default=5.0, help="timed vehicle seconds per run")
    ap.add_argument("--settle", type=float, default=4.0, help="untimed vehicle seconds to reach the hover")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.vehicles.split(",")]
    results = []
    for aircraft in args.aircraft.split(","):
        for n in counts:
            runs = [one_run(aircraft, n, args.duration, args.settle) for _ in range(args.repeats)]
            row = {
                "aircraft": aircraft, "vehicles": n, "vehicle_s_per_run": args.duration,
                "wall_s_median": statistics.median(r["wall_s"] for r in runs),
                "rtf_median": statistics.median(r["rtf"] for r in runs),
                "rtf_runs": [round(r["rtf"], 3) for r in runs],
                "all_hovering": all(r["hovering"] for r in runs),
                "tx_messages_per_vehicle_s": round(statistics.median(r["tx_messages_per_vehicle_s"] for r in runs), 1),
            }
            results.append(row)
            print(f"{aircraft:>9} {n:3d} vehicles: {row['wall_s_median']:7.3f} s wall for {args.duration} s "
                  f"-> {row['rtf_median']:6.2f}x real time (runs {row['rtf_runs']}), "
                  f"{row['tx_messages_per_vehicle_s']} msgs/vehicle-s", flush=True)
    goal = next((r for r in results if r["aircraft"] == "qav250" and r["vehicles"] == 25), None)
    record = {
        "benchmark": "sim", "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform()},
        "method": "in-process Simulator, speed max, hover after takeoff, default telemetry rates to bound "
                  "sinks; median of repeats",
        "results": results,
        "goal": "qav250, 25 vehicles, >= 1x real time",
        "goal_met": None if goal is None else goal["rtf_median"] >= 1.0,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out / 'sim.json'}; goal met: {record['goal_met']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
