"""`etasmc-sitl fly`: fly a mission in SITL (starting the simulator) or on real vehicles (--connect).

Exit codes: 0 every flight completed; 1 a flight did not complete (its reason is printed and in
outcome.json); 2 bad input or a set-up the pre-arm gate refused (nothing armed); 128 + N when signal N
(SIGINT 130, SIGTERM 143, SIGHUP 129) stopped it, after every vehicle that answered has landed.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from pathlib import Path

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry

log = logging.getLogger(__name__)

MAX_SYSID = 254


MAX_REALTIME_SPEED = 6.0   # real time: MAVSDK repeats setpoints at 20 Hz of wall time, 3 of them per COM_OF_LOSS_T


def _speed(text: str) -> float:
    if text.strip().lower() == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and (math.isfinite(v))):
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def sysid_list(text: str) -> list[int]:
    parts = [p.strip() for p in text.split(",")]
    try:
        ids = [int(p) for p in parts]
    except ValueError:
        ids = []
    if not ids or any(not 1 <= s <= MAX_SYSID for s in ids):
        raise argparse.ArgumentTypeError(f"expected comma-separated system ids in 1..{MAX_SYSID} (follower i = the "
                                         f"i-th), got {text!r}")
    if len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"system ids repeat in {text!r}: each vehicle flies one follower")
    return ids


def _gcs_port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 1024 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"expected a UDP port in 1024..65535, got {text!r}")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 1024 <= v <= 65535 - 100:
        raise argparse.ArgumentTypeError(f"expected a UDP port in 1024..{65535 - 100} (the block uses the next "
                                         f"ports too), got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a mission: SITL by default, real vehicles with --connect",
                       description=__doc__.splitlines()[0])
    p.add_argument("mission", type=Path, help="mission TOML (e.g. missions/paper_experiment.toml)")
    p.add_argument("--algorithm", default="all",
                   help="proposed | alg37 | alg27 | all (= the mission's `algorithms`, default)")
    p.add_argument("--speed", type=_speed, default=1.0,
                   help="simulator speed factor (SITL only; default 1): in lockstep any number or 'max' (as fast as the "
                        f"machine allows); in real time at most {MAX_REALTIME_SPEED:g}")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_const", const=True, default=None,
                       help="SITL (the default): vehicle time waits for this ground station, so the flight does not "
                            "depend on the machine's load (docs/sim.md, 'Lockstep')")
    clock.add_argument("--realtime", dest="lockstep", action="store_const", const=False,
                       help="SITL: vehicle time runs by the wall clock x --speed, as on real vehicles (to rehearse "
                            "real-time conditions: latency, a loaded ground station)")
    p.add_argument("--connect", nargs="+", metavar="URL", default=None,
                   help="fly the vehicles at these MAVSDK URLs (serial:///dev/ttyACM0:57600, udpin://0.0.0.0:14540 "
                        "...) instead of starting the simulator")
    p.add_argument("--sysids", type=sysid_list, default=None,
                   help="comma-separated system ids of followers 1..N in that order (default 1..N)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a new folder under runs/)")
    p.add_argument("--dry-run", action="store_true",
                   help="connect and run every pre-arm check, print the table, arm nothing")
    p.add_argument("--base-port", type=_port, default=None, help="SITL: first MAVLink port (default: a free block)")
    p.add_argument("--gcs-port", type=_gcs_port, default=None, metavar="PORT",
                   help="SITL: where the simulator sends its GCS link, for QGroundControl or MAVProxy to watch the "
                        "flight (overrides [sim] gcs_port; default base + 10 with --base-port, else base + 90); a "
                        "ground station already listening there is what it is for")
    p.add_argument("--aircraft", default=None, help="SITL: override the mission's airframe (qav250, F450, kinematic)")
    p.add_argument("--velocity-loop", default=None, metavar="PROFILE",
                   help="SITL: override the mission's [sim] velocity_loop (px4_default: stock PX4; stiff: for SITL "
                        "faster than real time, where the stock loop leaves the proposed law no latency margin)")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    p.add_argument("--no-logs", action="store_true",
                   help="do not download the vehicles' ULogs after each flight (default: logs/ALG-sysidN.ulg)")
    p.add_argument("--logs-timeout", type=_seconds, default=60.0, metavar="S",
                   help="wall seconds allowed for each vehicle's ULog download (default 60); a slower one is "
                        "abandoned and its reason written to outcome.json")
    p.add_argument("--no-tlog", action="store_true", help="do not write the ground station's ground-ALG.tlog")
    p.add_argument("--vehicle-tlogs", action="store_true",
                   help="SITL: keep each vehicle's own tlog, every MAVLink packet it sent and got (after the link's "
                        "impairment), in vehicle-tlogs-ALG/vehicle-SYSID.tlog")
    p.add_argument("--decentralized", action="store_true",
                   help="one process per follower (its on-board computer), each with its own vehicle link, the "
                        "states exchanged over Zenoh as [communication] says; the ground station starts, monitors, "
                        "records and lands (docs/decentralized.md)")
    p.add_argument("--communication", choices=("continuous", "event"), default=None,
                   help="with --decentralized: override the mission's [communication] mode")
    p.add_argument("--no-compare", action="store_true", help="skip the report (written by default: the "
                   "comparison when both algorithms flew, a single-law report with its figures when one did)")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png", dest="fmt",
                   help="file format of the comparison's figures (150 dpi)")
    p.set_defaults(func=run)


def register_follower(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("follower", help="fly one follower of a decentralized flight (its on-board computer)",
                       description="One follower of a decentralized flight on its own on-board computer (fleet/onboard.py).")
    p.add_argument("mission", type=Path, help="mission TOML")
    p.add_argument("--follower", type=int, required=True, help="which follower (1..N)")
    p.add_argument("--algorithm", required=True, help="proposed | alg37 | alg27")
    p.add_argument("--connect", required=True, metavar="URL", help="this follower's vehicle (a MAVSDK URL)")
    p.add_argument("--sysid", type=int, default=None, help="its system id (default: the follower's number)")
    p.add_argument("--run", required=True, help="the flight's name on the middleware (the ground station's)")
    p.add_argument("--listen", required=True, metavar="ENDPOINT", help="this computer's Zenoh endpoint (tcp/IP:PORT)")
    p.add_argument("--peer", nargs="+", required=True, metavar="ENDPOINT", help="the ground station's endpoint")
    p.add_argument("--out", type=Path, required=True, help="the run folder (shared with the ground station)")
    p.add_argument("--speed", type=float, default=1.0, help="the simulator's speed factor (SITL, real time)")
    p.add_argument("--lockstep", metavar="HOST:PORT", default=None,
                   help="fly in the simulator's lockstep as a participant, its side channel at HOST:PORT (SITL: the "
                        "ground station passes it; the speed is then 1, the vehicles' own clock)")
    p.add_argument("--no-logs", action="store_true", help="do not download the vehicle's ULog after the flight")
    p.add_argument("--no-tlog", action="store_true", help="do not write onboard-ALG-fN.tlog")
    p.set_defaults(func=run_follower)


def run_follower(args: argparse.Namespace) -> int:
    """A follower process ends here once its flight is over and its outcome, records and log are written and
    flushed, without the interpreter's teardown: one of about a hundred follower processes aborted (SIGABRT, no
    message) in that teardown after its flight had completed and its outcome was written, with MAVSDK's and Zenoh's native threads
    still winding down (cause not found), and its ground station then reported the process as killed."""
    import os

    from etasmc_sitl.fleet import onboard

    code = onboard.run(args)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def algorithms_of(arg: str, mission) -> list[str]:
    if arg == "all":
        return list(mission.algorithms)
    names = [a.strip() for a in arg.split(",") if a.strip()]
    for a in names:
        registry.check(a, "--algorithm")
    return names


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.fleet.links import parse_url
    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.fleet.sitl import fly_all
    from etasmc_sitl.resources import find_mission_file
    from etasmc_sitl.runlog.folders import default_out_dir

    mission = load_mission(find_mission_file(args.mission))
    if args.aircraft:
        mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, aircraft=args.aircraft))
    if args.gcs_port is not None:
        mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, gcs_port=args.gcs_port))
    if args.velocity_loop:
        # SimSpec checks the name (ConfigError naming the profiles)
        mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, velocity_loop=args.velocity_loop))
    if args.communication:
        if not args.decentralized:
            raise ConfigError("--communication is for --decentralized flights (the centralized ground station reads "
                              "every position from the vehicles' telemetry)")
        mission = dataclasses.replace(mission, communication=dataclasses.replace(mission.communication,
                                                                                 mode=args.communication))
    if args.decentralized:
        from etasmc_sitl.fleet.onboard import check_decentralized

        check_decentralized(mission)
        if args.dry_run:
            raise ConfigError("--dry-run is not available with --decentralized yet: each follower checks its own "
                              "vehicle when it starts")
    algorithms = algorithms_of(args.algorithm, mission)
    if args.sysids is not None and len(args.sysids) != mission.n_followers:
        raise ConfigError(f"--sysids gives {len(args.sysids)} system ids, the mission has {mission.n_followers} "
                          "followers")
    if args.connect:
        for url in args.connect:
            parse_url(url)
        if (args.base_port is not None or args.gcs_port is not None or args.aircraft or args.velocity_loop
                or args.lockstep or args.vehicle_tlogs):
            raise ConfigError("--base-port, --gcs-port, --aircraft, --velocity-loop, --lockstep and --vehicle-tlogs are "
                              "for SITL; with "
                              "--connect nothing is started (a real vehicle flies its own PX4 parameters, in real "
                              "time)")
        if args.speed != 1.0:
            raise ConfigError(f"--speed {args.speed:g}: real vehicles fly at speed 1")
    elif args.lockstep is False and math.isinf(args.speed):
        raise ConfigError("--speed max needs lockstep (in real time the ground station could not keep up): drop "
                          "--realtime, or give a number")
    elif args.lockstep is False and args.speed > MAX_REALTIME_SPEED:
        raise ConfigError(f"--speed {args.speed:g} with --realtime: at most {MAX_REALTIME_SPEED:g} (MAVSDK repeats "
                          "offboard setpoints at 20 Hz of wall time; faster, PX4's 1 s COM_OF_LOSS_T of vehicle time "
                          "sees fewer than three of them); without --realtime (lockstep) any speed, or 'max'")
    out = args.out or default_out_dir(f"fly-{mission.name}")
    result = fly_all(mission, algorithms, out, speed=args.speed, connect=args.connect, sysids=args.sysids,
                     dry_run=args.dry_run, base_port=args.base_port, progress=not args.no_progress,
                     logs=not args.no_logs, logs_timeout_s=args.logs_timeout, tlog=not args.no_tlog,
                     decentralized=args.decentralized, lockstep=args.lockstep, vehicle_tlogs=args.vehicle_tlogs)
    if result.summary is not None and not args.dry_run:
        print(result.summary.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    for o in result.outcomes:
        if o.preflight_table and (args.dry_run or o.refused):
            print(f"pre-arm checks ({o.algorithm}):\n{o.preflight_table}")
        print(f"{o.algorithm}: {o.reason} ({o.wall_s:.1f} s wall, {o.clock}, ended in {o.phase or 'start-up'})")
        for f, lg in sorted(o.logs.items()):
            print(f"  follower {f} (sysid {lg['sysid']}) ULog: {lg['path'] or lg['reason']}")
    if result.summary is not None and not result.summary.empty and not args.no_compare and not result.interrupted:
        # both laws: the comparison; one: its own report (figures and a single-law summary)
        from analysis.compare import comparison, verdicts, write_report

        report = write_report([out], out / "compare", fmt=args.fmt)
        v = verdicts(comparison([out]))
        for r in v.itertuples():
            print(f"proposed vs alg37: lower mean consensus error for {r.proposed_better_for} of {r.followers} "
                  f"followers ({r.proposed_mean_error_m:.3f} vs {r.alg37_mean_error_m:.3f} m on average); "
                  f"events {r.proposed_events} vs {r.alg37_events}")
        print(f"{'comparison' if result.summary['algorithm'].nunique() > 1 else 'report'}: {report}")
    print(f"run folder: {out}")
    if result.interrupted:
        print(f"etasmc-sitl fly: interrupted by {result.interrupted}", file=sys.stderr)
        return result.exit_code
    refused = [o for o in result.outcomes if o.refused]
    if refused:
        for o in refused:
            print(f"etasmc-sitl fly: error: {o.algorithm}: {o.reason}", file=sys.stderr)
        return 2
    return 0 if result.outcomes and all(o.completed for o in result.outcomes) else 1
