"""`etasmc-sitl ulog LOG.ulg... [--out DIR]`: PX4 ULogs as a run folder of flight records (for `compare`).

Each log becomes one follower's records (`runlog.ulog`): positions, velocities and velocity setpoints in
the paper frame, `vehicle_time_s` the vehicle's clock, `t_s` = 0 at its first OFFBOARD (or, with
`--align RUN`, at the law's start as that run's ground-station records have it), `position_source` "ulog".
Which vehicle is which follower: `--sysids` (follower i = the i-th, as `fly` takes it), else the follower
the aligned run gave that system id, else follower = system id. The system id of a log: MAV_SYS_ID in its
parameters, else its name (`ALG-sysidN.ulg`, as `fly` downloads them).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from etasmc_sitl.errors import ConfigError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    from etasmc_sitl.fleet.cli import sysid_list

    p = sub.add_parser("ulog", help="convert PX4 ULogs to flight records (a run folder `compare` reads)",
                       description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG.ulg", help="PX4 ULog files (one per vehicle)")
    p.add_argument("--out", type=Path, default=None, help="run folder to write (default: a new one under runs/)")
    p.add_argument("--sysids", type=sysid_list, default=None,
                   help="comma-separated system ids of followers 1..N in that order (default: follower = sysid)")
    p.add_argument("--algorithm", default=None,
                   help="algorithm name for every log (default: from the file name ALG-sysidN.ulg, else 'ulog')")
    p.add_argument("--mission", type=Path, default=None,
                   help="mission TOML: the frame placement, the leader and the formation (consensus error)")
    p.add_argument("--align", type=Path, default=None, metavar="RUN_DIR",
                   help="a `fly` run folder of the same flight: its mission, and t_s = 0 where its records start")
    p.add_argument("--whole-flight", action="store_true",
                   help="every sample, not only those in OFFBOARD")
    p.set_defaults(func=run)


def _mission(args):
    from etasmc_sitl.fleet.mission import load_mission

    if args.mission is not None and args.align is not None:
        raise ConfigError("give --mission or --align (whose run folder has its mission.toml), not both")
    if args.mission is not None:
        from etasmc_sitl.resources import find_mission_file

        return load_mission(find_mission_file(args.mission))
    if args.align is not None:
        path = args.align / "mission.toml"
        if not path.is_file():
            raise ConfigError(f"--align {args.align}: no mission.toml there; expected the run folder of `etasmc-sitl "
                              "fly`")
        return load_mission(path)
    return None


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.frames import paper_to_ned
    from etasmc_sitl.runlog import ulog as ul
    from etasmc_sitl.runlog.flight import read_records
    from etasmc_sitl.runlog.folders import default_out_dir

    mission = _mission(args)
    logs = [ul.read_ulog(p) for p in args.logs]
    ids = []
    for path, u in zip(args.logs, logs):
        alg, sid = ul.name_parts(path)
        sid = ul.sysid_of(u) or sid
        if sid is None:
            raise ConfigError(f"{path}: no system id in the log (MAV_SYS_ID) nor in its name (ALG-sysidN.ulg)")
        ids.append((args.algorithm or alg or "ulog", sid))
    if len(set(ids)) != len(ids):
        raise ConfigError("two logs are the same algorithm and system id: "
                          + ", ".join(f"{p} ({a}, sysid {s})" for p, (a, s) in zip(args.logs, ids)))
    aligned = read_records(args.align) if args.align is not None else None
    if aligned is not None and aligned.empty:
        raise ConfigError(f"--align {args.align}: the run folder has no records")

    def follower_of(alg: str, sid: int) -> int:
        if args.sysids is not None:
            if sid not in args.sysids:
                raise ConfigError(f"system id {sid} ({alg}) is not in --sysids {','.join(map(str, args.sysids))}")
            return args.sysids.index(sid) + 1
        if aligned is not None:
            g = aligned[(aligned.algorithm == alg) & (aligned.sysid == sid)]
            if not g.empty:
                return int(g.follower.iloc[0])
        return sid

    followers = [follower_of(a, s) for a, s in ids]
    if mission is not None and any(not 1 <= f <= mission.n_followers for f in followers):
        raise ConfigError(f"followers {followers} of the logs do not fit the mission's {mission.n_followers} "
                          "followers; give --sysids")

    # frame placement (runlog.ulog: each log's local origin against the paper frame's origin)
    origins = [ul.local_origin(u) for u in logs]
    offsets = [np.zeros(3)] * len(logs)
    rule = "local frames taken as the paper frame (no mission given)"
    if mission is not None and mission.frame.mode == "home_offsets":
        f = mission.frame
        if f.reference is not None:
            ref, base, rule = f.reference, np.zeros(3), "local origins against the mission's reference"
            offsets = [ul.frame_offset_ned(o, ref, base) for o in origins]
        else:
            k = f.reference_follower
            rule = f"local origins against follower {k}'s, which stands at its slot at the leader's start"
            slot = np.asarray(mission.sequence.leader_start, float) - np.asarray(mission.formation.delta[k - 1], float)
            base = paper_to_ned(np.array((slot[0], slot[1], 0.0)))
            offsets = []
            for i, (a, _s) in enumerate(ids):
                ref_i = [o for o, (a2, _), fk in zip(origins, ids, followers) if a2 == a and fk == k]
                if not ref_i or ref_i[0] is None:
                    raise ConfigError(f"the mission places its frame by follower {k} (reference_follower) but no "
                                      f"log of follower {k} with a global origin is given for {a}")
                offsets.append(ul.frame_offset_ned(origins[i], ref_i[0], base))
        missing = [str(p) for p, o in zip(args.logs, origins) if o is None]
        if missing:
            raise ConfigError(f"{', '.join(missing)}: no global origin in vehicle_local_position (ref_lat, ref_lon, "
                              "xy_global), which the mission's frame mode 'home_offsets' needs")
    elif mission is not None:
        rule = "shared_local: the local frames are the paper frame"

    leader = None
    if mission is not None:
        from etasmc_sitl.fleet.leader import VirtualLeader

        leader = VirtualLeader(mission.sequence).state

    # the law phase's end, for the events: its length plus one tick (a landing in OFFBOARD sends its own setpoint)
    law_end_s = (mission.sequence.law_duration_s + 1.0 / mission.law.rate_hz) if mission is not None else None
    frames, sources, events = [], [], []
    for path, u, (alg, sid), f, off in zip(args.logs, logs, ids, followers, offsets):
        t0 = None
        if aligned is not None:
            g = aligned[(aligned.algorithm == alg) & (aligned.sysid == sid)]
            if g.empty:
                raise ConfigError(f"--align {args.align}: no records of {alg}, sysid {sid} there (it has "
                                  f"{sorted(set(zip(aligned.algorithm, aligned.sysid)))})")
            if "position_source" in g and (g.position_source == "mocap").any():
                # the law ticked on the mocap system's clock there, not on the vehicle's: no common time zero
                log.warning("--align %s: %s sysid %d ticked on the motion-capture clock, not the vehicle's; its "
                            "t_s = 0 is the vehicle's first OFFBOARD and its events are those in OFFBOARD", args.align,
                            alg, sid)
            else:
                t0 = float(g.vehicle_time_s.iloc[0] - g.t_s.iloc[0])
        delta = np.asarray(mission.formation.delta[f - 1], float) if mission is not None else None
        df = ul.ulog_records(path, follower=f, sysid=sid, algorithm=alg, offset_ned_m=off, t0_s=t0,
                             whole_flight=args.whole_flight, leader=leader, delta=delta, ulog=u,
                             law_end_s=law_end_s if t0 is not None else None, events=events)
        frames.append(df)
        sources.append({"log": str(path.resolve()), "algorithm": alg, "sysid": sid, "follower": f,
                        "offset_ned_m": [float(v) for v in off], "frame": rule,
                        "time_zero": ("the aligned run's law start" if t0 is not None else "first OFFBOARD")
                        + f" (vehicle time {df.vehicle_time_s.iloc[0] - df.t_s.iloc[0]:.6f} s)",
                        "rows": len(df), "events": len(events[-1]), "event_source": df.attrs["event_source"]})
    import pandas as pd

    records = pd.concat(frames, ignore_index=True)
    out = args.out or default_out_dir("ulog")
    ul.write_ulog_run(records, out, mission_toml=mission.to_toml() if mission is not None else None,
                      sources=sources, fan_zone=(mission.fan_zone or None) if mission is not None else None,
                      events=pd.concat(events, ignore_index=True))
    for s in sources:
        print(f"{s['log']}: {s['algorithm']} follower {s['follower']} (sysid {s['sysid']}), {s['rows']} rows, "
              f"{s['events']} events ({s['event_source']})")
    print(f"run folder: {out}")
    return 0
