"""Offboard setpoint decoding on its own (etasmc_sitl.shim.offboard.setpoint_from), by hand."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim.offboard import non_finite_fields, setpoint_from

GCS = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
VEL, POS = 0x09C7, 0x09F8
ORIGIN = (10.0, 20.0, 0.0)


def msg(frame: int, mask: int, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
    return GCS.set_position_target_local_ned_encode(0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, yaw_rate)


def state(pos=(11.0, 22.0, -2.0), yaw=math.pi / 2):
    return dataclasses.replace(KinematicVehicle().state(), pos_ned_m=pos, yaw_rad=yaw)


def test_local_position_is_relative_to_the_local_origin_and_body_rotates_by_heading():
    sp = setpoint_from(msg(mavlink.MAV_FRAME_LOCAL_NED, POS, 1.0, 2.0, -3.0), state(), ORIGIN)
    assert sp.pos_ned_m == (11.0, 22.0, -3.0) and sp.vel_ned_m_s is None and sp.yaw_rad == 0.0
    # heading east: body forward 1 m/s is east
    sp = setpoint_from(msg(mavlink.MAV_FRAME_BODY_NED, VEL, vx=1.0, yaw=0.1), state(), ORIGIN)
    np.testing.assert_allclose(sp.vel_ned_m_s, (0.0, 1.0, 0.0), atol=1e-12)
    assert sp.yaw_rad == math.pi / 2 + 0.1                     # body yaw is relative
    # offsets from where the vehicle is; masked position axes keep the current position
    sp = setpoint_from(msg(mavlink.MAV_FRAME_LOCAL_OFFSET_NED, POS | (1 << 1), 1.0, 5.0, 0.5), state(), ORIGIN)
    assert sp.pos_ned_m == (12.0, 22.0, -1.5)


def test_what_is_not_a_setpoint():
    assert setpoint_from(msg(mavlink.MAV_FRAME_LOCAL_NED, 0x0DFF), state(), ORIGIN) is None          # nothing used
    assert setpoint_from(msg(mavlink.MAV_FRAME_GLOBAL, VEL, vx=1.0), state(), ORIGIN) is None        # not local
    yaw_only = setpoint_from(msg(mavlink.MAV_FRAME_LOCAL_NED, 0x0DFF & ~(1 << 10), yaw=1.0), state(), ORIGIN)
    assert yaw_only.pos_ned_m == (11.0, 22.0, -2.0) and yaw_only.yaw_rad == 1.0                      # holds here


def test_non_finite_used_fields_are_named_unused_ones_do_not_matter():
    assert non_finite_fields(msg(mavlink.MAV_FRAME_LOCAL_NED, VEL, x=math.nan, vx=math.inf)) == ["vx"]
    assert non_finite_fields(msg(mavlink.MAV_FRAME_LOCAL_NED, VEL, x=math.nan, yaw_rate=math.nan)) == []
