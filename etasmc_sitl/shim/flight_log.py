"""PX4's logger for one vehicle: a ULog file per flight, with PX4's topic names, fields and timestamps.

As PX4 with its default SDLOG_MODE 0, a log starts when the vehicle arms and ends when it disarms; one
file per flight, in the vehicle's log directory as PX4 lays out its SD card: `DIR/YYYY-MM-DD/HH_MM_SS.ulg`
(the UTC of arming on the vehicle's clock, SYSTEM_TIME's epoch + time since boot; `_1`, `_2`... when two
flights start within one vehicle second). The bytes of every update are written and flushed at once,
whole ULog messages only, so a file being written (or left by a killed simulator) is always readable.

The topics, their fields and PX4's logging rates: `etasmc_sitl.shim.log_topics` (PX4's logged_topics.cpp and
msg/*.msg); their values: `log_samplers` (estimation, sensors, status) and `log_control` (setpoints down the
cascade, motors). As PX4's logger, every topic's format is in the file's definitions and a topic is subscribed
('A') when it is first written, so a topic that is never published (input_rc without RC, the GNSS topics in
the mocap room) has a format and no data. Each topic is sampled at its rate on the vehicle clock, without drift;
vehicle_status and failsafe_flags also at once on a change of arming or nav_state; trajectory_setpoint's
instance 1 at each setpoint change received (`setpoint_received`). An update with nothing due costs one
comparison.

Also in each file: the parameters at arming ('P', and a 'P' for every change while logging), the info PX4
writes (sys_name, ver_hw, ver_sw, ver_sw_release, sys_os_name, time_ref_utc, ver_data_format 2: the
vehicle_gps_position of PX4 1.14 on, degrees and metres) and `time_boot_utc_us` (the UTC of the vehicle's boot
in microseconds, to put the log's timestamps on a calendar), and every STATUSTEXT the vehicle sends while logging
as an 'L' message (MAVLink severities are syslog's levels).
"""

from __future__ import annotations

import datetime
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.plant.interface import Setpoint, VehicleState
from etasmc_sitl.plant.params import ParamType
from etasmc_sitl.shim import log_control as ctl
from etasmc_sitl.shim import log_samplers as smp
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.log_topics import LOG_RATES_HZ, SETPOINT_CHANGES, SETPOINT_CHANGES_INFO, TOPICS
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.ulog import LogLevel, UlogEncoder

U8, U32, U64 = "uint8_t", "uint32_t", "uint64_t"
SW_RELEASE = 0x010F00FF          # ver_sw_release: PX4 1.15.0 release, as AUTOPILOT_VERSION reports
DATA_FORMAT = 2                  # ver_data_format: vehicle_gps_position in degrees and metres (PX4 >= 1.14)
WRITE_PERIOD_S = 0.1             # the file gets what was logged at least this often (vehicle time), whole messages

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

Sampler = Callable[[ShimContext, VehicleState, int, Any], "dict[str, Any] | None"]
# in this order each due topic is sampled (the controller's estimate is evaluated once per instant); input_rc has
# no sampler: PX4 publishes it only when an RC frame is decoded, and this vehicle has no RC receiver
SAMPLERS: dict[str, Sampler] = {
    "vehicle_attitude": smp.sample_attitude, "vehicle_local_position": smp.sample_local_position,
    "vehicle_global_position": smp.sample_global_position, "vehicle_gps_position": smp.sample_gps,
    "sensor_gps": smp.sample_gps, "sensor_combined": smp.sample_sensor_combined,
    "vehicle_angular_velocity": smp.sample_angular_velocity, "vehicle_air_data": smp.sample_air_data,
    "sensor_baro": smp.sample_baro, "vehicle_magnetometer": smp.sample_magnetometer,
    "vehicle_imu_status": smp.sample_imu_status, "estimator_status": smp.sample_estimator_status,
    "vehicle_visual_odometry": smp.sample_visual_odometry, "battery_status": smp.sample_battery,
    "manual_control_setpoint": smp.sample_manual_control,
    "trajectory_setpoint": ctl.sample_trajectory_setpoint,
    "vehicle_local_position_setpoint": ctl.sample_local_position_setpoint,
    "vehicle_attitude_setpoint": ctl.sample_attitude_setpoint, "vehicle_rates_setpoint": ctl.sample_rates_setpoint,
    "vehicle_thrust_setpoint": ctl.sample_thrust_setpoint, "vehicle_torque_setpoint": ctl.sample_torque_setpoint,
    "actuator_motors": ctl.sample_actuator_motors, "actuator_outputs": ctl.sample_actuator_outputs,
}
# sampled with vehicle_status: on its schedule and at once on a change of arming or nav_state
STATUS_TOPICS: dict[str, Sampler] = {"failsafe_flags": smp.sample_failsafe_flags}


def _us(shim: ShimContext, st: VehicleState) -> int:
    return int(round(shim.time_since_boot_s(st) * 1e6))


def nav_state(shim: ShimContext) -> int:
    return NAV_STATE_DESCEND if shim.commander.descending else NAV_STATE.get(shim.mode, 4)


def _same(a: tuple, b: tuple) -> bool:
    """Equal, NaN equal to NaN (a setpoint's uncontrolled fields)."""
    return len(a) == len(b) and all(x == y or (x != x and y != y) for x, y in zip(a, b))


@dataclass(frozen=True, slots=True)
class LogFile:
    """One log on the vehicle: its path, size now and UTC start (seconds since 1970)."""

    path: Path
    size_bytes: int
    time_utc_s: int


class FlightLogger:
    """The logger of one vehicle, writing into `directory` (created when the first flight starts).
    `update(shim, st)` once per shim update; `text`, `param_changed`, `setpoint_received` when the shim says,
    sets or receives something."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self._fh: Any = None
        self._path: Path | None = None
        self._enc: UlogEncoder | None = None
        self._next_s: dict[str, float] = {}
        self._schedule: list[list] = []
        self._writers: dict[tuple[str, int], Callable[[dict[str, Any]], bytes]] = {}
        self._next_any_s = math.inf
        self._write_due_s = 0.0
        self._pending: list[bytes] = []
        self._status_key: tuple[int, int] | None = None
        self._armed_us = 0
        self._takeoff_us = 0
        self._nav_since_us = 0
        self._memory: smp.LogMemory | None = None
        self._last_setpoint: tuple | None = None       # the last offboard setpoint received (its wire values)
        self.setpoint_changes = 0                       # changes logged in the current (or last) flight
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
        if not self._takeoff_us and not st.landed:
            self._takeoff_us = _us(shim, st)
        key = (int(armed), nav_state(shim))
        if armed and key == self._status_key and now_s + 1e-6 < self._next_any_s:
            self._flush(now_s)                              # nothing due: what the shim said meanwhile
            return
        t_us = _us(shim, st)
        if self._due("vehicle_status", now_s) or key != self._status_key:
            if self._status_key is not None and key[1] != self._status_key[1]:
                self._nav_since_us = t_us
            self._status_key = key
            self._write("vehicle_status", self._status(shim, st, t_us))
            for topic, sampler in STATUS_TOPICS.items():
                self._sample(topic, sampler, shim, st, t_us)
        soonest = self._next_s["vehicle_status"]
        memory, writers = self._memory, self._writers
        for group in self._schedule:                # [next due s, period s, [(topic, sampler)...]], inline for speed
            nxt = group[0]
            if now_s + 1e-6 >= nxt or not armed:
                period = group[1]
                group[0] = nxt = nxt + period if nxt + period > now_s else now_s + period
                for topic, sampler in group[2]:
                    values = sampler(shim, st, t_us, memory)
                    if values is not None:
                        w = writers.get((topic, 0))
                        if w is None:
                            self._write(topic, values)
                        else:
                            self._pending.append(w(values))
            if nxt < soonest:
                soonest = nxt
        self._next_any_s = soonest
        if not armed:
            self._stop()
        else:
            self._flush(now_s)

    def _sample(self, topic: str, sampler: Sampler, shim: ShimContext, st: VehicleState, t_us: int) -> None:
        values = sampler(shim, st, t_us, self._memory)
        if values is not None:
            self._write(topic, values)

    def _due(self, topic: str, now_s: float) -> bool:
        """Whether a topic's period has come (then scheduled one period on, without drift: the 10 ms
        ticks of vehicle time carry rounding errors)."""
        nxt = self._next_s[topic]
        if now_s + 1e-6 < nxt:
            return False
        period = 1.0 / LOG_RATES_HZ[topic]
        self._next_s[topic] = nxt + period if nxt + period > now_s else now_s + period
        return True

    def setpoint_received(self, shim: ShimContext, wire: tuple, setpoint: Setpoint) -> None:
        """An offboard position/velocity setpoint accepted (`wire`: the message's frame, type_mask and the fields
        it uses, as received; `setpoint` as decoded): while logging, one trajectory_setpoint sample of instance
        SETPOINT_CHANGES when it differs from the one received before it, stamped now (its arrival)."""
        changed = self._last_setpoint is None or not _same(wire, self._last_setpoint)
        self._last_setpoint = wire
        if not changed or self._fh is None:
            return
        self._write("trajectory_setpoint", ctl.trajectory_values(shim, setpoint, _us(shim, shim.commander.state)),
                    SETPOINT_CHANGES)
        self.setpoint_changes += 1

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
        self._writers = {}
        table = shim.params
        params = [(n, table.get(n), table.spec(n).type is ParamType.INT32) for n in table.names]
        infos = {"sys_name": "PX4", "ver_hw": "ETASMC_SITL", "ver_sw": "etasmc_sitl",
                 "ver_sw_release": (SW_RELEASE, U32), "sys_os_name": "Linux", "sys_mcu": "etasmc_sitl simulator",
                 "ver_data_format": (DATA_FORMAT, U32), "time_ref_utc": 0, "time_boot_utc_us": (shim.epoch_us, U64),
                 "sys_id": (shim.sysid, U8), SETPOINT_CHANGES_INFO[0]: SETPOINT_CHANGES_INFO[1]}
        self._pending = [enc.begin(t_us, infos, params)]
        self._write_due_s = self._next_any_s = -math.inf
        self._fh = open(path, "wb")
        self._path = path
        # each topic's first sample at arming, then one per period from there (-inf: due now)
        self._next_s = {"vehicle_status": -math.inf}
        # topics of one rate stay due together (they start together): one check per rate, not per topic
        groups: dict[float, list] = {}
        for name, sampler in SAMPLERS.items():
            groups.setdefault(LOG_RATES_HZ[name], []).append((name, sampler))
        self._schedule = [[-math.inf, 1.0 / rate, topics] for rate, topics in groups.items()]
        self._status_key = None
        self._armed_us = self._nav_since_us = t_us
        self._takeoff_us = 0
        self._memory = smp.new_memory(shim, {n: table.get(n) for n in table.names})
        self.setpoint_changes = 0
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
                "nav_state": nav, "failsafe": nav == NAV_STATE_DESCEND, "failsafe_and_user_took_over": False,
                "vehicle_type": VEHICLE_TYPE_ROTARY_WING, "is_vtol": False,
                "system_type": MAV_TYPE_QUADROTOR, "system_id": shim.sysid, "component_id": 1,
                "pre_flight_checks_pass": not shim.commander.preflight_failures() if not st.armed else True}

    def _write(self, topic: str, values: dict[str, Any], instance: int = 0) -> None:
        """One sample; the topic instance subscribed ('A') when first written, as PX4's logger does."""
        w = self._writers.get((topic, instance))
        if w is None:
            enc = self._enc
            assert enc is not None
            self._pending.append(enc.subscribe(topic, instance))
            w = self._writers[(topic, instance)] = enc.writer(topic, instance)
        self._pending.append(w(values))

    def _flush(self, now_s: float | None = None) -> None:
        """Write and flush what is pending: now (`now_s` None), or when WRITE_PERIOD_S has passed since the last
        write (a write per update would cost more than the samples it writes)."""
        if now_s is not None and now_s + 1e-6 < self._write_due_s:
            return
        if now_s is not None:
            self._write_due_s = now_s + WRITE_PERIOD_S
        if self._pending:
            self._fh.write(b"".join(self._pending))
            self._fh.flush()
            self._pending = []

    def _stop(self) -> None:
        self._pending.append(UlogEncoder.sync())
        self._flush()
        self._fh.close()
        self._fh = self._path = self._enc = self._memory = None
        self._next_any_s = math.inf


def _utc_from_name(path: Path) -> int | None:
    """UTC seconds of a log from its `YYYY-MM-DD/HH_MM_SS[_k].ulg` name, None for another name."""
    try:
        stamp = datetime.datetime.strptime(f"{path.parent.name} {path.stem[:8]}", "%Y-%m-%d %H_%M_%S")
    except ValueError:
        return None
    return int(stamp.replace(tzinfo=datetime.timezone.utc).timestamp())
