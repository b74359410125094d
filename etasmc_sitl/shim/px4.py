"""PX4's behaviour over MAVLink 2 for one simulated vehicle, with no sockets and no clock of its own.

`Px4Shim` assembles PX4's collaborators around a `Vehicle` (plant + inner loops) and a MAVLink byte
stream, as PX4 itself is split:

    commander     etasmc_sitl.shim.commander   modes, arming and its checks, failsafes (no MAVLink; its parts
                                               commander_checks, _failsafes, _setpoints, _replies)
    receiver      etasmc_sitl.shim.receiver    datagrams -> messages -> MESSAGE_HANDLERS
    commands      etasmc_sitl.shim.commands    COMMAND_HANDLERS, one COMMAND_ACK per command
    offboard      etasmc_sitl.shim.offboard    SET_POSITION_TARGET_LOCAL_NED -> Setpoint
    parameters    etasmc_sitl.shim.param_server  the PARAM protocol over one ParamSpec table (shim.params)
    navigator     etasmc_sitl.shim.navigator   Mission, Return, go-to, orbit (no MAVLink; its parts
                                               navigator_travel, _mission, _rtl)
    plans         etasmc_sitl.shim.plan        the mission, geofence and rally plans; shim.missions their protocol
    geofence      etasmc_sitl.shim.geofence    the fence's geometry (GF_ACTION is the commander's)
    sticks        etasmc_sitl.shim.manual_control  MANUAL_CONTROL, the manual modes' setpoints
    ftp           etasmc_sitl.shim.ftp         MAVLink FTP's session and opcodes; ftp_payload its wire format,
                                               ftp_files the logs, @PARAM/param.pck, component metadata
    logger        etasmc_sitl.shim.flight_log  a ULog per flight (arming to disarming), PX4's topics
    log protocol  etasmc_sitl.shim.log_handler LOG_REQUEST_LIST / _DATA / _END, LOG_ERASE over those files
    streams       etasmc_sitl.shim.encoders    ENCODERS, one per stream; shim.streams their schedule
    frames        etasmc_sitl.shim.px4_frames  plant, local, world and global positions, home (a part of Px4Shim)

Each collaborator's MAVLink code sees the shim through `etasmc_sitl.shim.context.ShimContext` only.

and drives them:

    shim.receive(datagram, wall_s)   bytes in: parsed, handled at once (commands, params, setpoints)
    shim.step(duration_s, wall_s)    advance the vehicle, then `update`: one state snapshot, the
                                     commander's tick (mode logic, failsafes, auto-disarm), due telemetry
    shim.drain()                     bytes out: [(message bytes, is_heartbeat), ...]

All of PX4's timeouts (COM_OF_LOSS_T, COM_DISARM_LAND, COM_DISARM_PRFLT) and stream rates are on the
vehicle clock (`vehicle.time_s`), as PX4 does under PX4_SIM_SPEED_FACTOR; heartbeats are sent at
least once per wall-clock second (`wall_s`) whatever the speed factor, so a ground station never
drops the link. Malformed bytes and unknown messages are counted in `counters` and otherwise ignored.

Hostile input is refused as PX4 refuses it, never by a traceback: a command with a malformed
parameter gets MAV_RESULT_DENIED (an unknown command MAV_RESULT_UNSUPPORTED), a PARAM_SET out of range
is echoed with the old value, an offboard setpoint with a non-finite used field is dropped and does
not count as a live stream. Each kind of bad input is logged once, then at most once per 10 s of wall
time (`badinput.BadInputLog`); every table that input can grow is bounded.

Frames (`etasmc_sitl.shim.px4_frames`): the plant works in its own NED frame; the vehicle's local frame
(LOCAL_POSITION_NED, offboard setpoints) has its origin where the vehicle was created, as PX4's EKF
origin is where it booted; `world_offset_ned_m` takes plant coordinates to the world frame whose origin
is `reference` (lat, lon, alt), used for GLOBAL_POSITION_INT and HOME_POSITION (PX4's projection,
`etasmc_sitl.geodesy`).

Without GNSS (EKF2_GPS_CTRL bit 0 clear; `params=` sets it before the first message, like a PX4
airframe file) the vehicle is in external-vision mode (`etasmc_sitl.shim.vision`): its local frame is
the frame of the poses it receives (VISION_POSITION_ESTIMATE / ODOMETRY, the mocap room's), its local
position EKF2's estimate from them, invalid before the first and EKF2_NOAID_TOUT after the last; it
sends no GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION or GPS_GLOBAL_ORIGIN (no global position, no
global home), and the commander refuses what PX4 refuses without them (`commander_checks.MODE_NEEDS`).
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError, EtasmcError
from etasmc_sitl.plant.interface import Vehicle, VehicleState
from etasmc_sitl.plant.params import ParamType
from etasmc_sitl.shim.badinput import BadInput, BadInputLog, BoundedCounts
from etasmc_sitl.shim.battery import SimulatedBattery
from etasmc_sitl.shim.commander import Commander, Notice, Sensor, Severity, StateReport
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.shim.modes import FlightMode, LandedState
from etasmc_sitl.shim.encoders import ENCODERS, heartbeat
from etasmc_sitl.shim.flight_log import FlightLogger
from etasmc_sitl.shim.ftp import FtpServer
from etasmc_sitl.shim.geofence import Geofence
from etasmc_sitl.shim.log_handler import LogServer
from etasmc_sitl.shim.manual_control import ManualInput
from etasmc_sitl.shim.missions import MissionManager
from etasmc_sitl.shim.navigator import Navigator
from etasmc_sitl.shim.plan import MissionType, Plans
from etasmc_sitl.shim.param_server import ParamServer
from etasmc_sitl.shim.params import ParamTable
from etasmc_sitl.shim.px4_frames import Frames
from etasmc_sitl.shim.receiver import MESSAGE_HANDLERS, MavlinkReceiver
from etasmc_sitl.shim.statustext import next_chunk_id, statustext_chunks
from etasmc_sitl.shim.streams import DEFAULT_STREAM_RATES_HZ, StreamScheduler
from etasmc_sitl.shim.vision import VISION_HANDLERS, VisionAiding

_log = logging.getLogger(__name__)

COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
MAX_IGNORED_TYPES = 32                   # distinct names in `ignored_types`, then "other"
MAX_SETPOINT_SOURCES = 16                # (sysid, compid) pairs in `setpoint_sources`, oldest dropped
COMMAND_LOG_LEN = 256
_SEVERITY = {Severity.CRITICAL: mavlink.MAV_SEVERITY_CRITICAL, Severity.WARNING: mavlink.MAV_SEVERITY_WARNING,
             Severity.INFO: mavlink.MAV_SEVERITY_INFO}
_BATTERY_PARAMS = ("BAT1_N_CELLS", "BAT1_V_CHARGED", "BAT1_V_EMPTY")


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
    vision_samples: int = 0    # external-vision samples fused (VISION_POSITION_ESTIMATE, ODOMETRY)
    tx_messages: int = 0
    commander_errors: int = 0  # plant refused an action the commander took (logged)
    handler_errors: int = 0    # internal errors while handling a message (a bug; logged, rate-limited)


class Px4Shim(Frames):
    """One vehicle's PX4: the commander, the MAVLink receiver, the parameter server and the streams."""

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        sysid: int,
        reference: GeoReference = GeoReference(),
        world_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        params: Mapping[str, float] | None = None,
        stream_rates_hz: dict[int, float] | None = None,
        epoch_s: float = 1_767_225_600.0,
        log_dir: str | os.PathLike[str] | None = None,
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
        # {"time_s": vehicle time since boot, "wall_s": the arrival's wall clock (the simulator's), "command",
        # "src_system", "src_component", "result"}
        self.command_log: collections.deque[dict[str, Any]] = collections.deque(maxlen=COMMAND_LOG_LEN)
        # accepted offboard setpoints by (src_system, src_component): {"count", "last_time_s", "last_wall_s"}; at most
        # MAX_SETPOINT_SOURCES sources, the one heard from longest ago dropped first
        self.setpoint_sources: dict[tuple[int, int], dict[str, Any]] = {}
        self.battery = SimulatedBattery()
        self.wall_s = 0.0
        self._statustext_id = 0
        self._tx = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPONENT_ID)
        self._receiver = MavlinkReceiver(self.sysid, COMPONENT_ID)
        self._out: list[tuple[bytes, bool]] = []
        # PX4's "mavlink_signal" failure: the vehicle keeps flying but sends nothing (a dead radio)
        self._silent = False
        self._silence_next: bool | None = None
        # PX4's logger (a ULog per flight into `log_dir`; None: no logging) and the log protocol over it
        self.flight_log: FlightLogger | None = None
        self.log_server = LogServer()
        self.ftp = FtpServer()
        self.plans = Plans()
        self.mission_manager = MissionManager()
        self._fence: Geofence | None = None
        self._fence_version = -1
        self._home_plant_ned_m: tuple[float, float, float] | None = None     # moved by DO_SET_HOME

        # initial parameter values (a PX4 airframe file), applied before the first message; an unknown
        # name or a value out of range is a ConfigError naming it and what is accepted
        self._param_server = ParamServer(vehicle, self.sysid)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ConfigError(f"unknown parameter {name!r}; known: {', '.join(self.params.names)}")
            self.set_param(name, value)

        st0 = vehicle.state()
        self._boot_origin_plant_ned_m = st0.pos_ned_m          # local (0,0,0) in plant coordinates (GNSS)
        self.vision = VisionAiding(self.params.get, st0)
        self._world_offset = tuple(float(v) for v in world_offset_ned_m)
        self._t0_s = st0.time_s
        self.epoch_us = int(epoch_s * 1e6)
        self.navigator = Navigator(self.plans, self, self.params.get)
        self.commander = Commander(vehicle, st0, param=self.params.get, battery=self.battery,
                                   home_down_m=st0.pos_ned_m[2], boot_s=st0.time_s, nav=self.vision,
                                   navigator=self.navigator, manual=ManualInput(), geofence=self._geofence_breach)
        self.streams = StreamScheduler({**DEFAULT_STREAM_RATES_HZ, **(stream_rates_hz or {})})
        self.flight_log = FlightLogger(log_dir) if log_dir is not None else None

    # ================================================================== public API
    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.state.armed

    @property
    def time_s(self) -> float:
        return self.vehicle.time_s

    @property
    def params(self) -> ParamTable:
        """Every parameter served, with its current value."""
        return self._param_server.table

    @property
    def offboard_losses(self) -> collections.deque[dict[str, float]]:
        """Every offboard-loss failsafe: vehicle time since boot, time since the last setpoint (vehicle, wall)."""
        return self.commander.offboard_losses

    @property
    def vision_mode(self) -> bool:
        """External-vision mode: GNSS position not fused (EKF2_GPS_CTRL bit 0 clear)."""
        return self.vision.active

    def set_param(self, name: str, value: float) -> float:
        """Set a parameter (the vehicle's own ones are written through); returns the stored value.

        Never clamps: a value out of range, not finite or not whole for an INT32 raises ConfigError
        (with the name, the value and the accepted range), one the vehicle refuses raises the vehicle's
        EtasmcError; either way the parameter keeps its old value."""
        pack = None
        if name in _BATTERY_PARAMS:        # the simulated pack follows (checked before anything is stored)
            v = self.params.check(name, value)
            cells, full, empty = (v if n == name else self.params.get(n) for n in _BATTERY_PARAMS)
            pack = dataclasses.replace(self.battery.pack, cells=int(cells), charged_cell_v=full, empty_cell_v=empty)
        stored = self._param_server.set(name, value)
        if pack is not None:
            self.battery.pack = pack
        if self.flight_log is not None:
            self.flight_log.param_changed(name, stored, self.params.spec(name).type is ParamType.INT32)
        return stored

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
        self.commander.inject_failure(sensor, failed=failed)

    def preflight_failures(self) -> list[str]:
        """Reasons arming would be denied now (empty when armable), as PX4 words them."""
        return self.commander.preflight_failures()

    def offboard_available(self) -> bool:
        """PX4's 'offboard control signal': a setpoint arrived within COM_OF_LOSS_T (vehicle time)."""
        return self.commander.offboard_available()

    def landed_state(self, st: VehicleState | None = None) -> LandedState:
        return self.commander.landed_state(st)

    def time_since_boot_s(self, st: VehicleState | None = None) -> float:
        """The vehicle clock as MAVLink reports it (time_boot_ms, ODOMETRY's time_usec)."""
        return (st or self.commander.state).time_s - self._t0_s

    def receive(self, datagram: bytes, wall_s: float = 0.0) -> None:
        """Parse one UDP datagram and handle every message in it."""
        c = self.counters
        c.rx_datagrams += 1
        c.rx_bytes += len(datagram)
        self.wall_s = wall_s
        for msg in self._receiver.messages(self, datagram, wall_s):
            c.rx_messages += 1
            handler = MESSAGE_HANDLERS.get(msg.get_msgId())
            if handler is None and self.vision.active:
                handler = VISION_HANDLERS.get(msg.get_msgId())
            if handler is None:
                self.ignore(msg)
                continue
            try:
                handler(self, msg)
            except Exception as exc:   # never let one message take the vehicle down; a counter, no traceback
                c.handler_errors += 1
                self.bad_input.report(BadInput.HANDLER_ERROR, wall_s, f"{msg.get_type()}: {exc!r}"[:200])
            self.flush_commander()

    def step(self, duration_s: float, wall_s: float) -> None:
        """Advance the vehicle by `duration_s` of vehicle time, then run `update`."""
        if duration_s > 0.0:
            self.vehicle.advance(duration_s)
        self.update(wall_s)

    def update(self, wall_s: float) -> None:
        """Commander tick at the vehicle's current time (one state snapshot), then due telemetry."""
        self.wall_s = wall_s
        commander = self.commander
        st = self.vehicle.state()
        commander.observe(st)
        self.vision.observe(st)
        now = st.time_s
        self.battery.update(now, st.armed, self.params.get("SIM_BAT_DRAIN"), self.params.get("SIM_BAT_MIN_PCT"))
        try:
            commander.update(wall_s)
        except EtasmcError as exc:      # a plant refusing a failsafe action must not stop the vehicle's link
            self.counters.commander_errors += 1
            _log.warning("sysid %d: commander action failed: %s", self.sysid, exc)
        self.flush_commander()
        st = commander.state            # the snapshot, or the state after what the commander did
        if self.streams.heartbeat_due(now, wall_s):
            self.queue(heartbeat(commander.mode, st), heartbeat=True)
        for msg_id in self.streams.due(now):
            msg = ENCODERS[msg_id](self, st)
            if msg is not None:          # None: PX4 would not send it now (no global position, ...)
                self.queue(msg)
        if self.flight_log is not None:
            self.flight_log.update(self, st)
        self.log_server.pump(self)
        self.mission_manager.pump(self)
        self.ftp.pump(self)

    def close(self) -> None:
        """End the flight log being written (a vehicle stopped while armed), the log transfer and FTP."""
        if self.flight_log is not None:
            self.flight_log.close()
        self.log_server.end()
        self.ftp.close()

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

    # ================================================================== for the handlers and encoders
    def ignore(self, msg: Any) -> None:
        """A well-formed message this vehicle does not handle (now): counted by type."""
        self.counters.rx_ignored += 1
        self.ignored_types.add(msg.get_type())

    def addressed_to_me(self, target_system: int, target_component: int | None = None) -> bool:
        """Whether a message is for this vehicle (or broadcast); one for another is counted in rx_foreign."""
        mine = target_system in (0, self.sysid) and (target_component is None
                                                     or target_component in (0, COMPONENT_ID))
        if not mine:
            self.counters.rx_foreign += 1
        return mine

    def queue(self, msg: Any, heartbeat: bool = False) -> None:
        """Pack one message for sending at the next drain."""
        self._out.append((msg.pack(self._tx), heartbeat))
        self.counters.tx_messages += 1

    def send_message(self, msg_id: int) -> None:
        """One message now, from the latest state (REQUEST_MESSAGE's answers)."""
        st = self.commander.state
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.queue(heartbeat(self.commander.mode, st), heartbeat=True)
        else:
            msg = ENCODERS[msg_id](self, st)
            if msg is not None:
                self.queue(msg)

    def statustext(self, severity: int, text: str) -> None:
        """One STATUSTEXT, or several chunks of one (MAVLink 2 `id` / `chunk_seq`) when over 50 characters."""
        chunks = statustext_chunks(text)
        text_id = 0
        if len(chunks) > 1:
            self._statustext_id = text_id = next_chunk_id(self._statustext_id)
        for data, seq in chunks:
            self.queue(self._tx.statustext_encode(severity, data, text_id, seq))
        if self.flight_log is not None:
            self.flight_log.text(self, severity, text)

    def refuse(self, kind: BadInput, detail: str, text: str | None = None,
               severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Count and (rate-limited) log one refused input; `text` goes out as STATUSTEXT with the log line."""
        self.counters.rx_refused += 1
        if self.bad_input.report(kind, self.wall_s, detail) and text:
            self.statustext(severity, text)

    def flush_commander(self) -> None:
        """What the commander said, in order: notices as STATUSTEXT, state changes as a heartbeat now."""
        for event in self.commander.drain_events():
            if isinstance(event, Notice):
                self.statustext(_SEVERITY[event.severity], event.text)
                if event.severity is not Severity.INFO:      # PX4's console shows these too
                    _log.warning("vehicle %d: %s", self.sysid, event.text)
            elif isinstance(event, StateReport):
                self.queue(heartbeat(event.mode, event.state), heartbeat=True)

    def log_command(self, command: int, src_sys: int, src_comp: int, result: int) -> None:
        self.command_log.append({"time_s": self.vehicle.time_s - self._t0_s, "wall_s": self.wall_s,
                                 "command": int(command),
                                 "src_system": int(src_sys), "src_component": int(src_comp), "result": int(result)})

    def note_setpoint_source(self, src_sys: int, src_comp: int) -> None:
        key = (int(src_sys), int(src_comp))
        entry = self.setpoint_sources.pop(key, None) or {"count": 0, "last_time_s": 0.0}
        entry["count"] += 1
        entry["last_time_s"] = self.vehicle.time_s - self._t0_s
        entry["last_wall_s"] = self.wall_s
        self.setpoint_sources[key] = entry       # re-inserted: the dict's order is least recently heard first
        while len(self.setpoint_sources) > MAX_SETPOINT_SOURCES:
            del self.setpoint_sources[next(iter(self.setpoint_sources))]

    def fail_link(self, failed: bool) -> None:
        """PX4's mavlink_signal failure: send nothing (or again) from the next drain on."""
        self._silence_next = failed

    @property
    def boot_s(self) -> float:
        """The vehicle time of boot (what time_since_boot_s counts from)."""
        return self._t0_s

    # ----------------------------------------------------------------- the geofence
    def geofence(self) -> Geofence | None:
        """The uploaded fence's geometry (rebuilt when the fence plan changes); None without one."""
        if self._fence_version != self.plans.version:
            self._fence_version = self.plans.version
            items = self.plans.items[MissionType.FENCE]
            ref = self.reference
            self._fence = Geofence(items, lambda lat, lon: ref.to_ned(lat, lon, ref.alt_amsl_m)[:2]) if items else None
        return self._fence

    def _geofence_breach(self, st: VehicleState) -> list[str]:
        """Why the vehicle in `st` breaches the geofence (GF_MAX_HOR_DIST, GF_MAX_VER_DIST too); empty: inside."""
        hor, ver = self.params.get("GF_MAX_HOR_DIST"), self.params.get("GF_MAX_VER_DIST")
        if hor <= 0.0 and ver <= 0.0 and not self.plans.items[MissionType.FENCE]:
            return []                          # no fence at all (most flights): nothing to check
        fence = self.geofence()
        if not self.has_global_position():
            return []
        world = tuple(p + w for p, w in zip(st.pos_ned_m, self._world_offset))
        home = tuple(p + w for p, w in zip(self.home_plant_ned_m(), self._world_offset))
        return (fence or Geofence((), lambda lat, lon: (0.0, 0.0))).breach_reasons(
            (world[0], world[1]), (home[0], home[1]), self.commander.height_m(st), hor, ver)

    def throttle_fraction(self, st: VehicleState) -> float:
        """Collective thrust 0..1 as the plant reports it; 0 when disarmed or not a number."""
        fraction = st.thrust_fraction
        if not st.armed or math.isnan(fraction):
            return 0.0
        return min(max(fraction, 0.0), 1.0)
