"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED decoded as PX4's mavlink receiver reads it.

`setpoint_from` is pure (the message, the vehicle's state and its local origin in, a plant-frame
`Setpoint` or None out): any position/velocity combination by type_mask (position + velocity =
position with the velocity as feed-forward; an axis whose position is ignored but whose velocity is
given is velocity-controlled, as PX4's position controller does with the NaN its receiver puts there;
an axis with neither holds the current position), yaw or yaw rate, frames LOCAL_NED, LOCAL_OFFSET_NED,
BODY_NED, BODY_OFFSET_NED (body frames rotate by the heading only, as PX4). A setpoint whose used
fields are not all finite is refused before decoding: it is not applied and does not refresh
COM_OF_LOSS_T (PX4 reads NaN in some position fields as 'not controlled'; a setpoint that controls
nothing finite is taken here as no proof of life).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import Setpoint, VehicleState
from etasmc_sitl.rotations import heading_to_ned
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.vision import LocalFrame

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED
_IGN_YAW, _IGN_YAW_RATE = 1 << 10, 1 << 11
_POS_BITS = (1 << 0) | (1 << 1) | (1 << 2)
_VEL_BITS = (1 << 3) | (1 << 4) | (1 << 5)
# every field a type_mask can select: (bit, field); acceleration/force (bits 6-8) included although
# this vehicle does not follow them, so that a non-finite one is never taken for a live stream
SETPOINT_FIELDS = ((0, "x"), (1, "y"), (2, "z"), (3, "vx"), (4, "vy"), (5, "vz"), (6, "afx"), (7, "afy"),
                   (8, "afz"), (10, "yaw"), (11, "yaw_rate"))
_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
           mavlink.MAV_FRAME_BODY_OFFSET_NED)
_BODY = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
_OFFSET = (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)


def non_finite_fields(msg: Any) -> list[str]:
    """The fields the type_mask uses that are not finite numbers."""
    mask = msg.type_mask
    return [name for bit, name in SETPOINT_FIELDS if not mask & (1 << bit) and not math.isfinite(getattr(msg, name))]


def setpoint_from(msg: Any, st: VehicleState, frame: LocalFrame | tuple[float, float, float]) -> Setpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> a plant-frame Setpoint. `frame` maps plant to local
    coordinates (`LocalFrame`); a tuple is the local origin in the plant frame (plant axes). Local
    positions, velocities and yaws go through it; body frames rotate by the true heading. None when
    it controls nothing or its frame is not one of PX4's local ones."""
    if not isinstance(frame, LocalFrame):
        frame = LocalFrame.at_origin(frame)
    mask = msg.type_mask
    coord = msg.coordinate_frame
    if coord not in _FRAMES:
        return None
    use_pos = (mask & _POS_BITS) != _POS_BITS
    use_vel = (mask & _VEL_BITS) != _VEL_BITS
    yaw = None if mask & _IGN_YAW else msg.yaw
    yaw_rate = None if mask & _IGN_YAW_RATE else msg.yaw_rate
    if not (use_pos or use_vel or yaw is not None or yaw_rate is not None):
        return None
    body = coord in _BODY

    def to_plant(raw: tuple[float, float, float], first_bit: int) -> tuple[float, float, float]:
        """A vector of the setpoint's frame in the plant frame. Body frames rotate by the true heading
        (axes the mask ignores are then those of the result); local ones go through `frame`, their
        ignored axes zeroed first (they may hold anything)."""
        if body:
            return heading_to_ned(raw, st.yaw_rad)
        return frame.vec_to_plant(tuple(0.0 if mask & (1 << (first_bit + i)) else raw[i] for i in range(3)))

    pos = vel = None
    cur = st.pos_ned_m
    if use_pos:
        xyz = (msg.x, msg.y, msg.z)
        if coord in _OFFSET or body:
            p = to_plant(xyz, 0)
            # axes the mask ignores keep the current position
            pos = tuple((cur[i] if mask & (1 << i) else cur[i] + p[i]) for i in range(3))
        else:
            cur_local = frame.to_local(cur)
            pos = frame.to_plant(tuple(cur_local[i] if mask & (1 << i) else xyz[i] for i in range(3)))
        if use_vel:
            # PX4 (mavlink_receiver.cpp: an ignored axis is NaN; PositionControl velocity-controls an axis whose
            # position is NaN): an axis with no position but a velocity follows the velocity. Horizontal axes
            # rotate into each other in a rotated frame: then both are velocity-controlled.
            free = [bool(mask & (1 << i)) and not mask & (1 << (3 + i)) for i in range(3)]
            rotated = body or frame.yaw_rad != 0.0
            if rotated and (free[0] or free[1]):
                free[0] = free[1] = not mask & (1 << 3) or not mask & (1 << 4)
            pos = tuple(math.nan if free[i] else pos[i] for i in range(3))
    if use_vel:
        v = to_plant((msg.vx, msg.vy, msg.vz), 3)
        vel = tuple(0.0 if mask & (1 << (3 + i)) else v[i] for i in range(3))
    if yaw is not None:
        yaw = st.yaw_rad + yaw if body else frame.yaw_to_plant(yaw)
    if not use_pos and not use_vel:
        # yaw only: hold where we are
        pos = st.pos_ned_m
    return Setpoint(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)


def on_set_position_target_local_ned(shim: ShimContext, msg: Any) -> None:
    """An offboard setpoint: refused when a used field is not finite, ignored when it controls
    nothing, else counted, its sender noted, and handed to the commander."""
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    bad = non_finite_fields(msg)
    if bad:
        shim.refuse(BadInput.SETPOINT, f"type_mask {msg.type_mask:#06x}, not finite: {', '.join(bad)}")
        return
    sp = setpoint_from(msg, shim.commander.state, shim.local_frame())
    if _accept(shim, msg, sp) and shim.flight_log is not None:
        shim.flight_log.setpoint_received(shim, wire_values(msg), sp)    # a change: trajectory_setpoint instance 1


def _accept(shim: ShimContext, msg: Any, sp: Setpoint | None) -> bool:
    """A decoded offboard setpoint: ignored (counted) when it controls nothing, else counted, its sender noted,
    and handed to the commander. True when handed over."""
    if sp is None:
        shim.counters.rx_ignored += 1
        return False
    shim.counters.setpoints += 1
    shim.note_setpoint_source(msg.get_srcSystem(), msg.get_srcComponent())
    shim.commander.offboard_setpoint(sp, wall_s=shim.wall_s)
    return True


def wire_values(msg: Any) -> tuple:
    """What a SET_POSITION_TARGET_LOCAL_NED says: its frame, type_mask and the fields that mask uses (the
    ignored ones may hold anything), as received; two setpoints are the same when these are."""
    mask = msg.type_mask
    return (msg.coordinate_frame, mask, *(getattr(msg, name) for bit, name in SETPOINT_FIELDS if not mask & (1 << bit)))


# ================================================================== SET_ATTITUDE_TARGET
# type_mask bits (ATTITUDE_TARGET_TYPEMASK)
ATT_IGN_ROLL_RATE, ATT_IGN_PITCH_RATE, ATT_IGN_YAW_RATE = 1, 2, 4
ATT_THRUST_BODY_SET, ATT_IGN_THROTTLE, ATT_IGN_ATTITUDE = 32, 64, 128


def attitude_setpoint_from(msg: Any, frame: LocalFrame) -> Setpoint | None:
    """SET_ATTITUDE_TARGET -> a plant Setpoint, as PX4's mavlink receiver reads it
    (mavlink_receiver.cpp, handle_message_set_attitude_target): the attitude unless ATTITUDE_IGNORE (its
    body yaw rate, unless ignored, the yaw feed-forward); else the body rates when roll and pitch rates are
    given (an ignored yaw rate is 0); the thrust 0..1 unless THROTTLE_IGNORE (then none: 0, as PX4's
    zeroed setpoint). None when it controls nothing. `frame` maps plant to local (the attitude is body
    FRD -> local NED). Raises ValueError for a non-finite used field or a zero quaternion, and for
    THRUST_BODY_SET, whose thrust_body field this pymavlink does not carry."""
    mask = msg.type_mask
    if mask & ATT_THRUST_BODY_SET:
        raise ValueError("THRUST_BODY_SET (thrust_body) is not supported by this MAVLink dialect")
    thrust = None if mask & ATT_IGN_THROTTLE else msg.thrust
    if thrust is not None:
        if not math.isfinite(thrust):
            raise ValueError(f"thrust {thrust!r}")
        thrust = min(max(thrust, 0.0), 1.0)      # the mixer saturates there
    if not mask & ATT_IGN_ATTITUDE:
        q = tuple(float(c) for c in msg.q)
        if not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 0.25:
            raise ValueError(f"quaternion {q!r}")
        n = math.sqrt(sum(c * c for c in q))
        q = tuple(c / n for c in q)
        q_plant = LocalFrame(-frame.yaw_rad).quat_to_local(q) if frame.yaw_rad else q
        yaw_rate = None if mask & ATT_IGN_YAW_RATE else msg.body_yaw_rate
        if yaw_rate is not None and not math.isfinite(yaw_rate):
            raise ValueError(f"body_yaw_rate {yaw_rate!r}")
        return Setpoint(attitude_wxyz=q_plant, yaw_rate_rad_s=yaw_rate, thrust_fraction=thrust or 0.0)
    if not mask & ATT_IGN_ROLL_RATE and not mask & ATT_IGN_PITCH_RATE:
        rates = (msg.body_roll_rate, msg.body_pitch_rate, 0.0 if mask & ATT_IGN_YAW_RATE else msg.body_yaw_rate)
        if not all(math.isfinite(r) for r in rates):
            raise ValueError(f"body rates {rates!r}")
        return Setpoint(body_rates_frd_rad_s=tuple(float(r) for r in rates), thrust_fraction=thrust or 0.0)
    return None


def on_set_attitude_target(shim: ShimContext, msg: Any) -> None:
    """An offboard attitude or rate setpoint: refused when malformed, ignored when it controls nothing,
    else counted, its sender noted, and handed to the commander (it keeps Offboard alive as PX4's
    offboard_control_mode attitude / body_rate does)."""
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    try:
        sp = attitude_setpoint_from(msg, shim.local_frame())
    except ValueError as exc:
        shim.refuse(BadInput.SETPOINT, f"SET_ATTITUDE_TARGET type_mask {msg.type_mask:#04x}: {exc}")
        return
    _accept(shim, msg, sp)
