"""Speed of `etasmc-sitl sim`: wall time and real-time factor with 3, 10, 25 vehicles hovering.

Each run builds the simulator in-process exactly as the CLI does (plants, shims, one UDP socket
per vehicle, telemetry streaming at the default rates to bound sink sockets on the API ports),
arms and takes off every vehicle through MAVLink bytes, lets them settle, then runs `--duration`
seconds of vehicle time as fast as the machine allows (speed 'max'). Real-time factor = vehicle
seconds / wall seconds; the median of `--repeats` runs is reported. Goal: 25 vehicles >= 1x.

`--live N,...` adds the realistic check: `etasmc-sitl sim --speed 1` as a subprocess, one MAVSDK
program flying every vehicle into an offboard hover (20 Hz setpoint streams), held `--live-hold`
seconds; reported: the simulator's achieved real-time factor and how often it fell behind.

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


def live_run(aircraft: str, n: int, hold_s: float) -> dict:
    """The sim as a subprocess at speed 1, all vehicles in offboard hover through one MAVSDK."""
    import asyncio
    import selectors
    import signal
    import subprocess

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    base = _free_base(n)
    proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "sim", "--vehicles", str(n), "--aircraft",
                             aircraft, "--base-port", str(base), "--gcs-port", str(base + 150)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    async def fly() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            for i in range(n):
                await m.add_any_connection(f"udpin://0.0.0.0:{base + i}")
            async with asyncio.timeout(60):
                systems = {}
                while len(systems) < n:
                    for sy in await m.get_systems():
                        systems[await sy.get_system_id()] = sy
                    await asyncio.sleep(0.2)

            keep = []        # MAVSDK plugins stop their streams when garbage-collected: hold them

            async def one(sy) -> None:
                tel, act, off = TelemetryAsync(sy), ActionAsync(sy), OffboardAsync(sy)
                keep.append((tel, act, off))
                async for h in tel.subscribe_health():
                    if h.is_armable and h.is_home_position_ok:
                        break
                for call in (lambda: act.set_takeoff_altitude(0.5), act.arm, act.takeoff):
                    for attempt in range(4):
                        try:
                            await call()
                            break
                        except Exception:
                            if attempt == 3:
                                raise
                async for p in tel.subscribe_position_velocity_ned():
                    if p.position.down_m < -0.44:
                        break
                await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
                await off.start()

            async with asyncio.timeout(120):
                async with asyncio.TaskGroup() as tg:
                    for sy in systems.values():
                        tg.create_task(one(sy))
            await asyncio.sleep(hold_s)

    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(60):
            raise RuntimeError("no ready line within 60 s")
        proc.stdout.readline()
        asyncio.run(fly())
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    stopped = json.loads(out.strip().splitlines()[-1])
    return {"aircraft": aircraft, "vehicles": n, "speed_asked": 1.0, "hold_s": hold_s,
            "real_time_factor": stopped["real_time_factor"], "lag_resets": stopped["lag_resets"],
            "vehicle_time_s": stopped["vehicle_time_s"], "setpoints_received": stopped["counters"]["setpoints"]}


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
    ap.add_argument("--live", default="25", help="vehicle counts for the live MAVSDK check ('' to skip)")
    ap.add_argument("--live-hold", type=float, default=10.0, help="seconds of offboard hover in the live check")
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
    live = []
    for n in [int(x) for x in args.live.split(",") if x.strip()]:
        row = live_run("qav250", n, args.live_hold)
        live.append(row)
        print(f"live qav250 {n:3d} vehicles, speed 1, MAVSDK offboard hover {args.live_hold} s: achieved "
              f"{row['real_time_factor']}x, fell behind {row['lag_resets']} times", flush=True)
    goal = next((r for r in results if r["aircraft"] == "qav250" and r["vehicles"] == 25), None)
    record = {
        "benchmark": "sim", "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform()},
        "method": "in-process Simulator, speed max, hover after takeoff, default telemetry rates to bound "
                  "sinks; median of repeats",
        "results": results,
        "live": live,
        "goal": "qav250, 25 vehicles, >= 1x real time",
        "goal_met": None if goal is None else goal["rtf_median"] >= 1.0,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out / 'sim.json'}; goal met: {record['goal_met']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
