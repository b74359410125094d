"""`etasmc-sitl fly`: fly a mission in SITL (starting the simulator) or on real vehicles (--connect)."""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from etasmc_sitl.errors import ConfigError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a mission: SITL by default, real vehicles with --connect",
                       description=__doc__.splitlines()[0])
    p.add_argument("mission", type=Path, help="mission TOML (e.g. missions/paper_experiment.toml)")
    p.add_argument("--algorithm", default="all",
                   help="proposed | alg37 | alg27 | all (= the mission's `algorithms`, default)")
    p.add_argument("--speed", type=float, default=1.0, help="simulator speed factor (SITL only; default 1)")
    p.add_argument("--connect", nargs="+", metavar="URL", default=None,
                   help="fly the vehicles at these MAVSDK URLs (serial:///dev/ttyACM0:57600, udpin://0.0.0.0:14540 "
                        "...) instead of starting the simulator")
    p.add_argument("--sysids", default=None, help="comma-separated system ids of followers 1..N (default 1..N)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a new folder under runs/)")
    p.add_argument("--dry-run", action="store_true", help="connect and check health, arm nothing")
    p.add_argument("--base-port", type=int, default=None, help="SITL: first MAVLink port (default: a free block)")
    p.add_argument("--aircraft", default=None, help="SITL: override the mission's airframe (qav250, F450, kinematic)")
    p.add_argument("--no-progress", action="store_true", help="no progress display")
    p.add_argument("--no-compare", action="store_true", help="skip the comparison report (written by default "
                   "when two or more algorithms flew)")
    p.set_defaults(func=run)


def algorithms_of(arg: str, mission) -> list[str]:
    if arg == "all":
        return list(mission.algorithms)
    names = [a.strip() for a in arg.split(",") if a.strip()]
    for a in names:
        if a not in ("proposed", "alg37", "alg27"):
            raise ConfigError(f"--algorithm {a!r}: accepted are proposed, alg37, alg27, all")
    return names


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.fleet.sitl import fly_all
    from etasmc_sitl.numerics.study import default_out_dir

    mission = load_mission(args.mission)
    if args.aircraft:
        import dataclasses

        mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, aircraft=args.aircraft))
    algorithms = algorithms_of(args.algorithm, mission)
    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise ConfigError(f"--speed {args.speed!r}: expected a finite number > 0")
    sysids = [int(s) for s in args.sysids.split(",")] if args.sysids else None
    out = args.out or default_out_dir(f"fly-{mission.name}")
    result = fly_all(mission, algorithms, out, speed=args.speed, connect=args.connect, sysids=sysids,
                     dry_run=args.dry_run, base_port=args.base_port, progress=not args.no_progress)
    if result.summary is not None:
        print(result.summary.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    for o in result.outcomes:
        print(f"{o.algorithm}: {o.reason} ({o.wall_s:.1f} s wall)")
    if result.summary is not None and result.summary["algorithm"].nunique() > 1 and not args.no_compare:
        from analysis.compare import verdicts, comparison, write_report

        report = write_report([out], out / "compare")
        v = verdicts(comparison([out]))
        for r in v.itertuples():
            print(f"proposed vs alg37: lower mean consensus error for {r.proposed_better_for} of {r.followers} "
                  f"followers ({r.proposed_mean_error_m:.3f} vs {r.alg37_mean_error_m:.3f} m on average); "
                  f"events {r.proposed_events} vs {r.alg37_events}")
        print(f"comparison: {report}")
    print(f"run folder: {out}")
    return 0 if all(o.completed for o in result.outcomes) and result.outcomes else 1
