"""PX4 ULogs (read with pyulog) as flight records, so `compare` puts a vehicle's own log beside the ground
station's records of the same flight and beside its SITL rehearsal.

What one ULog becomes (one row per `vehicle_local_position` sample, the records' columns: the data
dictionary's "records.parquet (ulog)", docs/records.md):
  - `pos_x_m, pos_y_m, pos_z_m`, `vel_x_m_s, vel_y_m_s, vel_z_m_s`: vehicle_local_position (local NED of that
    vehicle) plus the vehicle's frame offset, turned into the paper frame (x east, y north, z up) by
    `etasmc_sitl.frames`;
  - `cmd_x_m_s, cmd_y_m_s, cmd_z_m_s`: the velocity setpoint the vehicle was flying to at that sample (the last
    setpoint received at or before it, see "Events"), paper frame; `event` is true at the first sample at or after
    one or more of the counted setpoint changes;
  - `vehicle_time_s`: the vehicle's clock (the ULog timestamp, microseconds since boot, in seconds);
  - `t_s`: 0 at the vehicle's first sample in OFFBOARD (vehicle_status nav_state 14), unless `t0_s` gives
    the vehicle time of mission time 0 (the ground station's law start, from its records: `time_zero`);
  - only the samples while the vehicle was in OFFBOARD, unless `whole_flight`;
  - `leader_pos_*`, `leader_vel_*`, `xt_*` (hence the consensus error) when a `leader(t_s) -> (x0, u0)` and
    the follower's formation offset `delta` are given (from the mission); otherwise NaN;
  - `algorithm`, `follower`, `sysid`, `position_source = "ulog"`; `e_norm_m_s` NaN (the trigger's error is
    the ground station's, not in the vehicle's log); the law's internals (S, K, rho...) absent.

Events (`setpoint_changes`, `ulog_events`): the setpoint changes the vehicle received, with their times. This
simulator's vehicles log each one (trajectory_setpoint instance 1, `shim.log_topics`: one sample per setpoint
received that differs from the one before it, at its arrival; the log's info `trajectory_setpoint_1` says so);
a log without them (PX4's own) gives only the changes between the samples of its 5 Hz trajectory_setpoint
(`velocity[0..2]`, older PX4 `vx, vy, vz`; else vehicle_local_position_setpoint): a lower bound, changes closer
than 0.2 s merging. A change is counted while the vehicle is in OFFBOARD (every change with `whole_flight`), from
the law's start on when it is known (`t0_s`) and up to `law_end_s` when given (the mission's law phase plus one
tick: a landing in OFFBOARD sends a setpoint of its own after it). So in a flight the count is the ground
station's event count (MAVSDK repeats a setpoint, it never changes one), less the events lost on the link and
the events whose setpoint equals the one before it. `events.csv` of the run folder gets one line per change.

Frame offset (`frame_offset_ned`): each vehicle's local frame starts at its own origin
(vehicle_local_position ref_lat, ref_lon, ref_alt); placed against the paper frame's origin on the globe
by PX4's projection (`geodesy`), as the ground station places its homes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from etasmc_sitl import geodesy
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import ned_to_paper
from etasmc_sitl.runlog import dictionary

LOGS_DIR = "logs"
NAV_STATE_OFFBOARD = 14           # PX4 vehicle_status.nav_state NAVIGATION_STATE_OFFBOARD
POSITION_SOURCE = "ulog"
TOPICS = ("vehicle_local_position", "vehicle_status", "trajectory_setpoint", "vehicle_local_position_setpoint")
CHANGES_INSTANCE, CHANGES_INFO = 1, "trajectory_setpoint_1"   # shim.log_topics.SETPOINT_CHANGES(_INFO)
_NAME = re.compile(r"^(?P<algorithm>[A-Za-z0-9_]+)-sysid(?P<sysid>\d+)$")


def ulog_relpath(algorithm: str, sysid: int) -> str:
    """Where `fly` puts a vehicle's downloaded ULog in the run folder."""
    return f"{LOGS_DIR}/{algorithm}-sysid{int(sysid)}.ulg"


def name_parts(path: Path) -> tuple[str | None, int | None]:
    """(algorithm, sysid) from a file named as `fly` names downloaded logs (`proposed-sysid2.ulg`)."""
    m = _NAME.match(Path(path).stem)
    return (m["algorithm"], int(m["sysid"])) if m else (None, None)


def read_ulog(path: Path):
    """The ULog at `path` (pyulog), with the topics this module reads; ConfigError naming the file."""
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such ULog file")
    try:
        with path.open("rb") as fh:          # pyulog leaves its own handle open when a file is bad
            ulog = ULog(fh, list(TOPICS))
    except Exception as exc:  # pyulog raises its own and struct/Index errors on garbage
        raise ConfigError(f"{path}: not a readable PX4 ULog ({type(exc).__name__}: {exc}); expected a .ulg "
                          "file as PX4 writes it") from None
    if ulog.file_corruption:
        raise ConfigError(f"{path}: the ULog is corrupt (pyulog reports file corruption)")
    return ulog


def _topic(ulog, name: str, instance: int = 0) -> dict[str, np.ndarray] | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == instance:
            return d.data
    return None


def _fields(data: dict[str, np.ndarray], *choices: tuple[str, str, str]) -> np.ndarray | None:
    for names in choices:
        if all(n in data for n in names):
            return np.stack([np.asarray(data[n], float) for n in names], axis=-1)
    return None


def sysid_of(ulog) -> int | None:
    """MAV_SYS_ID from the log's parameters, else vehicle_status.system_id; None if neither."""
    v = ulog.initial_parameters.get("MAV_SYS_ID")
    if v is not None:
        return int(v)
    st = _topic(ulog, "vehicle_status")
    if st is not None and "system_id" in st and len(st["system_id"]) and int(st["system_id"][0]) > 0:
        return int(st["system_id"][0])
    return None


def local_origin(ulog) -> tuple[float, float, float] | None:
    """(lat, lon, alt AMSL) of the vehicle's local frame origin, from the first vehicle_local_position
    sample with a global reference (xy_global); None when it never had one."""
    lp = _topic(ulog, "vehicle_local_position")
    if lp is None or not all(k in lp for k in ("ref_lat", "ref_lon", "ref_alt")):
        return None
    ok = np.asarray(lp.get("xy_global", np.ones(len(lp["ref_lat"]))), bool)
    ok &= np.isfinite(lp["ref_lat"]) & np.isfinite(lp["ref_lon"])
    if not ok.any():
        return None
    k = int(np.flatnonzero(ok)[0])
    return float(lp["ref_lat"][k]), float(lp["ref_lon"][k]), float(lp["ref_alt"][k])


def frame_offset_ned(origin: tuple[float, float, float] | None, reference: tuple[float, float, float] | None,
                     base_ned_m: np.ndarray | None = None) -> np.ndarray:
    """NED offset of a vehicle's local frame in the paper frame's NED: `base + ned(origin - reference)`;
    zero when either is unknown (the local frame taken as the paper frame: shared_local, motion capture)."""
    base = np.zeros(3) if base_ned_m is None else np.asarray(base_ned_m, float)
    if origin is None or reference is None:
        return base
    return base + np.asarray(geodesy.ned_offset_m(origin, reference))


def first_offboard_s(ulog) -> float | None:
    """Vehicle time (s) of the first vehicle_status sample in OFFBOARD; None if it never was."""
    st = _topic(ulog, "vehicle_status")
    if st is None or "nav_state" not in st:
        return None
    k = np.flatnonzero(np.asarray(st["nav_state"]) == NAV_STATE_OFFBOARD)
    return float(st["timestamp"][k[0]]) * 1e-6 if len(k) else None


def _offboard_mask(ulog, t_us: np.ndarray) -> np.ndarray:
    st = _topic(ulog, "vehicle_status")
    if st is None or "nav_state" not in st or not len(st["timestamp"]):
        return np.zeros(len(t_us), bool)
    idx = np.searchsorted(st["timestamp"], t_us, side="right") - 1
    nav = np.asarray(st["nav_state"])[np.clip(idx, 0, None)]
    return (idx >= 0) & (nav == NAV_STATE_OFFBOARD)


def setpoint_changes(ulog) -> tuple[np.ndarray, np.ndarray, str]:
    """(vehicle time s of each setpoint change, its velocity setpoint NED (N, 3), where they came from): the
    changes the vehicle logged as it received them, else the value changes of the sampled setpoint topic (see
    the module's "Events")."""
    if CHANGES_INFO in ulog.msg_info_dict:
        d = _topic(ulog, "trajectory_setpoint", CHANGES_INSTANCE)
        if d is None:
            return np.zeros(0), np.zeros((0, 3)), "received changes (trajectory_setpoint instance 1): none"
        vel = _fields(d, ("velocity[0]", "velocity[1]", "velocity[2]"))
        return np.asarray(d["timestamp"], np.int64) * 1e-6, vel, "received changes (trajectory_setpoint instance 1)"
    for name in ("trajectory_setpoint", "vehicle_local_position_setpoint"):
        d = _topic(ulog, name)
        if d is None:
            continue
        vel = _fields(d, ("velocity[0]", "velocity[1]", "velocity[2]"), ("vx", "vy", "vz"))
        if vel is None or not len(vel):
            continue
        change = np.ones(len(vel), bool)
        change[1:] = ~np.all((vel[1:] == vel[:-1]) | (np.isnan(vel[1:]) & np.isnan(vel[:-1])), axis=1)
        t = np.asarray(d["timestamp"], np.int64)[change] * 1e-6
        return t, vel[change], f"value changes of the sampled {name} (a lower bound)"
    return np.zeros(0), np.zeros((0, 3)), "no setpoint topic"


def _held(t_change_s: np.ndarray, vel: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """The setpoint held at each time: the last change at or before it (NaN before the first)."""
    idx = np.searchsorted(t_change_s, t_s, side="right") - 1
    return np.where((idx >= 0)[:, None], vel[np.clip(idx, 0, None)], math.nan) if len(vel) else \
        np.full((len(t_s), 3), math.nan)


def counted_changes(ulog, t0_s: float | None = None, whole_flight: bool = False,
                    law_end_s: float | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """The setpoint changes counted as events (see the module's "Events"): (vehicle time s, velocity NED, source)."""
    t, vel, source = setpoint_changes(ulog)
    keep = np.ones(len(t), bool)
    if not whole_flight:
        keep &= _offboard_mask(ulog, np.round(t * 1e6).astype(np.int64))
    if t0_s is not None:
        keep &= t >= t0_s - 1e-6
        if law_end_s is not None:
            keep &= t <= t0_s + law_end_s + 1e-6
    return t[keep], vel[keep], source


def ulog_records(path: Path, *, follower: int, sysid: int | None = None, algorithm: str | None = None,
                 offset_ned_m: np.ndarray | None = None, t0_s: float | None = None, whole_flight: bool = False,
                 leader: Callable[[float], tuple[np.ndarray, np.ndarray]] | None = None,
                 delta: np.ndarray | None = None, ulog: Any = None, law_end_s: float | None = None,
                 events: list[pd.DataFrame] | None = None) -> pd.DataFrame:
    """One ULog as flight records (see the module's docstring for every column and the time rule). `events`, when
    given, gets the counted setpoint changes as rows of events.csv (`law_end_s`: the law phase's length, with a
    `t0_s` from the ground station's records)."""
    path = Path(path)
    ulog = ulog if ulog is not None else read_ulog(path)
    lp = _topic(ulog, "vehicle_local_position")
    if lp is None or not len(lp["timestamp"]):
        raise ConfigError(f"{path}: the ULog has no vehicle_local_position samples; accepted: a PX4 ULog that "
                          "logged the vehicle's local position")
    pos_ned = _fields(lp, ("x", "y", "z"))
    vel_ned = _fields(lp, ("vx", "vy", "vz"))
    if pos_ned is None:
        raise ConfigError(f"{path}: vehicle_local_position has no x, y, z fields")
    if vel_ned is None:
        vel_ned = np.full_like(pos_ned, math.nan)
    t_us = np.asarray(lp["timestamp"], np.int64)
    name_alg, name_sysid = name_parts(path)
    sysid = sysid if sysid is not None else (sysid_of(ulog) or name_sysid)
    if sysid is None:
        raise ConfigError(f"{path}: no system id in the log (MAV_SYS_ID) nor in its name (ALG-sysidN.ulg); give "
                          "--sysids")
    algorithm = algorithm or name_alg or "ulog"
    aligned = t0_s is not None
    if t0_s is None:
        t0_s = first_offboard_s(ulog)
        if t0_s is None:
            if not whole_flight:
                raise ConfigError(f"{path}: the vehicle never was in OFFBOARD (vehicle_status nav_state "
                                  f"{NAV_STATE_OFFBOARD}), so there is no law phase to take; --whole-flight takes "
                                  "every sample (t_s = 0 at the first)")
            t0_s = float(t_us[0]) * 1e-6
    keep = np.ones(len(t_us), bool) if whole_flight else _offboard_mask(ulog, t_us)
    if not keep.any():
        raise ConfigError(f"{path}: no vehicle_local_position sample while in OFFBOARD")
    all_t, all_vel, source = setpoint_changes(ulog)
    cmd_ned = _held(all_t, all_vel, t_us * 1e-6)
    ev_t, ev_vel, _ = counted_changes(ulog, t0_s if aligned else None, whole_flight, law_end_s)
    event = np.zeros(len(t_us), bool)
    at = np.searchsorted(t_us, np.round(ev_t * 1e6).astype(np.int64), side="left")
    event[at[at < len(t_us)]] = True
    off = np.zeros(3) if offset_ned_m is None else np.asarray(offset_ned_m, float)
    pos = ned_to_paper(pos_ned + off)[keep]
    vel = ned_to_paper(vel_ned)[keep]
    cmd = ned_to_paper(cmd_ned)[keep]
    vt = t_us[keep] * 1e-6
    t = vt - t0_s
    n = len(t)
    df = pd.DataFrame({"algorithm": algorithm, "follower": int(follower), "sysid": int(sysid), "t_s": t,
                       "vehicle_time_s": vt, "position_source": POSITION_SOURCE,
                       "pos_x_m": pos[:, 0], "pos_y_m": pos[:, 1], "pos_z_m": pos[:, 2],
                       "vel_x_m_s": vel[:, 0], "vel_y_m_s": vel[:, 1], "vel_z_m_s": vel[:, 2]})
    if leader is not None and delta is not None:
        states = [leader(float(tt)) for tt in t]
        x0 = np.array([s[0] for s in states]).reshape(n, 3)
        u0 = np.array([s[1] for s in states]).reshape(n, 3)
        xt = pos - x0 + np.asarray(delta, float)
    else:
        x0 = u0 = xt = np.full((n, 3), math.nan)
    for stem, unit, arr in (("leader_pos", "m", x0), ("leader_vel", "m_s", u0), ("xt", "m", xt),
                            ("cmd", "m_s", cmd)):
        for k, axis in enumerate("xyz"):
            df[f"{stem}_{axis}_{unit}"] = arr[:, k]
    df["event"] = event[keep]
    df["e_norm_m_s"] = math.nan
    dictionary.check(dictionary.ULOG_RECORDS, df.columns)
    df.attrs["event_source"] = source
    if events is not None:
        cmd = ned_to_paper(ev_vel) if len(ev_vel) else np.zeros((0, 3))
        ev = pd.DataFrame({"algorithm": algorithm, "follower": int(follower), "sysid": int(sysid), "t_s": ev_t - t0_s,
                           "vehicle_time_s": ev_t, "cmd_x_m_s": cmd[:, 0], "cmd_y_m_s": cmd[:, 1],
                           "cmd_z_m_s": cmd[:, 2], "cmd_north_m_s": ev_vel[:, 0], "cmd_east_m_s": ev_vel[:, 1],
                           "cmd_down_m_s": ev_vel[:, 2]})
        dictionary.check(dictionary.EVENTS, ev.columns)
        events.append(ev)
    return df


def write_ulog_run(records: pd.DataFrame, out: Path, *, mission_toml: str | None = None,
                   sources: list[dict[str, Any]] | None = None,
                   fan_zone: list[list[float]] | None = None, events: pd.DataFrame | None = None) -> Path:
    """A run folder `compare` reads: records.parquet/part-00000.parquet, summary.csv, mission.toml (when the
    mission is known) and sources.json (which log became which follower, and the time rule used); with `events`
    (the counted setpoint changes) events.csv, and the summary's event statistics are theirs."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from etasmc_sitl.runlog.flight import flight_summary, write_summary

    out = Path(out)
    parts = out / "records.parquet"
    if parts.exists() and any(parts.iterdir()):
        raise ConfigError(f"{out} already holds flight records; a run folder is written once: give a new --out")
    parts.mkdir(parents=True, exist_ok=True)
    table = dictionary.with_metadata(dictionary.ULOG_RECORDS, pa.Table.from_pandas(records, preserve_index=False))
    pq.write_table(table, parts / "part-00000.parquet", compression="snappy")
    if mission_toml:
        (out / "mission.toml").write_text(mission_toml)
    summary = flight_summary(records, None, fan_zone or None)
    if events is not None:
        events = events.sort_values(["algorithm", "follower", "t_s"], kind="stable")
        events.to_csv(out / dictionary.EVENTS, index=False, columns=list(dictionary.columns(dictionary.EVENTS)))
        for i, row in summary.iterrows():
            t = events[(events.algorithm == row.algorithm) & (events.follower == row.follower)].t_s.to_numpy()
            gaps = np.diff(t)
            summary.loc[i, ["events", "max_inter_event_s", "min_inter_event_s"]] = \
                [len(t), gaps.max() if len(gaps) else math.nan, gaps.min() if len(gaps) else math.nan]
        summary["events"] = summary["events"].astype(int)
    write_summary(summary, out)
    (out / "sources.json").write_text(json.dumps(sources or [], indent=2))
    return out
