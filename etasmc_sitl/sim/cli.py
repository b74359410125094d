"""`etasmc-sitl sim`: run N simulated PX4 vehicles until SIGINT/SIGTERM (or --duration).

Prints one JSON line on stdout when every vehicle is up:
    {"event": "ready", "vehicles": [{"instance": 0, "sysid": 1, "port": 14540, "vehicle_port": 14580, ...}], "speed": 1.0, ...}
and one when it stops: {"event": "stopped", "vehicle_time_s": ..., "real_time_factor": ..., ...}.
With --mocap-port both carry a "mocap" record (ports, rate, impairments; frames sent, untracked body-frames,
bad datagrams); --param NAME=VALUE sets a PX4 parameter's initial value on every vehicle, --velocity-loop NAME
those of a velocity-loop profile (the ready record's "params" lists them all). Each vehicle in
the ready record names its "log_dir" (ULogs, served over MAVLink's log protocol) and its "tlog" (or null).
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
from etasmc_sitl.runlog import windmap
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.sim.config import (AIRCRAFT, DEFAULT_MOCAP_GROUP, DEFAULT_VELOCITY_LOOP, TRANSMISSIONS, VELOCITY_LOOPS,
                                    MocapOptions, SimOptions, initial_params, parse_dropout)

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
    p.add_argument("--wind-map", type=Path, default=None, metavar="FILE",
                   help="write the wind field on a grid to this CSV once, at start-up (runlog.windmap)")
    p.add_argument("--wind-map-area", default=None, metavar="XMIN,XMAX,YMIN,YMAX",
                   help="the wind map's area, paper frame, metres, given as --wind-map-area=... when it starts with "
                        "a minus sign (default: the spawn points and the fan's outlet, widened by "
                        f"{windmap.MARGIN_M:g} m)")
    p.add_argument("--wind-map-heights-m", default=None, metavar="Z[,Z...]",
                   help="the wind map's heights, z up (default: "
                        f"{','.join(f'{z:g}' for z in windmap.DEFAULT_HEIGHTS_M)})")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="stop after T seconds of vehicle time (default: run until signalled)")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop (with the stop record) when the process that started this one is gone")
    p.add_argument("--tlog-dir", type=Path, default=None, metavar="DIR",
                   help="write DIR/vehicle-{sysid}.tlog: every MAVLink packet each vehicle sends and receives "
                        "(received: after the link impairment), timestamped as MAVProxy/QGroundControl do")
    p.add_argument("--log-dir", type=Path, default=None, metavar="DIR",
                   help="keep each vehicle's ULogs (one per flight, arming to disarming) in DIR/vehicle-{sysid}/ "
                        "(default: a temporary directory, removed when the simulator exits)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="initial value of a PX4 parameter on every vehicle, like an airframe file (repeatable)")
    p.add_argument("--lockstep", nargs="?", type=int, const=1, default=None, metavar="N",
                   help="lockstep: vehicle time waits for N participants (default 1: one ground station) to act on "
                        "what they were sent (etasmc_sitl.lockstep: a side channel on loopback, its port in the "
                        "ready record); with --speed S it also runs no faster than S x real time, 'max' as fast as "
                        "the machine allows")
    p.add_argument("--lockstep-port", type=int, default=0, metavar="PORT",
                   help="the lockstep side channel's UDP port (default 0: a free one)")
    p.add_argument("--lockstep-silence-s", type=float, default=5.0, metavar="S",
                   help="a participant silent this long (wall seconds) while waited for makes the simulator leave "
                        "lockstep and run in real time, so PX4's failsafes act (default 5)")
    p.add_argument("--stop-record", type=Path, default=None, metavar="FILE",
                   help="also write the stop record to FILE (a parent that was killed cannot read it from stdout)")
    p.add_argument("--velocity-loop", default=None, metavar="NAME",
                   help=f"the position/velocity loops' gain profile, one of {', '.join(VELOCITY_LOOPS)}: its "
                        "MPC_* values become every vehicle's initial parameters (a --param of one of them wins); "
                        f"px4_default is a stock PX4 QAV250 (default: the vehicles' own, {DEFAULT_VELOCITY_LOOP})")
    m = p.add_argument_group("motion capture", "an OptiTrack NatNet 3.1 server: one rigid body uav{sysid} per "
                             "vehicle, frames on the vehicle clock (etasmc_sitl.sim.mocap)")
    m.add_argument("--mocap-port", type=int, default=0, metavar="PORT",
                   help="NatNet command port (default 0: no mocap server)")
    m.add_argument("--mocap-data-port", type=int, default=None, metavar="PORT",
                   help="where frames go (default: command port + 1)")
    m.add_argument("--mocap-group", default=None, metavar="ADDR",
                   help=f"multicast group of the frames (default {DEFAULT_MOCAP_GROUP})")
    m.add_argument("--mocap-interface", default=None, metavar="ADDR",
                   help="address to serve on and send multicast from (default 127.0.0.1)")
    m.add_argument("--mocap-rate-hz", type=float, default=None, metavar="HZ",
                   help="frames per second of vehicle time, 1..1000 (default 100)")
    m.add_argument("--mocap-noise-m", type=float, default=None, metavar="STD",
                   help="Gaussian noise on each position coordinate, metres (default 0)")
    m.add_argument("--mocap-latency-ms", type=float, default=None, metavar="MS",
                   help="exposure to sending, ms of vehicle time (default 0)")
    m.add_argument("--mocap-dropout", action="append", default=[], metavar="BODY:START_S:DURATION_S",
                   help="body (uav2 or 2) untracked from vehicle time START_S for DURATION_S (repeatable)")
    m.add_argument("--mocap-dropout-rate", type=float, default=None, metavar="P",
                   help="probability that a body is untracked in a frame (default 0)")
    m.add_argument("--mocap-origin", default=None, metavar="X,Y,Z",
                   help="the room frame's origin in the paper frame, metres (default 0,0,0)")
    m.add_argument("--mocap-yaw-deg", type=float, default=None, metavar="DEG",
                   help="the room frame's x axis from the paper frame's x, counter-clockwise (default 0)")
    m.add_argument("--mocap-transmission", default=None, metavar="MODE",
                   help=f"where frames go, one of {', '.join(TRANSMISSIONS)}: multicast and unicast are Motive's "
                        "two transmission types; both (the default) multicasts and also unicasts to every client "
                        "that sends NAT_KEEPALIVE, as NatNet clients in unicast mode do (docs/mocap.md)")
    p.set_defaults(func=run)


_MOCAP_FLAGS = {"mocap_data_port": "data_port", "mocap_group": "group", "mocap_interface": "interface",
                "mocap_rate_hz": "rate_hz", "mocap_noise_m": "noise_m", "mocap_latency_ms": "latency_ms",
                "mocap_dropout_rate": "dropout_rate", "mocap_yaw_deg": "yaw_deg",
                "mocap_transmission": "transmission"}


def _triple(flag: str, text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, z = (float(v) for v in parts)
    except ValueError:
        raise ConfigError(f"{flag} = {text!r}: expected X,Y,Z (three numbers, metres, paper frame)") from None
    return x, y, z


def _params(items: list[str]) -> tuple[tuple[str, float], ...]:
    out = []
    for text in items:
        name, sep, value = text.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out.append((name.strip(), float(value)))
        except ValueError:
            raise ConfigError(f"--param = {text!r}: expected NAME=VALUE, a PX4 parameter name and a number "
                              "(e.g. MPC_XY_VEL_MAX=5)") from None
    return tuple(out)


def mocap_options_from_args(args: argparse.Namespace) -> MocapOptions | None:
    given = {key: getattr(args, flag) for flag, key in _MOCAP_FLAGS.items() if getattr(args, flag) is not None}
    if args.mocap_origin is not None:
        given["origin_m"] = _triple("--mocap-origin", args.mocap_origin)
    if args.mocap_dropout:
        given["dropouts"] = tuple(parse_dropout(d) for d in args.mocap_dropout)
    if not args.mocap_port:
        if given:
            flags = {v: k for k, v in _MOCAP_FLAGS.items()} | {"origin_m": "mocap_origin", "dropouts": "mocap_dropout"}
            raise ConfigError(f"--{flags[next(iter(given))].replace('_', '-')} needs --mocap-port "
                              "(without it there is no mocap server)")
        return None
    return MocapOptions(port=args.mocap_port, **given)


def options_from_args(args: argparse.Namespace) -> SimOptions:
    return SimOptions(
        vehicles=args.vehicles, aircraft=args.aircraft, wind=args.wind, spawn=args.spawn, speed=args.speed,
        loss=args.loss, latency_ms=args.latency_ms, jitter_ms=args.jitter_ms, base_port=args.base_port,
        gcs_port=args.gcs_port, vehicle_port_base=args.vehicle_port_base, host=args.host, seed=args.seed,
        duration_s=args.duration, home=args.home, truth=args.truth,
        mocap=mocap_options_from_args(args),
        params=initial_params(args.aircraft, args.velocity_loop, _params(args.param)),
        tlog_dir=args.tlog_dir, log_dir=args.log_dir,
        lockstep=args.lockstep is not None, lockstep_participants=args.lockstep or 1,
        lockstep_port=args.lockstep_port, lockstep_silence_s=args.lockstep_silence_s,
    )


def wind_map_from_args(args: argparse.Namespace, options: SimOptions) -> tuple[Path, windmap.WindMapGrid] | None:
    """--wind-map FILE and the grid asked for (None without it)."""
    if args.wind_map is None:
        if args.wind_map_area is not None or args.wind_map_heights_m is not None:
            raise ConfigError("--wind-map-area and --wind-map-heights-m need --wind-map FILE")
        return None
    heights = (windmap.parse_heights(args.wind_map_heights_m) if args.wind_map_heights_m is not None
               else windmap.DEFAULT_HEIGHTS_M)
    if args.wind_map_area is not None:
        x_m, y_m = windmap.parse_area(args.wind_map_area)
        return args.wind_map, windmap.WindMapGrid(x_m, y_m, heights)
    from etasmc_sitl.frames import ned_to_paper
    from etasmc_sitl.plant.wind import load_wind

    points = [(p.x_m, p.y_m) for p in options.spawn_file().vehicle[:options.vehicles]]
    fan = load_wind(options.wind).fan if options.wind is not None else None
    if fan is not None:
        points.append(tuple(ned_to_paper(fan.origin_ned_m)[:2]))
    return args.wind_map, windmap.grid_around(points, heights)


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.sim.server import Simulator

    options = options_from_args(args)
    for path, what in ((options.wind, "--wind"), (options.spawn, "--spawn")):
        if path is not None and not path.is_file():
            raise ConfigError(f"{what} {path}: no such file")
    wind_map = wind_map_from_args(args, options)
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
        with Simulator(options, wind_map=wind_map) as sim:
            _emit(sim.ready_record())
            sim.run(should_stop)
            record = sim.stopped_record()
            record["signal"] = signal.Signals(stop["signal"]).name if stop["signal"] else None
            record["parent_gone"] = stop["orphaned"]
            if args.stop_record is not None:
                tmp = args.stop_record.with_name(args.stop_record.name + ".tmp")
                tmp.write_text(json.dumps(record, indent=2))
                tmp.replace(args.stop_record)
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
