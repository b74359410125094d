"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED decoded as PX4's mavlink receiver reads it.

`setpoint_from` is pure (the message, the vehicle's state and its local origin in, a plant-frame
`Setpoint` or None out): any position/velocity combination by type_mask (position + velocity =
position with the velocity as feed-forward), yaw or yaw rate, frames LOCAL_NED, LOCAL_OFFSET_NED,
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
    if sp is None:
        shim.counters.rx_ignored += 1
        return
    shim.counters.setpoints += 1
    shim.note_setpoint_source(msg.get_srcSystem(), msg.get_srcComponent())
    shim.commander.offboard_setpoint(sp, wall_s=shim.wall_s)
