"""PX4's behaviour over MAVLink 2 for one simulated vehicle, with no sockets and no clock of its own.

`Px4Shim` sits between a `Vehicle` (plant + inner loops) and a MAVLink byte stream:

    shim.receive(datagram, wall_s)   bytes in: parsed, handled at once (commands, params, setpoints)
    shim.step(duration_s, wall_s)    advance the vehicle, run the commander (mode logic, failsafes,
                                     auto-disarm) and schedule telemetry
    shim.drain()                     bytes out: [(message bytes, is_heartbeat), ...]

All of PX4's timeouts (COM_OF_LOSS_T, COM_DISARM_LAND, COM_DISARM_PRFLT) and stream rates are on the
vehicle clock (`vehicle.time_s`), as PX4 does under PX4_SIM_SPEED_FACTOR; heartbeats are sent at
least once per wall-clock second (`wall_s`) whatever the speed factor, so a ground station never
drops the link. Every datagram is parsed on its own (a frame never spans datagrams), so a
truncated frame cannot swallow the next good one; malformed bytes and unknown messages are counted
in `counters` and otherwise ignored.

Hostile input is refused as PX4 refuses it, never by a traceback: a command with a malformed
parameter gets MAV_RESULT_DENIED (an unknown command MAV_RESULT_UNSUPPORTED), a PARAM_SET out of range
is echoed with the old value, an offboard setpoint with a non-finite used field is dropped and does
not count as a live stream. Each kind of bad input is logged once, then at most once per 10 s of wall
time (`badinput.BadInputLog`); every table that input can grow is bounded.

Frames: the plant works in its own NED frame; the vehicle's local frame (LOCAL_POSITION_NED,
offboard setpoints) has its origin where the vehicle was created, as PX4's EKF origin is where it
booted; `world_offset_ned_m` takes plant coordinates to the world frame whose origin is
`reference` (lat, lon, alt), used for GLOBAL_POSITION_INT and HOME_POSITION.
"""

from __future__ import annotations

import collections
import enum
import logging
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError, EtasmcError
from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle, VehicleState
from etasmc_sitl.shim import ftp
from etasmc_sitl.shim.badinput import BadInput, BadInputLog, BoundedCounts
from etasmc_sitl.shim.battery import SimulatedBattery
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.shim.messages import MAVLINK_MSG_ID_PROTOCOL_VERSION, protocol_version_message
from etasmc_sitl.shim.modes import FlightMode, LandedState, OffboardLossAction
from etasmc_sitl.shim.params import SHIM_PARAMS, ParamSpec, ParamTable, ParamType
from etasmc_sitl.shim.statustext import next_chunk_id, statustext_chunks

_log = logging.getLogger(__name__)

COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
FORCE_MAGIC = 21196.0            # COMPONENT_ARM_DISARM param2: skip checks / disarm in air
PX4_VERSION = (1, 15, 0)         # reported in AUTOPILOT_VERSION (firmware type: release)

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED
_IGN_X, _IGN_Y, _IGN_Z = 1 << 0, 1 << 1, 1 << 2
_IGN_VX, _IGN_VY, _IGN_VZ = 1 << 3, 1 << 4, 1 << 5
_IGN_YAW, _IGN_YAW_RATE = 1 << 10, 1 << 11
_POS_BITS = _IGN_X | _IGN_Y | _IGN_Z
_VEL_BITS = _IGN_VX | _IGN_VY | _IGN_VZ
# every field a type_mask can select: (bit, field); acceleration/force (bits 6-8) included although
# this vehicle does not follow them, so that a non-finite one is never taken for a live stream
_SETPOINT_FIELDS = ((0, "x"), (1, "y"), (2, "z"), (3, "vx"), (4, "vy"), (5, "vz"), (6, "afx"), (7, "afy"),
                    (8, "afz"), (10, "yaw"), (11, "yaw_rate"))

MAX_MESSAGE_ID = (1 << 24) - 1           # MAVLink 2 message ids are 24-bit
MAX_IGNORED_TYPES = 32                   # distinct names in `ignored_types`, then "other"
MAX_SETPOINT_SOURCES = 16                # (sysid, compid) pairs in `setpoint_sources`, oldest dropped
COMMAND_LOG_LEN = 256
HOVER_THRUST_FRACTION = 0.5              # PX4's MPC_THR_HOVER default, for VFR_HUD when the plant does not tell
HEALTH_FAILURES_TEXT = "Arming denied: Resolve system health failures first"   # PX4 commander's wording
# mission protocol: the components PX4's mission manager answers for (CHECK_SYSID_COMPID_MISSION)
_MISSION_COMPONENTS = (0, COMPONENT_ID, mavlink.MAV_COMP_ID_MISSIONPLANNER)
_MISSION_TYPES = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)


class Sensor(enum.Enum):
    """Sensors with a SYS_STATUS bit, a preflight check and a MAV_CMD_INJECT_FAILURE unit."""

    GYRO = (mavlink.FAILURE_UNIT_SENSOR_GYRO, mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO)
    ACCEL = (mavlink.FAILURE_UNIT_SENSOR_ACCEL, mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
    MAG = (mavlink.FAILURE_UNIT_SENSOR_MAG, mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG)
    BARO = (mavlink.FAILURE_UNIT_SENSOR_BARO, mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
    GPS = (mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.MAV_SYS_STATUS_SENSOR_GPS)

    @property
    def failure_unit(self) -> int:
        return self.value[0]

    @property
    def status_bit(self) -> int:
        return self.value[1]


_SENSOR_BY_UNIT = {s.failure_unit: s for s in Sensor}

# Streams this shim can send, with their default rates in Hz of vehicle time (0 = only on request).
DEFAULT_STREAM_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 0.0,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,              # PX4's default on a normal link
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,       # PX4's default on a normal link
}
# what REQUEST_MESSAGE can ask for besides the streams
_ON_REQUEST_ONLY = (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                    MAVLINK_MSG_ID_PROTOCOL_VERSION)
HEARTBEAT_RATE_HZ = 1.0
HEARTBEAT_MAX_WALL_GAP_S = 1.0
MAX_STREAM_RATE_HZ = 250.0


@dataclass(slots=True)
class ShimCounters:
    """What came in and went out; nothing here is ever fatal."""

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0
    rx_bad: int = 0            # undecodable bytes / frames (bad prefix, CRC, length, id outside the dialect)
    rx_ignored: int = 0        # well-formed messages this shim does not handle
    rx_foreign: int = 0        # well-formed messages addressed to another system/component
    rx_refused: int = 0        # well-formed, for us, refused for a malformed value (command, setpoint, param)
    commands: int = 0          # commands answered (one COMMAND_ACK each)
    setpoints: int = 0         # offboard setpoints accepted
    tx_messages: int = 0
    commander_errors: int = 0  # plant refused an action the commander took (logged)
    handler_errors: int = 0    # internal errors while handling a message (a bug; logged, rate-limited)


@dataclass(slots=True)
class _OffboardInput:
    setpoint: Setpoint | None = None
    last_rx_s: float = -math.inf
    last_rx_wall_s: float = -math.inf


class _BadParam(Exception):
    """A command parameter that PX4 would refuse: the command gets MAV_RESULT_DENIED."""

    def __init__(self, detail: str, text: str | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.text = text         # STATUSTEXT PX4 sends for it, if any


def _whole(p: tuple[float, ...], i: int, lo: int, hi: int, what: str) -> int:
    """Command parameter i (0-based) as a whole number in lo..hi, else _BadParam."""
    x = p[i]
    if not (math.isfinite(x) and x == math.floor(x) and lo <= x <= hi):
        raise _BadParam(f"param{i + 1} ({what}) = {x!r}, accepted a whole number in {lo}..{hi}")
    return int(x)


@dataclass(slots=True)
class _Stream:
    interval_s: float            # <= 0: off
    next_s: float = 0.0


def _vehicle_params(vehicle: Vehicle) -> dict[str, float]:
    params = getattr(vehicle, "params", None)
    if params is None:
        return {}
    if callable(params):
        params = params()
    return {str(k): float(v) for k, v in dict(params).items()}


class Px4Shim:
    """One vehicle's PX4: commander, navigator modes, offboard, failsafe, telemetry, params."""

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        sysid: int,
        reference: GeoReference = GeoReference(),
        world_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        params: dict[str, float] | None = None,
        stream_rates_hz: dict[int, float] | None = None,
        epoch_s: float = 1_767_225_600.0,
    ) -> None:
        if not (1 <= int(sysid) <= 254):
            raise ConfigError(f"sysid must be in 1..254, got {sysid!r}")
        self.vehicle = vehicle
        self.sysid = int(sysid)
        self.reference = reference
        self.counters = ShimCounters()
        # well-formed messages not handled, by type: at most MAX_IGNORED_TYPES names, then "other"
        self.ignored_types = BoundedCounts(MAX_IGNORED_TYPES)
        self.bad_input = BadInputLog(f"sysid {self.sysid}", _log)
        # every command handled (COMMAND_LONG, COMMAND_INT, SET_MODE as DO_SET_MODE), newest last:
        # {"time_s": vehicle time since boot, "command", "src_system", "src_component", "result"}
        self.command_log: collections.deque[dict[str, Any]] = collections.deque(maxlen=COMMAND_LOG_LEN)
        # accepted offboard setpoints by (src_system, src_component): {"count", "last_time_s"}; at most
        # MAX_SETPOINT_SOURCES sources, the one heard from longest ago dropped first
        self.setpoint_sources: dict[tuple[int, int], dict[str, Any]] = {}
        # every offboard-loss failsafe: when (vehicle time since boot), and how long since the last setpoint
        # in vehicle and wall time (a wall gap much shorter than the vehicle gap points at the simulator)
        self.offboard_losses: collections.deque[dict[str, float]] = collections.deque(maxlen=16)
        self.battery = SimulatedBattery()
        self._statustext_id = 0
        self._wall_s = 0.0
        self._tx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPONENT_ID)
        self._rx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPONENT_ID)
        self._rx.robust_parsing = True
        self._out: list[tuple[bytes, bool]] = []

        # parameters: the shim's own, then the vehicle's PX4-named ones
        vehicle_values = _vehicle_params(vehicle)
        self._vehicle_param_names = set(vehicle_values)
        specs: list[ParamSpec] = list(SHIM_PARAMS)
        own = {s.name for s in specs}
        for name, value in vehicle_values.items():
            if name not in own:
                specs.append(_vehicle_param_spec(name, value))
        specs.append(ParamSpec("MAV_SYS_ID", ParamType.INT32, self.sysid, 1, 254, "system id (read only here)"))
        self.params = ParamTable(specs)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ConfigError(f"unknown parameter {name!r}; known: {', '.join(self.params.names)}")
            self.set_param(name, value)

        st0 = vehicle.state()
        self._origin_plant_ned_m = st0.pos_ned_m          # local (0,0,0) in plant coordinates
        self._world_offset = tuple(float(v) for v in world_offset_ned_m)
        self._t0_s = st0.time_s
        self._epoch_us = int(epoch_s * 1e6)

        self.mode = FlightMode.AUTO_LOITER
        self._failed: set[Sensor] = set()
        # PX4's "mavlink_signal" failure: the vehicle keeps flying but sends nothing (a dead radio)
        self._silent = False
        self._silence_next = None
        self._offboard = _OffboardInput()
        self._armed_at_s: float | None = None
        self._landed_since_s: float | None = None
        self._has_flown = False
        self._takeoff_alt_m = self.params.get("MIS_TAKEOFF_ALT")
        self._state = st0

        rates = dict(DEFAULT_STREAM_RATES_HZ)
        rates.update(stream_rates_hz or {})
        self._default_rates = dict(rates)
        self._streams: dict[int, _Stream] = {}
        for msg_id, hz in rates.items():
            if not (isinstance(msg_id, int) and 0 <= msg_id <= MAX_MESSAGE_ID and math.isfinite(hz) and hz >= 0.0):
                raise ConfigError(f"stream rate {msg_id!r}: {hz!r} Hz; accepted a message id in 0..{MAX_MESSAGE_ID} "
                                  "and a rate >= 0 Hz")
            self._set_stream_rate(msg_id, hz)
        self._hb_next_s = -math.inf
        self._hb_last_wall_s = -math.inf

    # ================================================================== public API
    @property
    def armed(self) -> bool:
        return self._state.armed

    @property
    def time_s(self) -> float:
        return self.vehicle.time_s

    @property
    def local_origin_world_ned_m(self) -> tuple[float, float, float]:
        """Where this vehicle's local (0, 0, 0) sits in the world frame."""
        return tuple(o + w for o, w in zip(self._origin_plant_ned_m, self._world_offset))

    def set_param(self, name: str, value: float) -> float:
        """Set a parameter (the vehicle's own ones are written through); returns the stored value.

        Never clamps: a value out of range, not finite or not whole for an INT32 raises ConfigError
        (with the name, the value and the accepted range), one the vehicle refuses raises the vehicle's
        EtasmcError; either way the parameter keeps its old value."""
        v = self.params.check(name, value)
        if name in self._vehicle_param_names:
            setter = getattr(self.vehicle, "set_param", None)
            if setter is not None:
                setter(name, v)          # the plant's limits win: raises, nothing stored
        return self.params.set(name, v)

    def input_record(self) -> dict[str, Any]:
        """What this vehicle was sent, JSON-ready (for a simulator's stop record): the command log, the
        setpoint sources as a list, and the bad-input totals by kind."""
        return {
            "command_log": list(self.command_log),
            "setpoint_sources": [{"src_system": k[0], "src_component": k[1], **v}
                                 for k, v in self.setpoint_sources.items()],
            "bad_input": self.bad_input.counts,
            "offboard_losses": list(self.offboard_losses),
            "ignored_types": dict(self.ignored_types),
        }

    def inject_failure(self, sensor: Sensor, *, failed: bool = True) -> None:
        """Make a sensor unhealthy (or healthy again): SYS_STATUS, GPS fix and the arming checks follow."""
        if failed:
            self._failed.add(sensor)
        else:
            self._failed.discard(sensor)

    def preflight_failures(self) -> list[str]:
        """Reasons arming would be denied now (empty when armable), as PX4 words them: health failures
        (sensors, battery) first, then PX4's closing line for them, then the mode's own refusals."""
        reasons = [f"Preflight Fail: {s.name.lower()} sensor unhealthy" for s in Sensor if s in self._failed]
        if self.battery.warning:
            reasons.append("Low battery level")       # PX4's batteryCheck wording
        if reasons:
            reasons.append(HEALTH_FAILURES_TEXT)
        if not self._state.landed:
            reasons.append("Arming denied: vehicle not landed")
        if self.mode is FlightMode.OFFBOARD and not self.offboard_available():
            reasons.append("Arming denied: no offboard setpoints")
        if self.mode in (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.STABILIZED,
                         FlightMode.ACRO):
            reasons.append("Arming denied: manual control lost")
        return reasons

    def offboard_available(self) -> bool:
        """PX4's 'offboard control signal': a setpoint arrived within COM_OF_LOSS_T (vehicle time)."""
        return self.time_s - self._offboard.last_rx_s <= self.params.get("COM_OF_LOSS_T")

    def receive(self, datagram: bytes, wall_s: float = 0.0) -> None:
        """Parse one UDP datagram and handle every message in it."""
        c = self.counters
        c.rx_datagrams += 1
        c.rx_bytes += len(datagram)
        self._wall_s = wall_s
        rx = self._rx
        try:
            msgs = rx.parse_buffer(datagram) or []
        except Exception as exc:   # pymavlink raises more than MAVError on hostile input
            msgs = []
            c.rx_bad += 1
            self.bad_input.report(BadInput.UNDECODABLE, wall_s, f"parser raised {exc!r}"[:200])
        # a frame never spans datagrams: drop whatever partial frame is left
        if rx.buf_len():
            c.rx_bad += 1
            self.bad_input.report(BadInput.UNDECODABLE, wall_s, f"{rx.buf_len()} bytes of an incomplete frame")
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        for msg in msgs:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                c.rx_bad += 1
                self.bad_input.report(BadInput.UNDECODABLE, wall_s, str(getattr(msg, "reason", "bad data"))[:120])
                continue
            if isinstance(msg, mavlink.MAVLink_unknown):   # an id outside the dialect: its CRC cannot be checked
                c.rx_bad += 1
                self.bad_input.report(BadInput.UNDECODABLE, wall_s, msg.get_type())
                continue
            c.rx_messages += 1
            try:
                self._handle(msg)
            except Exception as exc:   # never let one message take the vehicle down; a counter, no traceback
                c.handler_errors += 1
                self.bad_input.report(BadInput.HANDLER_ERROR, wall_s,
                                      f"{msg.get_type()}: {exc!r}"[:200])

    def step(self, duration_s: float, wall_s: float) -> None:
        """Advance the vehicle by `duration_s` of vehicle time, then run `update`."""
        if duration_s > 0.0:
            self.vehicle.advance(duration_s)
        self.update(wall_s)

    def update(self, wall_s: float) -> None:
        """Commander tick at the vehicle's current time, then due telemetry."""
        self._wall_s = wall_s
        self._state = st = self.vehicle.state()
        now = st.time_s
        self.battery.update(now, st.armed, self.params.get("SIM_BAT_DRAIN"), self.params.get("SIM_BAT_MIN_PCT"))
        try:
            self._commander(st, now)
        except EtasmcError as exc:      # a plant refusing a failsafe action must not stop the vehicle's link
            self.counters.commander_errors += 1
            _log.warning("sysid %d: commander action failed: %s", self.sysid, exc)
            self._state = st = self.vehicle.state()
        self._telemetry(st, now, wall_s)

    def time_since_boot_s(self, st: VehicleState | None = None) -> float:
        """The vehicle clock as MAVLink reports it (time_boot_ms, ODOMETRY's time_usec)."""
        return (st or self._state).time_s - self._t0_s

    def drain(self) -> list[tuple[bytes, bool]]:
        """Everything queued for sending since the last drain: (bytes, is_heartbeat). Nothing while the
        MAVLink signal is failed (the acknowledgement of that command still goes out first)."""
        out, self._out = self._out, []
        silent = self._silent
        if self._silence_next is not None:
            self._silent, self._silence_next = self._silence_next, None
        if silent:
            self.counters.tx_messages -= len(out)
            return []
        return out

    # ================================================================== commander
    def _commander(self, st: VehicleState, now: float) -> None:
        # takeoff finished -> Hold (PX4 switches to AUTO_LOITER at the takeoff altitude)
        if self.mode is FlightMode.AUTO_TAKEOFF and st.armed and not st.landed:
            height = self._height_m(st)
            reached = height >= self._takeoff_alt_m - self.params.get("NAV_MC_ALT_RAD") and abs(st.vel_ned_m_s[2]) < 0.3
            if st.guidance is Guidance.HOLD or reached:
                # the plant keeps climbing to the target and holds there itself
                self._set_mode(FlightMode.AUTO_LOITER, "Takeoff complete, holding")
        # offboard loss failsafe
        if self.mode is FlightMode.OFFBOARD and not self.offboard_available():
            ob = self._offboard
            self.offboard_losses.append({"time_s": round(now - self._t0_s, 4),
                                         "since_setpoint_s": round(now - ob.last_rx_s, 4),
                                         "since_setpoint_wall_s": round(self._wall_s - ob.last_rx_wall_s, 4)})
            action = OffboardLossAction.from_param(int(self.params.get("COM_OBL_RC_ACT")))
            if action is OffboardLossAction.LAND:
                self._enter_land("Failsafe: offboard signal lost, landing")
            elif action is OffboardLossAction.DISARM:
                self._set_mode(FlightMode.AUTO_LOITER, "Failsafe: offboard signal lost, disarming")
                self._disarm(st, "offboard loss")
            else:
                self._enter_hold("Failsafe: offboard signal lost, holding")
        # landed detector bookkeeping and auto-disarm
        if st.armed:
            if not st.landed:
                self._has_flown = True
                self._landed_since_s = None
            elif self._landed_since_s is None:
                self._landed_since_s = now
            t_land = self.params.get("COM_DISARM_LAND")
            t_prflt = self.params.get("COM_DISARM_PRFLT")
            if st.landed and self._has_flown and t_land > 0 and now - self._landed_since_s >= t_land:
                self._disarm(st, "auto-disarm after landing")
            elif (st.landed and not self._has_flown and t_prflt > 0 and self._armed_at_s is not None
                  and now - self._armed_at_s >= t_prflt and self.mode is not FlightMode.AUTO_TAKEOFF):
                self._disarm(st, "auto-disarm: no takeoff")

    def _height_m(self, st: VehicleState) -> float:
        return -(st.pos_ned_m[2] - self._origin_plant_ned_m[2])

    def _set_mode(self, mode: FlightMode, text: str | None = None) -> None:
        if mode is not self.mode:
            self.mode = mode
            if text:
                self._statustext(mavlink.MAV_SEVERITY_INFO, text)
            self._queue_heartbeat()       # report the change at once

    def _enter_hold(self, text: str | None = None) -> None:
        st = self.vehicle.state()
        if st.armed and not st.landed:
            self.vehicle.set_guidance(Guidance.HOLD)
        elif st.armed:
            self.vehicle.set_guidance(Guidance.GROUND)
        self._set_mode(FlightMode.AUTO_LOITER, text)

    def _enter_land(self, text: str | None = None) -> None:
        st = self.vehicle.state()
        if st.armed:
            self.vehicle.set_guidance(Guidance.LAND)
        self._set_mode(FlightMode.AUTO_LAND, text)

    def _enter_takeoff(self, alt_m: float) -> None:
        self._takeoff_alt_m = alt_m
        st = self.vehicle.state()
        if st.armed:
            self.vehicle.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=alt_m)
        self._set_mode(FlightMode.AUTO_TAKEOFF)

    def _enter_offboard(self) -> None:
        st = self.vehicle.state()
        if self._offboard.setpoint is not None:
            self.vehicle.set_setpoint(self._offboard.setpoint)
        if st.armed:
            self.vehicle.set_guidance(Guidance.OFFBOARD)
        self._set_mode(FlightMode.OFFBOARD)

    def _arm(self, force: bool) -> tuple[int, str | None]:
        st = self.vehicle.state()
        if st.armed:
            return mavlink.MAV_RESULT_ACCEPTED, None
        failures = [] if force else self.preflight_failures()
        if failures:       # PX4 reports every failed check, then denies
            for text in failures:
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, text)
            return mavlink.MAV_RESULT_DENIED, None
        try:
            self.vehicle.arm()
        except EtasmcError as exc:
            return mavlink.MAV_RESULT_DENIED, f"Arming denied: {exc}"
        self._armed_at_s = st.time_s
        self._has_flown = False
        self._landed_since_s = None
        # the selected mode takes over
        if self.mode is FlightMode.AUTO_TAKEOFF:
            self.vehicle.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=self._takeoff_alt_m)
        elif self.mode is FlightMode.OFFBOARD:
            self._enter_offboard()
        elif self.mode is FlightMode.AUTO_LAND:
            self.vehicle.set_guidance(Guidance.LAND)
        else:
            self.vehicle.set_guidance(Guidance.GROUND)
        self._state = self.vehicle.state()
        self._statustext(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
        self._queue_heartbeat()
        return mavlink.MAV_RESULT_ACCEPTED, None

    def _disarm(self, st: VehicleState, why: str) -> None:
        self.vehicle.disarm()
        self._armed_at_s = None
        self._landed_since_s = None
        self._state = self.vehicle.state()
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"Disarmed ({why})")
        self._queue_heartbeat()

    # ================================================================== message handling
    def _for_me(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, COMPONENT_ID)

    def _handle(self, msg: Any) -> None:
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return
        handler = _HANDLERS.get(mid)
        if handler is None:
            self.counters.rx_ignored += 1
            self.ignored_types.add(msg.get_type())
            return
        handler(self, msg)

    def _refused(self, kind: BadInput, detail: str, text: str | None = None,
                 severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Count and (rate-limited) log one refused input; `text` goes out as STATUSTEXT with the log line."""
        self.counters.rx_refused += 1
        if self.bad_input.report(kind, self._wall_s, detail) and text:
            self._statustext(severity, text)

    def _on_command_long(self, msg: Any) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_command_int(self, msg: Any) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        self._command(msg.command, params, msg.get_srcSystem(), msg.get_srcComponent())

    def _command(self, command: int, p: tuple[float, ...], src_sys: int, src_comp: int) -> None:
        """Run one command and answer it with exactly one COMMAND_ACK, whatever happens inside."""
        self.counters.commands += 1
        after: list[int] = []
        text: str | None = None
        try:
            result, text = self._dispatch_command(command, p, after)
        except _BadParam as bad:        # PX4 refuses a malformed parameter of a command it knows
            result = mavlink.MAV_RESULT_DENIED
            self._refused(BadInput.COMMAND_PARAM, f"command {command}: {bad.detail}", bad.text,
                          mavlink.MAV_SEVERITY_CRITICAL)
        except EtasmcError as exc:      # the plant refused (PlantError / ConfigError): say so, stay up
            result, text = mavlink.MAV_RESULT_FAILED, f"Command {command} failed: {exc}"
        except Exception as exc:        # a bug must not cost the sender its ACK
            result = mavlink.MAV_RESULT_FAILED
            self.counters.handler_errors += 1
            self.bad_input.report(BadInput.HANDLER_ERROR, self._wall_s,
                                  f"command {command}: {exc!r}"[:200])
        self._queue(self._tx.command_ack_encode(command, result, 0, 0, src_sys, src_comp))
        self.command_log.append({"time_s": self.vehicle.time_s - self._t0_s, "command": int(command),
                                 "src_system": int(src_sys), "src_component": int(src_comp), "result": int(result)})
        if text:
            sev = mavlink.MAV_SEVERITY_INFO if result == mavlink.MAV_RESULT_ACCEPTED else mavlink.MAV_SEVERITY_CRITICAL
            self._statustext(sev, text)
        for msg_id in after:     # REQUEST_MESSAGE answers follow the ACK
            self._send_message(msg_id, self.vehicle.state())

    def _dispatch_command(self, command: int, p: tuple[float, ...], after: list[int]) -> tuple[int, str | None]:
        """(MAV_RESULT, STATUSTEXT or None) of one command; a malformed parameter of a known command
        raises _BadParam (-> DENIED); an unknown command is UNSUPPORTED. Parameters a command does not
        read are not checked (PX4 ignores them too)."""
        A, D, U = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
        st = self.vehicle.state()
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            # param1: exactly 0 (disarm) or 1 (arm); param2: PX4's magic 21196 forces (skip the arming
            # checks / disarm in the air), rounded as PX4's lroundf; any other value, NaN included, is normal
            if p[0] not in (0.0, 1.0):
                raise _BadParam(f"param1 (arm) = {p[0]!r}, accepted 0 or 1",
                                f"Unsupported ARM_DISARM param: {p[0]:.3f}")
            force = math.isfinite(p[1]) and math.floor(p[1] + 0.5) == FORCE_MAGIC
            if p[0] == 1.0:
                return self._arm(force)
            if not st.armed:
                return A, None
            if not st.landed and not force:
                return D, "Disarming denied: not landed"
            self._disarm(st, "external command")
            return A, None
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            # param7: altitude AMSL, NaN = MIS_TAKEOFF_ALT (other params: yaw, lat, lon, not followed);
            # how high is the plant's business, as for setpoints: only a non-finite altitude is malformed
            alt_amsl = p[6]
            if math.isnan(alt_amsl):
                alt = self.params.get("MIS_TAKEOFF_ALT")
            elif not math.isfinite(alt_amsl):
                raise _BadParam(f"param7 (altitude) = {alt_amsl!r}, accepted NaN (MIS_TAKEOFF_ALT) or metres AMSL")
            else:
                home_alt = self.reference.to_global(self.local_origin_world_ned_m)[2]
                alt = alt_amsl - home_alt
                if alt <= 0.0:
                    return D, f"Takeoff denied: altitude {alt_amsl:.1f} m AMSL is not above home"
            if alt <= 0.0:
                return D, "Takeoff denied: MIS_TAKEOFF_ALT is 0"
            self._enter_takeoff(alt)
            return A, None
        if command == mavlink.MAV_CMD_NAV_LAND:
            self._enter_land()             # lands where it is: no parameter is read
            return A, None
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode_command(p)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            # param1 message id; param2 interval us: -1 off, 0 default, > 0 the interval
            msg_id = _whole(p, 0, 0, MAX_MESSAGE_ID, "message id")
            interval_us = p[1]
            if not math.isfinite(interval_us) or (interval_us < 0.0 and interval_us != -1.0):
                raise _BadParam(f"param2 (interval) = {interval_us!r}, accepted -1 (off), 0 (default) or a "
                                "positive number of microseconds")
            if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                return A, None
            if msg_id not in self._default_rates:
                return D, None
            if interval_us == -1.0:
                hz = 0.0
            elif interval_us == 0.0:
                hz = self._default_rates[msg_id]
            else:
                hz = 1e6 / interval_us
            self._set_stream_rate(msg_id, hz)
            return A, None
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _whole(p, 0, 0, MAX_MESSAGE_ID, "message id")
            if msg_id in self._default_rates or msg_id in _ON_REQUEST_ONLY:
                after.append(msg_id)
                return A, None
            return D, None
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            after.append(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return A, None
        if command == mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            after.append(MAVLINK_MSG_ID_PROTOCOL_VERSION)
            return A, None
        if command == mavlink.MAV_CMD_GET_HOME_POSITION:
            after.append(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            return A, None
        if command == mavlink.MAV_CMD_INJECT_FAILURE:
            return self._inject_failure_command(p)
        return U, None

    def _inject_failure_command(self, p: tuple[float, ...]) -> tuple[int, str | None]:
        """MAV_CMD_INJECT_FAILURE: param1 unit, param2 type, param3 instance (0 = all), as PX4's failure
        injector; only with SYS_FAILURE_EN = 1."""
        A, D, U = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
        if int(self.params.get("SYS_FAILURE_EN")) != 1:
            return D, "Failure injection disabled (SYS_FAILURE_EN)"
        unit = _whole(p, 0, 0, 255, "failure unit")
        ftype = _whole(p, 1, 0, 255, "failure type")
        instance = _whole(p, 2, 0, 255, "instance")
        if ftype not in (mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF):
            return U, None
        off = ftype == mavlink.FAILURE_TYPE_OFF
        if unit == mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            self._silence_next = off       # after this command's ACK
            return A, None
        if unit == mavlink.FAILURE_UNIT_SYSTEM_BATTERY:
            if instance != 0:              # PX4's battery simulator: instance 0 only
                return U, None
            self.battery.forced_empty = off
            return A, f"Failure injected: battery {'empty' if off else 'ok'}"
        sensor = _SENSOR_BY_UNIT.get(unit)
        if sensor is None:
            return U, None
        self.inject_failure(sensor, failed=off)
        return A, f"Failure injected: {sensor.name.lower()} {'off' if off else 'ok'}"

    def _set_mode_command(self, p: tuple[float, ...]) -> tuple[int, str | None]:
        """DO_SET_MODE: param1 base mode (MAV_MODE_FLAG bits), param2 PX4 main mode, param3 sub mode,
        each a whole number 0..255 (PX4 casts them to uint8)."""
        A, D, T = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        base = _whole(p, 0, 0, 255, "base mode")
        main = _whole(p, 1, 0, 255, "main mode")
        sub = _whole(p, 2, 0, 255, "sub mode")
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return D, "Mode change denied: only PX4 custom modes are supported"
        mode = FlightMode.from_main_sub(main, sub)
        if mode is None:
            return D, f"Mode change denied: unknown mode main {main} sub {sub}"
        if mode is self.mode:
            return A, None
        if mode is FlightMode.AUTO_LOITER:
            self._enter_hold()
            return A, None
        if mode is FlightMode.AUTO_LAND:
            self._enter_land()
            return A, None
        if mode is FlightMode.AUTO_TAKEOFF:
            self._enter_takeoff(self.params.get("MIS_TAKEOFF_ALT"))
            return A, None
        if mode is FlightMode.OFFBOARD:
            if not self.offboard_available():
                return T, "Switching to Offboard is currently not available"
            self._enter_offboard()
            return A, None
        return T, f"Switching to {mode.name} is currently not available"

    def _on_set_position_target_local_ned(self, msg: Any) -> None:
        """An offboard setpoint. One whose used fields (by type_mask) are not all finite is refused: it
        is not applied and does not refresh COM_OF_LOSS_T (PX4 reads NaN in some position fields as
        'not controlled'; a setpoint that controls nothing finite is taken here as no proof of life)."""
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        mask = msg.type_mask
        bad = [name for bit, name in _SETPOINT_FIELDS if not mask & (1 << bit) and not math.isfinite(getattr(msg, name))]
        if bad:
            self._refused(BadInput.SETPOINT, f"type_mask {mask:#06x}, not finite: {', '.join(bad)}")
            return
        sp = self._setpoint_from(msg)
        if sp is None:
            self.counters.rx_ignored += 1
            return
        self.counters.setpoints += 1
        self._offboard.setpoint = sp
        self._offboard.last_rx_s = self.time_s
        self._offboard.last_rx_wall_s = self._wall_s
        self._note_setpoint_source(msg.get_srcSystem(), msg.get_srcComponent())
        if self.mode is FlightMode.OFFBOARD:
            self.vehicle.set_setpoint(sp)
            st = self.vehicle.state()
            if st.armed and st.guidance is not Guidance.OFFBOARD:
                self.vehicle.set_guidance(Guidance.OFFBOARD)

    def _note_setpoint_source(self, src_sys: int, src_comp: int) -> None:
        key = (int(src_sys), int(src_comp))
        entry = self.setpoint_sources.pop(key, None) or {"count": 0, "last_time_s": 0.0}
        entry["count"] += 1
        entry["last_time_s"] = self.vehicle.time_s - self._t0_s
        self.setpoint_sources[key] = entry       # re-inserted: the dict's order is least recently heard first
        while len(self.setpoint_sources) > MAX_SETPOINT_SOURCES:
            del self.setpoint_sources[next(iter(self.setpoint_sources))]

    def _setpoint_from(self, msg: Any) -> Setpoint | None:
        """SET_POSITION_TARGET_LOCAL_NED -> a plant-frame Setpoint, as PX4's mavlink receiver reads it."""
        mask = msg.type_mask
        frame = msg.coordinate_frame
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
                         mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            return None
        use_pos = (mask & _POS_BITS) != _POS_BITS
        use_vel = (mask & _VEL_BITS) != _VEL_BITS
        yaw = None if mask & _IGN_YAW else msg.yaw
        yaw_rate = None if mask & _IGN_YAW_RATE else msg.yaw_rate
        if not (use_pos or use_vel or yaw is not None or yaw_rate is not None):
            return None
        st = self.vehicle.state()
        body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
        offset = frame in (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
        cy, sy = math.cos(st.yaw_rad), math.sin(st.yaw_rad)

        def rotate(v: tuple[float, float, float]) -> tuple[float, float, float]:
            return (cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], v[2]) if body else v

        pos = vel = None
        if use_pos:
            p = rotate((msg.x, msg.y, msg.z))
            if offset or body:
                base = st.pos_ned_m
            else:
                base = self._origin_plant_ned_m
            cur = st.pos_ned_m
            # axes the mask ignores keep the current position
            pos = tuple(
                (cur[i] if mask & (1 << i) else base[i] + p[i]) for i in range(3)
            )
        if use_vel:
            v = rotate((msg.vx, msg.vy, msg.vz))
            vel = tuple(0.0 if mask & (1 << (3 + i)) else v[i] for i in range(3))
        if yaw is not None and body:
            yaw = st.yaw_rad + yaw
        if not use_pos and not use_vel:
            # yaw only: hold where we are
            pos = st.pos_ned_m
        return Setpoint(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)

    def _on_param_request_list(self, msg: Any) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        for name in self.params.names:
            self._send_param(name)

    def _on_param_request_read(self, msg: Any) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
        else:
            name = _param_name(msg.param_id)
        if name is None or name not in self.params:
            self.counters.rx_ignored += 1
            self.bad_input.report(BadInput.UNKNOWN_PARAM, self._wall_s,
                                  f"PARAM_REQUEST_READ {_param_name(msg.param_id)!r} index {msg.param_index}")
            return
        self._send_param(name)

    def _on_param_set(self, msg: Any) -> None:
        """PARAM_SET: stored only when in range, finite, of the parameter's MAV_PARAM_TYPE (and accepted
        by the vehicle); the PARAM_VALUE answer always carries the value now held, so a refusal is echoed
        with the old value (how PX4 and QGroundControl see one). Never clamped."""
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        name = _param_name(msg.param_id)
        if name not in self.params:
            self.counters.rx_ignored += 1
            if self.bad_input.report(BadInput.UNKNOWN_PARAM, self._wall_s, f"PARAM_SET {name!r}"):
                self._statustext(mavlink.MAV_SEVERITY_WARNING, f"unknown param: {name}")
            return
        refusal = None
        if name == "MAV_SYS_ID":
            refusal = "parameter MAV_SYS_ID is read only here"
        else:
            try:
                self.set_param(name, self.params.from_wire(name, msg.param_value, msg.param_type))
            except EtasmcError as exc:
                refusal = str(exc)
        self._send_param(name)
        if refusal is not None:
            self._refused(BadInput.PARAM_VALUE, refusal, f"Param {name} refused: {refusal}")

    def _on_set_mode(self, msg: Any) -> None:
        """The deprecated SET_MODE message: PX4 turns it into DO_SET_MODE (and ACKs that command)."""
        if not self._for_me(msg.target_system):
            self.counters.rx_foreign += 1
            return
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        self._command(mavlink.MAV_CMD_DO_SET_MODE, (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0),
                      msg.get_srcSystem(), msg.get_srcComponent())

    def _on_ping(self, msg: Any) -> None:
        """A ping request (targets 0/0) is returned to its sender, as PX4 does; replies are ignored."""
        if msg.target_system == 0 and msg.target_component == 0:
            self._queue(self._tx.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.time_s * 1e9)
            self._queue(self._tx.timesync_encode(now_ns, msg.ts1))

    def _on_file_transfer_protocol(self, msg: Any) -> None:
        """MAVLink FTP: every request addressed to us gets a NAK at once (see `shim.ftp`)."""
        if not self._for_me(msg.target_system, msg.target_component):
            self.counters.rx_foreign += 1
            return
        reply = ftp.nak_for(msg.payload)
        if reply is None:             # an ACK/NAK is nobody's request here
            self.counters.rx_ignored += 1
            return
        self._queue(self._tx.file_transfer_protocol_encode(msg.target_network, msg.get_srcSystem(),
                                                           msg.get_srcComponent(), reply))

    # ---------------------------------------------------------------- mission protocol
    # Missions (and fences and rally points) are not modelled: this vehicle holds none and accepts none.
    # What a ground station asks at connection is answered as PX4 answers it with an empty plan, so
    # that QGroundControl and MAVProxy connect without errors or time-outs; an upload is refused.
    def _mission_for_me(self, msg: Any) -> bool:
        if msg.target_system == self.sysid and msg.target_component in _MISSION_COMPONENTS:
            return True
        self.counters.rx_foreign += 1
        return False

    def _mission_ack(self, msg: Any, result: int) -> None:
        self._queue(self._tx.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                msg.mission_type))

    def _on_mission_request_list(self, msg: Any) -> None:
        """MISSION_REQUEST_LIST -> MISSION_COUNT 0 of the same mission type, to the sender."""
        if not self._mission_for_me(msg):
            return
        if msg.mission_type in _MISSION_TYPES:
            self._queue(self._tx.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                      msg.mission_type))
        else:
            self._mission_ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)

    def _on_mission_clear_all(self, msg: Any) -> None:
        """MISSION_CLEAR_ALL -> MISSION_ACK accepted (there is nothing to clear)."""
        if not self._mission_for_me(msg):
            return
        ok = msg.mission_type in _MISSION_TYPES or msg.mission_type == mavlink.MAV_MISSION_TYPE_ALL
        self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_UNSUPPORTED)

    def _on_mission_count(self, msg: Any) -> None:
        """An upload (MISSION_COUNT to us) -> MISSION_ACK MAV_MISSION_UNSUPPORTED; an empty one (count 0,
        which is how a ground station clears a plan by uploading it) is accepted, as PX4 does."""
        if not self._mission_for_me(msg):
            return
        empty = msg.count == 0 and msg.mission_type in _MISSION_TYPES
        self._mission_ack(msg, mavlink.MAV_MISSION_ACCEPTED if empty else mavlink.MAV_MISSION_UNSUPPORTED)

    def _on_mission_request(self, msg: Any) -> None:
        """MISSION_REQUEST(_INT) for an item of an empty plan: there is no such sequence number."""
        if self._mission_for_me(msg):
            self._mission_ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)

    def _on_mission_item(self, msg: Any) -> None:
        """MISSION_ITEM(_INT) outside an upload (none is ever accepted)."""
        if self._mission_for_me(msg):
            self._mission_ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)

    def _on_mission_ack(self, msg: Any) -> None:
        """The ground station's end of a (empty) download: nothing to do."""

    # ================================================================== telemetry
    def _set_stream_rate(self, msg_id: int, hz: float) -> None:
        hz = min(max(hz, 0.0), MAX_STREAM_RATE_HZ)
        interval = 1.0 / hz if hz > 0.0 else 0.0
        old = self._streams.get(msg_id)
        self._streams[msg_id] = _Stream(interval, old.next_s if old else 0.0)

    def _telemetry(self, st: VehicleState, now: float, wall_s: float) -> None:
        if now >= self._hb_next_s or wall_s - self._hb_last_wall_s >= HEARTBEAT_MAX_WALL_GAP_S:
            self._queue_heartbeat(st)
            self._hb_last_wall_s = wall_s
            self._hb_next_s = now + 1.0 / HEARTBEAT_RATE_HZ
        for msg_id, stream in self._streams.items():
            if stream.interval_s > 0.0 and now >= stream.next_s:
                self._send_message(msg_id, st)
                nxt = stream.next_s + stream.interval_s
                stream.next_s = nxt if nxt > now else now + stream.interval_s

    def _queue(self, msg: Any, heartbeat: bool = False) -> None:
        self._out.append((msg.pack(self._tx), heartbeat))
        self.counters.tx_messages += 1

    def _queue_heartbeat(self, st: VehicleState | None = None) -> None:
        st = st or self.vehicle.state()
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if st.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode.is_auto or self.mode is FlightMode.OFFBOARD:
            base |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
        self._queue(self._tx.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                              self.mode.custom_mode, status), heartbeat=True)

    def _statustext(self, severity: int, text: str) -> None:
        """One STATUSTEXT, or several chunks of one (MAVLink 2 `id` / `chunk_seq`) when over 50 characters."""
        chunks = statustext_chunks(text)
        text_id = 0
        if len(chunks) > 1:
            self._statustext_id = text_id = next_chunk_id(self._statustext_id)
        for data, seq in chunks:
            self._queue(self._tx.statustext_encode(severity, data, text_id, seq))

    def _send_param(self, name: str) -> None:
        spec = self.params.spec(name)
        self._queue(self._tx.param_value_encode(name.encode(), self.params.wire_value(name), spec.type.value,
                                                len(self.params), self.params.index(name)))

    def landed_state(self, st: VehicleState | None = None) -> LandedState:
        st = st or self._state
        if st.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.AUTO_LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def local_position_ned_m(self, st: VehicleState | None = None) -> tuple[float, float, float]:
        st = st or self._state
        return tuple(p - o for p, o in zip(st.pos_ned_m, self._origin_plant_ned_m))

    def _send_message(self, msg_id: int, st: VehicleState) -> None:
        tx = self._tx
        boot_ms = int((st.time_s - self._t0_s) * 1000.0) & 0xFFFFFFFF
        usec = int((st.time_s - self._t0_s) * 1e6)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._queue_heartbeat(st)
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            present = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                       | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
                       | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
            health = present
            for s in self._failed:
                health &= ~s.status_bit
            if self.battery.warning:
                health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            if self._failed or self.battery.warning:
                health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
            bat = self.battery
            self._queue(tx.sys_status_encode(present, present, health, 200, int(round(bat.voltage_v * 1000.0)), -1,
                                             int(round(bat.remaining_fraction * 100.0)), 0, 0, 0, 0, 0, 0))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            # as PX4 SITL: no current sensor (-1), no temperature (INT16_MAX), one voltage per cell
            bat = self.battery
            cells = [int(round(bat.cell_voltage_v * 1000.0))] * bat.pack.cells
            voltages = cells + [0xFFFF] * (10 - len(cells))
            self._queue(tx.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 0x7FFF, voltages, -1, -1, -1,
                int(round(bat.remaining_fraction * 100.0)), 0, bat.charge_state.value))
            return
        if msg_id == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            self._queue(protocol_version_message())
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            self._queue(tx.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state(st).value))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            r = st.rates_frd_rad_s
            self._queue(tx.attitude_encode(boot_ms, st.roll_rad, st.pitch_rad, st.yaw_rad, r[0], r[1], r[2]))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q, r = st.quat_wxyz, st.rates_frd_rad_s
            self._queue(tx.attitude_quaternion_encode(boot_ms, q[0], q[1], q[2], q[3], r[0], r[1], r[2]))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p, v = self.local_position_ned_m(st), st.vel_ned_m_s
            self._queue(tx.local_position_ned_encode(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2]))
            return
        lat, lon, alt = self._global(st)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            # no airspeed sensor: airspeed = groundspeed; heading deg; throttle %; altitude AMSL; climb up
            v = st.vel_ned_m_s
            speed = math.hypot(v[0], v[1])
            heading = int(round(math.degrees(st.yaw_rad))) % 360
            throttle = int(round(100.0 * self._throttle_fraction(st)))
            self._queue(tx.vfr_hud_encode(speed, speed, heading, throttle, alt, -v[2]))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            v = st.vel_ned_m_s
            hdg = int(round(math.degrees(st.yaw_rad) * 100.0)) % 36000
            self._queue(tx.global_position_int_encode(
                boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                int(round(self._height_m(st) * 1000.0)), _i16(v[0] * 100.0), _i16(v[1] * 100.0),
                _i16(v[2] * 100.0), hdg))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            v = st.vel_ned_m_s
            gps_ok = Sensor.GPS not in self._failed
            speed = int(min(math.hypot(v[0], v[1]) * 100.0, 65534))
            cog = int(round(math.degrees(math.atan2(v[1], v[0])) * 100.0)) % 36000
            self._queue(tx.gps_raw_int_encode(
                usec, mavlink.GPS_FIX_TYPE_3D_FIX if gps_ok else mavlink.GPS_FIX_TYPE_NO_FIX,
                int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                70 if gps_ok else 9999, 100 if gps_ok else 9999, speed, cog, 12 if gps_ok else 0))
            return
        home_lat, home_lon, home_alt = self.reference.to_global(self.local_origin_world_ned_m)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self._queue(tx.home_position_encode(
                int(round(home_lat * 1e7)), int(round(home_lon * 1e7)), int(round(home_alt * 1000.0)),
                0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, usec))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            self._queue(tx.gps_global_origin_encode(
                int(round(home_lat * 1e7)), int(round(home_lon * 1e7)), int(round(home_alt * 1000.0)), usec))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_ALTITUDE:
            h = self._height_m(st)
            self._queue(tx.altitude_encode(usec, alt, alt, -self.local_position_ned_m(st)[2], h, math.nan, h))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            # as PX4: pose in the local NED frame, velocity in the body FRD frame
            p, q, v, r = self.local_position_ned_m(st), st.quat_wxyz, st.vel_ned_m_s, st.rates_frd_rad_s
            vb = _ned_to_body(q, v)
            nan21 = [math.nan] * 21
            self._queue(tx.odometry_encode(usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                           p[0], p[1], p[2], q, vb[0], vb[1], vb[2], r[0], r[1], r[2],
                                           nan21, nan21, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            # the vehicle's clock as UNIX time (it runs at the speed factor, as PX4 SITL's does)
            unix_us = self._epoch_us + usec
            self._queue(tx.system_time_encode(unix_us, boot_ms))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
            major, minor, patch = PX4_VERSION
            sw = (major << 24) | (minor << 16) | (patch << 8) | 255
            self._queue(tx.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                    0x5349544C00 + self.sysid))
            return

    def _throttle_fraction(self, st: VehicleState) -> float:
        """Collective thrust, 0..1 of the maximum: the plant's when it exposes one (the JSBSim vehicle's
        `thrust_total_n()` over its `frame.max_thrust_n`), else PX4's default hover thrust in the air
        (MPC_THR_HOVER 0.5) and 0 on the ground."""
        if not st.armed:
            return 0.0
        thrust = getattr(self.vehicle, "thrust_total_n", None)
        t_max = getattr(getattr(self.vehicle, "frame", None), "max_thrust_n", None)
        if callable(thrust) and isinstance(t_max, (int, float)) and t_max > 0.0:
            try:
                fraction = float(thrust()) / float(t_max)
            except (EtasmcError, AttributeError, TypeError, ValueError, ZeroDivisionError):   # a closed plant
                fraction = math.nan
            if math.isfinite(fraction):
                return min(max(fraction, 0.0), 1.0)
        return 0.0 if st.landed else HOVER_THRUST_FRACTION

    def _global(self, st: VehicleState) -> tuple[float, float, float]:
        world = tuple(p + w for p, w in zip(st.pos_ned_m, self._world_offset))
        return self.reference.to_global(world)


def _vehicle_param_spec(name: str, value: float) -> ParamSpec:
    """A PARAM-protocol spec for one of the vehicle's parameters: type and limits from the plant's
    table when it has this name, else a REAL32 without limits. The vehicle's current value is the
    default; one outside the documented range is a ConfigError (never clamped to another value)."""
    try:
        from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
    except ImportError:
        PLANT_PARAMS = {}
    spec = PLANT_PARAMS.get(name)
    v = float(value)
    if spec is None:
        if not math.isfinite(v):
            raise ConfigError(f"vehicle parameter {name} = {v!r}; accepted a finite number")
        return ParamSpec(name, ParamType.REAL32, v)
    ptype = ParamType.INT32 if getattr(spec, "is_int", False) else ParamType.REAL32
    lo, hi = float(getattr(spec, "min", -math.inf)), float(getattr(spec, "max", math.inf))
    if not (math.isfinite(v) and lo <= v <= hi) or (ptype is ParamType.INT32 and v != math.floor(v)):
        raise ConfigError(f"vehicle parameter {name} = {v!r} is outside its documented range; accepted "
                          f"{'a whole number' if ptype is ParamType.INT32 else 'a number'} in [{lo:g}, {hi:g}] "
                          "(etasmc_sitl.plant.params)")
    return ParamSpec(name, ptype, v, lo, hi, getattr(spec, "description", ""))


def _ned_to_body(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Rotate a NED vector into the body frame of attitude quaternion q (w, x, y, z; body -> NED)."""
    w, x, y, z = q
    # R^T v with R the body->NED rotation matrix of q
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return (r00 * v[0] + r10 * v[1] + r20 * v[2], r01 * v[0] + r11 * v[1] + r21 * v[2],
            r02 * v[0] + r12 * v[1] + r22 * v[2])


def _i16(x: float) -> int:
    return int(max(-32767, min(32767, round(x))))


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: Px4Shim._on_command_long,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: Px4Shim._on_command_int,
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: Px4Shim._on_set_position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: Px4Shim._on_param_request_list,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: Px4Shim._on_param_request_read,
    mavlink.MAVLINK_MSG_ID_PARAM_SET: Px4Shim._on_param_set,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: Px4Shim._on_timesync,
    mavlink.MAVLINK_MSG_ID_SET_MODE: Px4Shim._on_set_mode,
    mavlink.MAVLINK_MSG_ID_PING: Px4Shim._on_ping,
    mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: Px4Shim._on_file_transfer_protocol,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: Px4Shim._on_mission_request_list,
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: Px4Shim._on_mission_clear_all,
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT: Px4Shim._on_mission_count,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: Px4Shim._on_mission_request,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: Px4Shim._on_mission_request,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM: Px4Shim._on_mission_item,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: Px4Shim._on_mission_item,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK: Px4Shim._on_mission_ack,
}
