"""`etasmc-sitl sim`: run N simulated PX4 vehicles until SIGINT/SIGTERM (or --duration).

Prints one JSON line on stdout when every vehicle is up:
    {"event": "ready", "vehicles": [{"instance": 0, "sysid": 1, "port": 14540, "vehicle_port": 14580, ...}], "speed": 1.0, ...}
and one when it stops: {"event": "stopped", "vehicle_time_s": ..., "real_time_factor": ..., ...}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.sim.config import AIRCRAFT, SimOptions

PARENT_CHECK_S = 0.25


def _speed(text: str) -> float:
    if text.strip().lower() in ("max", "inf"):
        return math.inf
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number > 0 or 'max', got {text!r}") from None


def _home(text: str) -> GeoReference:
    parts = text.split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        lat, lon, alt = (float(p) for p in parts)
        return GeoReference(lat, lon, alt)
    except (ValueError, ConfigError) as exc:
        raise argparse.ArgumentTypeError(f"--home wants LAT,LON,ALT (degrees, degrees, metres AMSL), got {text!r}"
                                         f"{': ' + str(exc) if str(exc) else ''}") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("sim", help="run N simulated PX4 vehicles on PX4's SITL ports",
                              description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=1, metavar="N", help="number of vehicles (default 1)")
    p.add_argument("--aircraft", default="qav250", help=f"one of {', '.join(AIRCRAFT)} (default qav250)")
    p.add_argument("--wind", type=Path, default=None, metavar="FILE", help="wind table (TOML)")
    p.add_argument("--spawn", type=Path, default=None, metavar="FILE", help="spawn points (TOML, paper frame)")
    p.add_argument("--speed", type=_speed, default=1.0, metavar="S",
                   help="vehicle seconds per wall second, or 'max' (default 1)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P", help="datagram loss probability per direction")
    p.add_argument("--latency-ms", type=float, default=0.0, metavar="L", help="one-way latency, ms")
    p.add_argument("--jitter-ms", type=float, default=0.0, metavar="J", help="latency jitter (uniform +-), ms")
    p.add_argument("--base-port", type=int, default=14540, help="instance i sends to BASE+i (default 14540)")
    p.add_argument("--gcs-port", type=int, default=14550, help="heartbeats also go here (default 14550)")
    p.add_argument("--vehicle-port-base", type=int, default=None,
                   help="instance i binds this+i (default BASE+40, PX4's 14580)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind and send to (default 127.0.0.1)")
    p.add_argument("--home", type=_home, default=None, metavar="LAT,LON,ALT",
                   help="where the spawn frame's origin is (default: spawn file's [reference], else PX4's Zurich home)")
    p.add_argument("--seed", type=int, default=0, help="seed of link impairment and plant noise")
    p.add_argument("--truth", type=Path, default=None, metavar="FILE",
                   help="write each vehicle's true state, wind and drag force to this CSV (20 Hz of vehicle time)")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="stop after T seconds of vehicle time (default: run until signalled)")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop (with the stop record) when the process that started this one is gone")
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> SimOptions:
    return SimOptions(
        vehicles=args.vehicles, aircraft=args.aircraft, wind=args.wind, spawn=args.spawn, speed=args.speed,
        loss=args.loss, latency_ms=args.latency_ms, jitter_ms=args.jitter_ms, base_port=args.base_port,
        gcs_port=args.gcs_port, vehicle_port_base=args.vehicle_port_base, host=args.host, seed=args.seed,
        duration_s=args.duration, home=args.home, truth=args.truth,
    )


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.sim.server import Simulator

    options = options_from_args(args)
    for path, what in ((options.wind, "--wind"), (options.spawn, "--spawn")):
        if path is not None and not path.is_file():
            raise ConfigError(f"{what} {path}: no such file")
    stop = {"signal": None, "orphaned": False}
    parent = os.getppid()
    next_check = [0.0]

    def on_signal(signum: int, _frame: object) -> None:
        stop["signal"] = signum

    def should_stop() -> bool:
        if stop["signal"] is not None:
            return True
        if args.exit_with_parent:
            now = time.monotonic()
            if now >= next_check[0]:            # a syscall per loop pass is too many: 4 times a second
                next_check[0] = now + PARENT_CHECK_S
                if os.getppid() != parent:
                    stop["orphaned"] = True
        return stop["orphaned"]

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        with Simulator(options) as sim:
            _emit(sim.ready_record())
            sim.run(should_stop)
            record = sim.stopped_record()
            record["signal"] = signal.Signals(stop["signal"]).name if stop["signal"] else None
            record["parent_gone"] = stop["orphaned"]
            try:
                _emit(record)
            except BrokenPipeError:             # nobody reads our stdout any more (the parent is gone)
                pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def _emit(record: dict) -> None:
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()
