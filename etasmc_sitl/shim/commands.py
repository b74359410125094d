"""Commands (COMMAND_LONG, COMMAND_INT, and SET_MODE as PX4 turns it into DO_SET_MODE): one handler per
command in `COMMAND_HANDLERS`, and the rule that every command addressed to us gets exactly one
COMMAND_ACK, whatever happens inside.

A handler reads the seven parameters it needs, checks each as PX4 does (a malformed value of a known
command is `BadParam` -> MAV_RESULT_DENIED, with PX4's STATUSTEXT where PX4 sends one; parameters a
command does not read are not checked), asks the commander or the stream scheduler, and returns a
`CommandReply`: the MAV_RESULT, a STATUSTEXT to send with it, and messages to send after the ACK
(REQUEST_MESSAGE's answer). An unknown command is MAV_RESULT_UNSUPPORTED; a plant refusing is FAILED
with its reason; a bug is FAILED and counted, never a lost ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.commander import Outcome, Reply, Sensor
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.encoders import available_modes, available_modes_message
from etasmc_sitl.shim.messages import MAVLINK_MSG_ID_AVAILABLE_MODES, MAVLINK_MSG_ID_PROTOCOL_VERSION
from etasmc_sitl.shim.missions import set_current as set_mission_current
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.streams import MAX_MESSAGE_ID, ON_REQUEST_ONLY

FORCE_MAGIC = 21196.0            # COMPONENT_ARM_DISARM param2: skip checks / disarm in air
A, D = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
T, U = mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT = {Outcome.ACCEPTED: A, Outcome.TEMPORARILY_REJECTED: T, Outcome.DENIED: D,
              Outcome.FAILED: mavlink.MAV_RESULT_FAILED}
SENSOR_BY_FAILURE_UNIT = {
    mavlink.FAILURE_UNIT_SENSOR_GYRO: Sensor.GYRO,
    mavlink.FAILURE_UNIT_SENSOR_ACCEL: Sensor.ACCEL,
    mavlink.FAILURE_UNIT_SENSOR_MAG: Sensor.MAG,
    mavlink.FAILURE_UNIT_SENSOR_BARO: Sensor.BARO,
    mavlink.FAILURE_UNIT_SENSOR_GPS: Sensor.GPS,
}

Params = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class CommandReply:
    result: int                          # MAV_RESULT
    text: str | None = None              # STATUSTEXT after the ACK (CRITICAL unless accepted)
    then_send: tuple[int, ...] = ()      # message ids to send after the ACK
    then_queue: tuple[Any, ...] = ()     # messages (built by the handler) to send after the ACK
    texts: tuple[str, ...] = ()          # INFO STATUSTEXTs after the ACK (calibration's progress lines)


ACCEPTED = CommandReply(A)


class BadParam(Exception):
    """A command parameter that PX4 would refuse: the command gets MAV_RESULT_DENIED."""

    def __init__(self, detail: str, text: str | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.text = text         # STATUSTEXT PX4 sends for it, if any


def whole(p: Params, i: int, lo: int, hi: int, what: str) -> int:
    """Command parameter i (0-based) as a whole number in lo..hi, else BadParam."""
    x = p[i]
    if not (math.isfinite(x) and x == math.floor(x) and lo <= x <= hi):
        raise BadParam(f"param{i + 1} ({what}) = {x!r}, accepted a whole number in {lo}..{hi}")
    return int(x)


def _reply(r: Reply) -> CommandReply:
    return CommandReply(MAV_RESULT[r.outcome], r.text)


# ================================================================== the handlers
def arm_disarm(shim: ShimContext, p: Params) -> CommandReply:
    """param1: exactly 0 (disarm) or 1 (arm); param2: PX4's magic 21196 forces (skip the arming checks /
    disarm in the air), rounded as PX4's lroundf; any other value, NaN included, is normal."""
    if p[0] not in (0.0, 1.0):
        raise BadParam(f"param1 (arm) = {p[0]!r}, accepted 0 or 1", f"Unsupported ARM_DISARM param: {p[0]:.3f}")
    force = math.isfinite(p[1]) and math.floor(p[1] + 0.5) == FORCE_MAGIC
    commander = shim.commander
    return _reply(commander.arm(force=force) if p[0] == 1.0 else commander.disarm(force=force))


def takeoff(shim: ShimContext, p: Params) -> CommandReply:
    """param7: altitude AMSL, NaN = MIS_TAKEOFF_ALT (other params: yaw, lat, lon, not followed); how
    high is the plant's business, as for setpoints: only a non-finite altitude is malformed."""
    alt_amsl = p[6]
    if math.isnan(alt_amsl):
        alt = shim.params.get("MIS_TAKEOFF_ALT")
    elif not math.isfinite(alt_amsl):
        raise BadParam(f"param7 (altitude) = {alt_amsl!r}, accepted NaN (MIS_TAKEOFF_ALT) or metres AMSL")
    elif not shim.has_global_position():
        # no global home without GNSS: an altitude AMSL means nothing here
        return CommandReply(D, "Takeoff denied: no global position for an altitude AMSL (send NaN for "
                               "MIS_TAKEOFF_ALT)")
    else:
        alt = alt_amsl - shim.home_global()[2]
        if alt <= 0.0:
            return CommandReply(D, f"Takeoff denied: altitude {alt_amsl:.1f} m AMSL is not above home")
    return _reply(shim.commander.takeoff(alt))


def land(shim: ShimContext, p: Params) -> CommandReply:
    """Lands where it is: no parameter is read."""
    return _reply(shim.commander.land())


def set_mode(shim: ShimContext, p: Params) -> CommandReply:
    """DO_SET_MODE: param1 base mode (MAV_MODE_FLAG bits), param2 PX4 main mode, param3 sub mode,
    each a whole number 0..255 (PX4 casts them to uint8)."""
    base = whole(p, 0, 0, 255, "base mode")
    main = whole(p, 1, 0, 255, "main mode")
    sub = whole(p, 2, 0, 255, "sub mode")
    if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return CommandReply(D, "Mode change denied: only PX4 custom modes are supported")
    mode = FlightMode.from_main_sub(main, sub)
    if mode is None:
        return CommandReply(D, f"Mode change denied: unknown mode main {main} sub {sub}")
    return _reply(shim.commander.request_mode(mode))


def set_message_interval(shim: ShimContext, p: Params) -> CommandReply:
    """param1 message id; param2 interval us: -1 off, 0 default, > 0 the interval."""
    msg_id = whole(p, 0, 0, MAX_MESSAGE_ID, "message id")
    interval_us = p[1]
    if not math.isfinite(interval_us) or (interval_us < 0.0 and interval_us != -1.0):
        raise BadParam(f"param2 (interval) = {interval_us!r}, accepted -1 (off), 0 (default) or a "
                       "positive number of microseconds")
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        return ACCEPTED
    defaults = shim.streams.default_rates_hz
    if msg_id not in defaults:
        return CommandReply(D)
    if interval_us == -1.0:
        hz = 0.0
    elif interval_us == 0.0:
        hz = defaults[msg_id]
    else:
        hz = 1e6 / interval_us
    shim.streams.set_rate(msg_id, hz)
    return ACCEPTED


def request_message(shim: ShimContext, p: Params) -> CommandReply:
    """param1 message id; AVAILABLE_MODES takes param2, the mode's index (1..n, 0: all of them)."""
    msg_id = whole(p, 0, 0, MAX_MESSAGE_ID, "message id")
    if msg_id == MAVLINK_MSG_ID_AVAILABLE_MODES:
        modes = available_modes()
        index = whole(p, 1, 0, len(modes), "mode index")
        chosen = range(1, len(modes) + 1) if index == 0 else (index,)
        return CommandReply(A, then_queue=tuple(available_modes_message(i, len(modes), *modes[i - 1]) for i in chosen))
    if msg_id in shim.streams.default_rates_hz or msg_id in ON_REQUEST_ONLY:
        return CommandReply(A, then_send=(msg_id,))
    return CommandReply(D)


# ------------------------------------------------------------------ navigation (the navigator's)
def _finite_or_nan(p: Params, i: int, what: str) -> float:
    x = p[i]
    if math.isinf(x):
        raise BadParam(f"param{i + 1} ({what}) = {x!r}, accepted a finite number or NaN")
    return x


def _target(shim: ShimContext, p: Params) -> tuple[float, float, float]:
    """params 5-7 (lat, lon, altitude AMSL) as a plant-frame point; a NaN (or out-of-range) coordinate keeps
    the vehicle's own. PX4 reads param7 as AMSL whatever COMMAND_INT's frame (mavlink_receiver.cpp copies z
    into param7 and the navigator takes it as AMSL: MAVSDK's do_orbit sends an AMSL altitude in
    MAV_FRAME_GLOBAL_RELATIVE_ALT)."""
    lat, lon, alt = _finite_or_nan(p, 4, "latitude"), _finite_or_nan(p, 5, "longitude"), _finite_or_nan(p, 6, "altitude")
    here = shim.commander.state.pos_ned_m
    use_xy = math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0
    ref = shim.to_plant(lat if use_xy else 0.0, lon if use_xy else 0.0, alt if math.isfinite(alt) else 0.0)
    return (ref[0] if use_xy else here[0], ref[1] if use_xy else here[1], ref[2] if math.isfinite(alt) else here[2])


def reposition(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_REPOSITION as PX4 (commander.cpp: only MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, else
    UNSUPPORTED; then Hold, where the navigator flies there): param1 ground speed (m/s, <= 0 or NaN:
    MPC_XY_CRUISE), param4 yaw (rad, NaN: toward the target), params 5-7 the point."""
    if not shim.has_global_position():
        return CommandReply(T, "Reposition command rejected: no global position")
    flags = p[1]
    if not (math.isfinite(flags) and flags == math.floor(flags) and int(flags) == mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE):
        return CommandReply(U)
    speed = _finite_or_nan(p, 0, "ground speed")
    yaw = _finite_or_nan(p, 3, "yaw")
    target = _target(shim, p)
    return _reply(shim.commander.reposition(target, speed if speed > 0.0 else None,
                                            yaw if math.isfinite(yaw) else None))


def orbit(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_ORBIT as PX4's FlightTaskOrbit: param1 radius (m; NaN: the distance to the centre now;
    at most MC_ORBIT_RAD_MAX), param2 speed (m/s, negative: counter-clockwise; NaN: 1 m/s), params 5-7 the
    centre (NaN: here). The heading points at the centre (param3's other behaviours are not modelled)."""
    if not shim.has_global_position():
        return CommandReply(T, "Orbit rejected: no global position")
    radius, speed = _finite_or_nan(p, 0, "radius"), _finite_or_nan(p, 1, "velocity")
    center = _target(shim, p)
    here = shim.commander.state.pos_ned_m
    if math.isnan(radius):
        radius = math.hypot(here[0] - center[0], here[1] - center[1])
    rmax = shim.params.get("MC_ORBIT_RAD_MAX")
    if not 1.0 <= abs(radius) <= rmax:
        raise BadParam(f"param1 (radius) = {radius!r} m, accepted 1..{rmax:g} m (MC_ORBIT_RAD_MAX)")
    speed = 1.0 if math.isnan(speed) else speed
    return _reply(shim.commander.orbit(center, abs(radius), speed))


def set_home(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_SET_HOME: param1 1 = here, else params 5-7."""
    if not shim.has_global_position():
        return CommandReply(D, "Home not set: no global position")
    here = p[0] == 1.0
    if not here and not (math.isfinite(p[4]) and math.isfinite(p[5]) and math.isfinite(p[6])):
        raise BadParam(f"params 5-7 (home) = {p[4:]!r}, accepted a position (or param1 1: here)")
    shim.set_home_plant(shim.commander.state.pos_ned_m if here else _target(shim, p))
    return CommandReply(A, then_send=(mavlink.MAVLINK_MSG_ID_HOME_POSITION,))


def mission_start(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_MISSION_START: param1 the first item (< 0 or NaN: from the current one), then Mission."""
    first = p[0]
    if math.isfinite(first) and first >= 0:
        seq = whole(p, 0, 0, 65535, "first item")
        if not set_mission_current(shim, seq):
            return CommandReply(D, f"Mission start denied: no item {seq}")
    return _reply(shim.commander.request_mode(FlightMode.AUTO_MISSION))


def do_set_mission_current(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_SET_MISSION_CURRENT: param1 the item (-1: no change)."""
    if p[0] == -1.0:
        return ACCEPTED
    seq = whole(p, 0, 0, 65535, "mission item")
    return ACCEPTED if set_mission_current(shim, seq) else CommandReply(D, "WPM: WP CURR CMD: Not in list")


def return_to_launch(shim: ShimContext, p: Params) -> CommandReply:
    return _reply(shim.commander.request_mode(FlightMode.AUTO_RTL))


def pause_continue(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_PAUSE_CONTINUE: param1 0 hold, 1 continue the mission."""
    go = whole(p, 0, 0, 1, "continue")
    return _reply(shim.commander.request_mode(FlightMode.AUTO_MISSION if go else FlightMode.AUTO_LOITER))


def change_speed(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_DO_CHANGE_SPEED: param2 the speed (m/s; -2: back to MPC_XY_CRUISE; -1: no change)."""
    v = p[1]
    if not math.isfinite(v):
        raise BadParam(f"param2 (speed) = {v!r}, accepted m/s, -1 (no change) or -2 (default)")
    if v > 0.0 or v == -2.0:
        shim.navigator.set_speed(v if v > 0.0 else None)
    return ACCEPTED


CALIBRATIONS = ((0, "gyro"), (1, "mag"), (2, "baro"), (4, "accel"))


def preflight_calibration(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_PREFLIGHT_CALIBRATION as PX4's calibration routines report it (src/modules/commander/
    calibration_routines.cpp: "[cal] calibration started: 2 <sensor>", progress, "[cal] calibration done:
    <sensor>"); the simulated sensors need no data, so each completes at once. Denied while armed."""
    if shim.commander.state.armed:
        return CommandReply(T, "Calibration denied: system armed")
    wanted = [name for i, name in CALIBRATIONS if math.isfinite(p[i]) and p[i] >= 1.0]
    if math.isfinite(p[4]) and p[4] == 2.0:
        wanted = [n for n in wanted if n != "accel"] + ["level"]
    texts: list[str] = []
    for name in wanted:
        texts += [f"[cal] calibration started: 2 {name}", "[cal] progress <100>", f"[cal] calibration done: {name}"]
    return CommandReply(A, texts=tuple(texts))


def _answer_with(msg_id: int) -> Callable[[ShimContext, Params], CommandReply]:
    reply = CommandReply(A, then_send=(msg_id,))
    return lambda shim, p: reply


def inject_failure(shim: ShimContext, p: Params) -> CommandReply:
    """MAV_CMD_INJECT_FAILURE: param1 unit, param2 type, param3 instance (0 = all), as PX4's failure
    injector; only with SYS_FAILURE_EN = 1."""
    if int(shim.params.get("SYS_FAILURE_EN")) != 1:
        return CommandReply(D, "Failure injection disabled (SYS_FAILURE_EN)")
    unit = whole(p, 0, 0, 255, "failure unit")
    ftype = whole(p, 1, 0, 255, "failure type")
    instance = whole(p, 2, 0, 255, "instance")
    if ftype not in (mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF):
        return CommandReply(U)
    off = ftype == mavlink.FAILURE_TYPE_OFF
    if unit == mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
        shim.fail_link(off)              # after this command's ACK
        return ACCEPTED
    if unit == mavlink.FAILURE_UNIT_SYSTEM_BATTERY:
        if instance != 0:                # PX4's battery simulator: instance 0 only
            return CommandReply(U)
        shim.battery.forced_empty = off
        return CommandReply(A, f"Failure injected: battery {'empty' if off else 'ok'}")
    sensor = SENSOR_BY_FAILURE_UNIT.get(unit)
    if sensor is None:
        return CommandReply(U)
    shim.commander.inject_failure(sensor, failed=off)
    return CommandReply(A, f"Failure injected: {sensor.value} {'off' if off else 'ok'}")


COMMAND_HANDLERS: dict[int, Callable[[ShimContext, Params], CommandReply]] = {
    mavlink.MAV_CMD_DO_REPOSITION: reposition,
    mavlink.MAV_CMD_DO_ORBIT: orbit,
    mavlink.MAV_CMD_DO_SET_HOME: set_home,
    mavlink.MAV_CMD_MISSION_START: mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: do_set_mission_current,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: return_to_launch,
    mavlink.MAV_CMD_DO_PAUSE_CONTINUE: pause_continue,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    mavlink.MAV_CMD_PREFLIGHT_CALIBRATION: preflight_calibration,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_NAV_TAKEOFF: takeoff,
    mavlink.MAV_CMD_NAV_LAND: land,
    mavlink.MAV_CMD_DO_SET_MODE: set_mode,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _answer_with(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: _answer_with(MAVLINK_MSG_ID_PROTOCOL_VERSION),
    mavlink.MAV_CMD_GET_HOME_POSITION: _answer_with(mavlink.MAVLINK_MSG_ID_HOME_POSITION),
    mavlink.MAV_CMD_INJECT_FAILURE: inject_failure,
}


# ================================================================== one ACK per command
def run_command(shim: ShimContext, command: int, p: Params, src_sys: int, src_comp: int) -> None:
    """Run one command and answer it with exactly one COMMAND_ACK, whatever happens inside."""
    shim.counters.commands += 1
    handler = COMMAND_HANDLERS.get(command)
    try:
        reply = CommandReply(U) if handler is None else handler(shim, p)
    except BadParam as bad:           # PX4 refuses a malformed parameter of a command it knows
        reply = CommandReply(D)
        shim.refuse(BadInput.COMMAND_PARAM, f"command {command}: {bad.detail}", bad.text,
                    mavlink.MAV_SEVERITY_CRITICAL)
    except EtasmcError as exc:        # the plant refused (PlantError / ConfigError): say so, stay up
        reply = CommandReply(mavlink.MAV_RESULT_FAILED, f"Command {command} failed: {exc}")
    except Exception as exc:          # a bug must not cost the sender its ACK
        reply = CommandReply(mavlink.MAV_RESULT_FAILED)
        shim.counters.handler_errors += 1
        shim.bad_input.report(BadInput.HANDLER_ERROR, shim.wall_s, f"command {command}: {exc!r}"[:200])
    shim.flush_commander()           # what the commander said while acting goes out before the ACK
    shim.queue(mavlink.MAVLink_command_ack_message(command, reply.result, 0, 0, src_sys, src_comp))
    shim.log_command(command, src_sys, src_comp, reply.result)
    if reply.text:
        sev = mavlink.MAV_SEVERITY_INFO if reply.result == A else mavlink.MAV_SEVERITY_CRITICAL
        shim.statustext(sev, reply.text)
    for text in reply.texts:
        shim.statustext(mavlink.MAV_SEVERITY_INFO, text)
    for msg_id in reply.then_send:    # REQUEST_MESSAGE answers follow the ACK
        shim.send_message(msg_id)
    for msg in reply.then_queue:
        shim.queue(msg)


def on_command_long(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        run_command(shim, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                        msg.param7), msg.get_srcSystem(), msg.get_srcComponent())


INT32_MAX = 2**31 - 1
NAN_AS_INT = 0x7FF80000


def on_command_int(shim: ShimContext, msg: Any) -> None:
    """COMMAND_INT as PX4 reads it (mavlink_receiver.cpp): x, y in 1e-7 degrees; both INT32_MAX = not
    given (NaN); both 0x7ff80000 (a NaN sent as an int by mistake) refused; z as it is (the frame is not read)."""
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        x, y = msg.x, msg.y
        if x == INT32_MAX and y == INT32_MAX:
            lat = lon = math.nan
        elif x == NAN_AS_INT and y == NAN_AS_INT:
            lat = lon = math.inf          # refused by every command that reads a position (BadParam: DENIED)
        else:
            lat, lon = x * 1e-7, y * 1e-7
        run_command(shim, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, lat, lon, msg.z),
                    msg.get_srcSystem(), msg.get_srcComponent())


def on_set_mode(shim: ShimContext, msg: Any) -> None:
    """The deprecated SET_MODE message: PX4 turns it into DO_SET_MODE (and ACKs that command)."""
    if shim.addressed_to_me(msg.target_system):
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        run_command(shim, mavlink.MAV_CMD_DO_SET_MODE,
                    (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0),
                    msg.get_srcSystem(), msg.get_srcComponent())
