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
from etasmc_sitl.shim.messages import MAVLINK_MSG_ID_PROTOCOL_VERSION
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.context import ShimContext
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
    msg_id = whole(p, 0, 0, MAX_MESSAGE_ID, "message id")
    if msg_id in shim.streams.default_rates_hz or msg_id in ON_REQUEST_ONLY:
        return CommandReply(A, then_send=(msg_id,))
    return CommandReply(D)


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
    for msg_id in reply.then_send:    # REQUEST_MESSAGE answers follow the ACK
        shim.send_message(msg_id)


def on_command_long(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        run_command(shim, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                        msg.param7), msg.get_srcSystem(), msg.get_srcComponent())


def on_command_int(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        run_command(shim, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7,
                                        msg.z), msg.get_srcSystem(), msg.get_srcComponent())


def on_set_mode(shim: ShimContext, msg: Any) -> None:
    """The deprecated SET_MODE message: PX4 turns it into DO_SET_MODE (and ACKs that command)."""
    if shim.addressed_to_me(msg.target_system):
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        run_command(shim, mavlink.MAV_CMD_DO_SET_MODE,
                    (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0),
                    msg.get_srcSystem(), msg.get_srcComponent())
