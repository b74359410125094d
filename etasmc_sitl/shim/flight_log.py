"""PX4's logger for one vehicle: a ULog file per flight, with PX4's topic names, fields and timestamps.

As PX4 with its default SDLOG_MODE 0, a log starts when the vehicle arms and ends when it disarms; one
file per flight, in the vehicle's log directory as PX4 lays out its SD card: `DIR/YYYY-MM-DD/HH_MM_SS.ulg`
(the UTC of arming on the vehicle's clock, SYSTEM_TIME's epoch + time since boot; `_1`, `_2`... when two
flights start within one vehicle second). The bytes of every update are written and flushed at once,
whole ULog messages only, so a file being written (or left by a killed simulator) is always readable.

Topics (PX4's msg/*.msg names, field names and types; the fields this simulation knows), each sample's
`timestamp` in microseconds since the vehicle's boot; rates in Hz of vehicle time, PX4's logger defaults
(src/modules/logger/logged_topics.cpp):

    vehicle_attitude          20   q[4] (FRD body -> local NED, Hamilton w, x, y, z)
    vehicle_local_position    10   x y z vx vy vz heading, *_valid, ref_lat/lon/alt, dist_bottom (height
                                   above home), local frame as LOCAL_POSITION_NED
    vehicle_global_position    5   lat lon alt (only with a global position, not in external-vision mode)
    vehicle_status             2   and at once on a change of arming or nav_state: nav_state (PX4's
                                   NAVIGATION_STATE_*), arming_state (1 disarmed, 2 armed), armed_time,
                                   takeoff_time, failsafe, system_id...
    trajectory_setpoint        5   the offboard setpoint in the local NED frame (NaN = not controlled),
                                   while in Offboard with a setpoint
    actuator_outputs          10   noutputs 4, output[0..3] = the plant's collective thrust fraction 0..1
                                   (the plant reports no per-motor command; 0 disarmed), output[4..15] 0
    battery_status             5   voltage_v, remaining, cell_count, voltage_cell_v[14], warning (PX4's
                                   BatteryStatus.msg numbers: 0 none, 1 low, 2 critical, 3 emergency)...

plus the parameters at arming ('P', and a 'P' for every change while logging), the info PX4 writes
(sys_name, ver_hw, ver_sw, ver_sw_release, sys_os_name, time_ref_utc, and `time_boot_utc_us`: the UTC
of the vehicle's boot in microseconds, to put the log's timestamps on a calendar) and every STATUSTEXT
the vehicle sends while logging as an 'L' message (MAVLink severities are syslog's levels).
"""

from __future__ import annotations

import datetime
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.plant.params import ParamType
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.ulog import Field, Format, LogLevel, UlogEncoder

U64, F32, F64, U8, U16, U32, BOOL = "uint64_t", "float", "double", "uint8_t", "uint16_t", "uint32_t", "bool"
MAX_OUTPUTS = 16
MAX_CELLS = 14
SW_RELEASE = 0x010F00FF          # ver_sw_release: PX4 1.15.0 release, as AUTOPILOT_VERSION reports


def _fmt(name: str, *fields: tuple) -> Format:
    return Format(name, (Field(U64, "timestamp"), *(Field(*f) for f in fields)))


TOPICS: tuple[Format, ...] = (
    _fmt("vehicle_attitude", (U64, "timestamp_sample"), (F32, "q", 4), (F32, "delta_q_reset", 4),
         (U8, "quat_reset_counter")),
    _fmt("vehicle_local_position", (U64, "timestamp_sample"), (BOOL, "xy_valid"), (BOOL, "z_valid"),
         (BOOL, "v_xy_valid"), (BOOL, "v_z_valid"), (F32, "x"), (F32, "y"), (F32, "z"), (F32, "vx"), (F32, "vy"),
         (F32, "vz"), (F32, "z_deriv"), (F32, "heading"), (BOOL, "heading_good_for_control"), (BOOL, "xy_global"),
         (BOOL, "z_global"), (U64, "ref_timestamp"), (F64, "ref_lat"), (F64, "ref_lon"), (F32, "ref_alt"),
         (F32, "dist_bottom"), (BOOL, "dist_bottom_valid"), (BOOL, "dead_reckoning")),
    _fmt("vehicle_global_position", (U64, "timestamp_sample"), (F64, "lat"), (F64, "lon"), (F32, "alt"),
         (BOOL, "dead_reckoning")),
    _fmt("vehicle_status", (U64, "armed_time"), (U64, "takeoff_time"), (U8, "arming_state"),
         (U8, "latest_arming_reason"), (U8, "latest_disarming_reason"), (U64, "nav_state_timestamp"),
         (U8, "nav_state_user_intention"), (U8, "nav_state"), (BOOL, "failsafe"), (U8, "vehicle_type"),
         (U8, "system_type"), (U8, "system_id"), (U8, "component_id"), (BOOL, "pre_flight_checks_pass")),
    _fmt("trajectory_setpoint", (F32, "position", 3), (F32, "velocity", 3), (F32, "acceleration", 3),
         (F32, "jerk", 3), (F32, "yaw"), (F32, "yawspeed")),
    _fmt("actuator_outputs", (U32, "noutputs"), (F32, "output", MAX_OUTPUTS)),
    _fmt("battery_status", (BOOL, "connected"), (F32, "voltage_v"), (F32, "voltage_filtered_v"), (F32, "current_a"),
         (F32, "current_filtered_a"), (F32, "current_average_a"), (F32, "discharged_mah"), (F32, "remaining"),
         (F32, "scale"), (F32, "time_remaining_s"), (F32, "temperature"), (U8, "cell_count"), (U8, "source"),
         (U8, "priority"), (U16, "capacity"), (U8, "id"), (F32, "voltage_cell_v", MAX_CELLS), (U8, "warning")),
)
LOG_RATES_HZ: dict[str, float] = {
    "vehicle_attitude": 20.0, "vehicle_local_position": 10.0, "vehicle_global_position": 5.0,
    "vehicle_status": 2.0, "trajectory_setpoint": 5.0, "actuator_outputs": 10.0, "battery_status": 5.0,
}

# PX4's vehicle_status.nav_state (msg/VehicleStatus.msg NAVIGATION_STATE_*) of each mode
NAV_STATE: dict[FlightMode, int] = {
    FlightMode.MANUAL: 0, FlightMode.ALTCTL: 1, FlightMode.POSCTL: 2, FlightMode.AUTO_MISSION: 3,
    FlightMode.AUTO_LOITER: 4, FlightMode.AUTO_READY: 4, FlightMode.AUTO_RTL: 5, FlightMode.ACRO: 10,
    FlightMode.OFFBOARD: 14, FlightMode.STABILIZED: 15, FlightMode.AUTO_TAKEOFF: 17, FlightMode.AUTO_LAND: 18,
    FlightMode.AUTO_FOLLOW_TARGET: 19, FlightMode.AUTO_PRECLAND: 20, FlightMode.ORBIT: 21,
}
NAV_STATE_DESCEND = 12
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
MAV_TYPE_QUADROTOR = 2
VEHICLE_TYPE_ROTARY_WING = 1
NAN3 = (math.nan,) * 3


def _us(shim: ShimContext, st: VehicleState) -> int:
    return int(round(shim.time_since_boot_s(st) * 1e6))


def nav_state(shim: ShimContext) -> int:
    return NAV_STATE_DESCEND if shim.commander.descending else NAV_STATE.get(shim.mode, 4)


# ------------------------------------------------------------------ samples: (shim, state) -> fields
def sample_attitude(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    return {"timestamp": t_us, "timestamp_sample": t_us, "q": shim.local_frame().quat_to_local(st.quat_wxyz)}


def sample_local_position(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    valid = shim.local_position_valid()
    frame = shim.local_frame()
    p, v = shim.local_position_ned_m(st), frame.vec_to_local(st.vel_ned_m_s)
    out: dict[str, Any] = {
        "timestamp": t_us, "timestamp_sample": t_us, "xy_valid": valid, "z_valid": valid, "v_xy_valid": valid,
        "v_z_valid": valid, "x": p[0], "y": p[1], "z": p[2], "vx": v[0], "vy": v[1], "vz": v[2], "z_deriv": v[2],
        "heading": frame.yaw_to_local(st.yaw_rad), "heading_good_for_control": True,
        "dist_bottom": shim.commander.height_m(st), "dist_bottom_valid": True, "dead_reckoning": False,
    }
    if shim.has_global_position():
        lat, lon, alt = shim.origin_global()
        out |= {"xy_global": True, "z_global": True, "ref_lat": lat, "ref_lon": lon, "ref_alt": alt}
    return out


def sample_global_position(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    if not shim.has_global_position():
        return None
    lat, lon, alt = shim.global_position(st)
    return {"timestamp": t_us, "timestamp_sample": t_us, "lat": lat, "lon": lon, "alt": alt}


def sample_trajectory_setpoint(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    sp = shim.commander.last_setpoint
    if shim.mode is not FlightMode.OFFBOARD or sp is None:
        return None
    frame = shim.local_frame()
    return {"timestamp": t_us,
            "position": NAN3 if sp.pos_ned_m is None else frame.to_local(sp.pos_ned_m),
            "velocity": NAN3 if sp.vel_ned_m_s is None else frame.vec_to_local(sp.vel_ned_m_s),
            "acceleration": NAN3, "jerk": NAN3,
            "yaw": math.nan if sp.yaw_rad is None else frame.yaw_to_local(sp.yaw_rad),
            "yawspeed": math.nan if sp.yaw_rate_rad_s is None else sp.yaw_rate_rad_s}


def sample_actuator_outputs(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    u = shim.throttle_fraction(st)
    return {"timestamp": t_us, "noutputs": 4, "output": (u,) * 4 + (0.0,) * (MAX_OUTPUTS - 4)}


def sample_battery(shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any] | None:
    bat = shim.battery
    n = bat.pack.cells
    return {"timestamp": t_us, "connected": True, "voltage_v": bat.voltage_v, "voltage_filtered_v": bat.voltage_v,
            "current_a": -1.0, "current_filtered_a": -1.0, "current_average_a": -1.0, "discharged_mah": -1.0,
            "remaining": bat.remaining_fraction, "scale": 1.0, "time_remaining_s": math.nan,
            "temperature": math.nan, "cell_count": n, "id": 1,
            "voltage_cell_v": (bat.cell_voltage_v,) * n + (0.0,) * (MAX_CELLS - n),
            "warning": int(bat.px4_warning)}


SAMPLERS: dict[str, Callable[[ShimContext, VehicleState, int], dict[str, Any] | None]] = {
    "vehicle_attitude": sample_attitude, "vehicle_local_position": sample_local_position,
    "vehicle_global_position": sample_global_position, "trajectory_setpoint": sample_trajectory_setpoint,
    "actuator_outputs": sample_actuator_outputs, "battery_status": sample_battery,
}


@dataclass(frozen=True, slots=True)
class LogFile:
    """One log on the vehicle: its path, size now and UTC start (seconds since 1970)."""

    path: Path
    size_bytes: int
    time_utc_s: int


class FlightLogger:
    """The logger of one vehicle, writing into `directory` (created when the first flight starts).
    `update(shim, st)` once per shim update; `text`, `param_changed` when the shim says or sets something."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self._fh: Any = None
        self._path: Path | None = None
        self._enc: UlogEncoder | None = None
        self._next_s: dict[str, float] = {}
        self._pending: list[bytes] = []
        self._status_key: tuple[int, int] | None = None
        self._armed_us = 0
        self._takeoff_us = 0
        self._nav_since_us = 0
        self.flights = 0

    # ------------------------------------------------------------------ what the vehicle holds
    @property
    def current(self) -> Path | None:
        """The file being written (armed), else None."""
        return self._path

    def logs(self) -> list[LogFile]:
        """Every .ulg file in the directory, oldest first (the one being written included, with its size now)."""
        if not self.directory.is_dir():
            return []
        out = []
        for p in sorted(self.directory.glob("*/*.ulg")):
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            out.append(LogFile(p, st.st_size, _utc_from_name(p) or int(st.st_mtime)))
        return out

    def erase(self) -> int:
        """Delete every log but the one being written (and empty day folders); returns how many."""
        n = 0
        for log in self.logs():
            if log.path != self._path:
                log.path.unlink(missing_ok=True)
                n += 1
        for d in self.directory.glob("*"):
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        return n

    # ------------------------------------------------------------------ from the shim
    def update(self, shim: ShimContext, st: VehicleState) -> None:
        armed = st.armed
        if armed and self._fh is None:
            self._start(shim, st)
        if self._fh is None:
            return
        now_s = shim.time_since_boot_s(st)
        t_us = _us(shim, st)
        if not self._takeoff_us and not st.landed:
            self._takeoff_us = t_us
        enc = self._enc
        assert enc is not None
        key = (int(armed), nav_state(shim))
        if self._due("vehicle_status", now_s) or key != self._status_key:
            if self._status_key is not None and key[1] != self._status_key[1]:
                self._nav_since_us = t_us
            self._status_key = key
            self._write("vehicle_status", self._status(shim, st, t_us))
        for topic, sampler in SAMPLERS.items():
            if self._due(topic, now_s) or not armed:
                values = sampler(shim, st, t_us)
                if values is not None:
                    self._write(topic, values)
        if not armed:
            self._stop()
        else:
            self._flush()

    def _due(self, topic: str, now_s: float) -> bool:
        """Whether a topic's period has come (then scheduled one period on, without drift: the 10 ms
        ticks of vehicle time carry rounding errors)."""
        nxt = self._next_s[topic]
        if now_s + 1e-6 < nxt:
            return False
        period = 1.0 / LOG_RATES_HZ[topic]
        self._next_s[topic] = nxt + period if nxt + period > now_s else now_s + period
        return True

    def text(self, shim: ShimContext, severity: int, text: str) -> None:
        """A STATUSTEXT the vehicle sends: an 'L' message while logging (a flight starting now is started)."""
        st = shim.commander.state
        if self._fh is None and st.armed:
            self._start(shim, st)
        if self._fh is not None:
            self._pending.append(UlogEncoder.log(LogLevel(min(max(int(severity), 0), 7)), _us(shim, st), text))

    def param_changed(self, name: str, value: float, integer: bool) -> None:
        if self._fh is not None:
            self._pending.append(UlogEncoder.parameter(name, value, integer))

    def close(self) -> None:
        """End the flight's file where it is (the simulator stopping with a vehicle armed)."""
        if self._fh is not None:
            self._stop()

    # ------------------------------------------------------------------ inside
    def _start(self, shim: ShimContext, st: VehicleState) -> None:
        t_us = _us(shim, st)
        utc = datetime.datetime.fromtimestamp((shim.epoch_us + t_us) / 1e6, datetime.timezone.utc)
        day = self.directory / utc.strftime("%Y-%m-%d")
        day.mkdir(parents=True, exist_ok=True)
        stem = utc.strftime("%H_%M_%S")
        path, k = day / f"{stem}.ulg", 0
        while path.exists():
            k += 1
            path = day / f"{stem}_{k}.ulg"
        self._enc = enc = UlogEncoder(TOPICS)
        table = shim.params
        params = [(n, table.get(n), table.spec(n).type is ParamType.INT32) for n in table.names]
        infos = {"sys_name": "PX4", "ver_hw": "ETASMC_SITL", "ver_sw": "etasmc_sitl",
                 "ver_sw_release": (SW_RELEASE, U32), "sys_os_name": "Linux", "sys_mcu": "etasmc_sitl simulator",
                 "time_ref_utc": 0, "time_boot_utc_us": (shim.epoch_us, U64), "sys_id": (shim.sysid, U8)}
        self._pending = [enc.begin(t_us, infos, params), *(enc.subscribe(f.name) for f in TOPICS)]
        self._fh = open(path, "wb")
        self._path = path
        self._next_s = {f.name: 0.0 for f in TOPICS}
        self._status_key = None
        self._armed_us = self._nav_since_us = t_us
        self._takeoff_us = 0
        self.flights += 1
        # the arming itself, as commander publishes vehicle_status on it
        self._status_key = (int(st.armed), nav_state(shim))
        self._due("vehicle_status", shim.time_since_boot_s(st))
        self._write("vehicle_status", self._status(shim, st, t_us))

    def _status(self, shim: ShimContext, st: VehicleState, t_us: int) -> dict[str, Any]:
        nav = nav_state(shim)
        return {"timestamp": t_us, "armed_time": self._armed_us if st.armed else 0, "takeoff_time": self._takeoff_us,
                "arming_state": ARMING_STATE_ARMED if st.armed else ARMING_STATE_DISARMED,
                "nav_state_timestamp": self._nav_since_us, "nav_state_user_intention": NAV_STATE.get(shim.mode, 4),
                "nav_state": nav, "failsafe": nav == NAV_STATE_DESCEND, "vehicle_type": VEHICLE_TYPE_ROTARY_WING,
                "system_type": MAV_TYPE_QUADROTOR, "system_id": shim.sysid, "component_id": 1,
                "pre_flight_checks_pass": not shim.commander.preflight_failures() if not st.armed else True}

    def _write(self, topic: str, values: dict[str, Any]) -> None:
        assert self._enc is not None
        self._pending.append(self._enc.data(topic, values))

    def _flush(self) -> None:
        if self._pending:
            self._fh.write(b"".join(self._pending))
            self._fh.flush()
            self._pending = []

    def _stop(self) -> None:
        self._pending.append(UlogEncoder.sync())
        self._flush()
        self._fh.close()
        self._fh = self._path = self._enc = None


def _utc_from_name(path: Path) -> int | None:
    """UTC seconds of a log from its `YYYY-MM-DD/HH_MM_SS[_k].ulg` name, None for another name."""
    try:
        stamp = datetime.datetime.strptime(f"{path.parent.name} {path.stem[:8]}", "%Y-%m-%d %H_%M_%S")
    except ValueError:
        return None
    return int(stamp.replace(tzinfo=datetime.timezone.utc).timestamp())
