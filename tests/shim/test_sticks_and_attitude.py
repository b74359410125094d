"""MANUAL_CONTROL and PX4's manual modes (shim/manual_control.py, the commander's stick-loss failsafe),
SET_ATTITUDE_TARGET into the attitude loop (shim/offboard.py), byte by byte on the kinematic vehicle."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, Bench, of_type, reassemble_statustexts

from etasmc_sitl.rotations import quat_from_euler
from etasmc_sitl.shim import FlightMode
from etasmc_sitl.shim.manual_control import ManualFlight, Sticks

A, T = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def sticks(b: Bench, x: float = 0.0, y: float = 0.0, z: float = 0.5, r: float = 0.0, target: int = 1):
    return b.send(b.gcs.manual_control_encode(target, int(x * 1000), int(y * 1000), int(z * 1000), int(r * 1000), 0))


def flying_with_sticks(**params: float) -> tuple[Bench, list[float]]:
    b = Bench(params=params or None)
    b.arm_and_hover(3.0)
    s = [0.0, 0.0, 0.5, 0.0]
    return b, s


def run(b: Bench, s: list[float], seconds: float) -> list:
    return b.run(seconds, every_tick=lambda: sticks(b, *s))


def test_mavlink_stick_scaling_is_px4s():
    assert Sticks.from_manual_control(1000, -500, 250, 2000) == Sticks(roll=-0.5, pitch=1.0, yaw=1.0, throttle=0.25)
    mf = ManualFlight({"MPC_MANTHR_MIN": 0.08, "MPC_THR_HOVER": 0.3, "MPC_THR_MAX": 1.0}.__getitem__)
    assert [mf.throttle_curve(t) for t in (0.0, 0.5, 1.0)] == [0.08, 0.3, 1.0]     # MPC_THR_CURVE 0


def test_position_mode_sticks_are_velocities_in_the_heading_frame_and_centred_holds():
    b, s = flying_with_sticks()
    assert b.set_mode(FlightMode.POSCTL) == T                   # no stick input yet
    assert "No manual control input" in " ".join(reassemble_statustexts(b.inbox))
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.POSCTL) == A
    s[1] = 1.0                                                   # full right roll: east at MPC_VEL_MANUAL (heading 0)
    run(b, s, 2.0)
    v = b.vehicle.state().vel_ned_m_s
    assert v[1] == pytest.approx(10.0, abs=0.1) and abs(v[0]) < 0.1 and abs(v[2]) < 0.05
    s[1], s[2] = 0.0, 1.0                                        # full throttle: climb at MPC_Z_VEL_MAX_UP
    run(b, s, 2.0)
    assert b.vehicle.state().vel_ned_m_s[2] == pytest.approx(-3.0, abs=0.1)
    s[2], s[3] = 0.5, 1.0                                        # full yaw: MPC_MAN_Y_MAX (kinematic: its yaw limit)
    run(b, s, 0.5)
    assert b.vehicle.state().rates_frd_rad_s[2] > 0.5
    s[3] = 0.0
    run(b, s, 3.0)
    here = b.vehicle.state().pos_ned_m
    run(b, s, 3.0)                                               # centred: it holds position and altitude
    assert math.dist(b.vehicle.state().pos_ned_m, here) < 0.05


def test_altitude_and_manual_modes_tilt_with_the_sticks():
    b, s = flying_with_sticks()
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.ALTCTL) == A
    s[0] = 1.0                                                   # full forward: nose down MPC_MAN_TILT_MAX (35 deg)
    run(b, s, 1.0)
    st = b.vehicle.state()
    assert math.degrees(st.pitch_rad) == pytest.approx(-35.0, abs=1.0) and st.vel_ned_m_s[0] > 3.0
    assert abs(st.pos_ned_m[2] + 3.0) < 0.1                    # the vertical loop holds the altitude
    s[0] = 0.0
    assert b.set_mode(FlightMode.MANUAL) == A
    s[2] = 0.5                                                   # centre throttle: MPC_THR_HOVER (0.5, kinematic's)
    run(b, s, 1.0)
    assert abs(b.vehicle.state().vel_ned_m_s[2]) < 0.2
    s[2] = 0.0                                                   # throttle cut: it drops
    run(b, s, 0.5)
    assert b.vehicle.state().vel_ned_m_s[2] > 1.0


def test_com_rc_in_mode_decides_whether_the_joystick_counts():
    b, s = flying_with_sticks(COM_RC_IN_MODE=0)                 # RC only: no RC here, the joystick does not count
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.POSCTL) == T
    b, s = flying_with_sticks(COM_RC_IN_MODE=4)                 # stick input disabled
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.POSCTL) == T
    b, s = flying_with_sticks(COM_RC_IN_MODE=1)
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.POSCTL) == A
    assert sticks(b, target=9) == [] and b.shim.counters.rx_foreign >= 1       # for another vehicle


@pytest.mark.parametrize("rcl_act, mode", [(1, FlightMode.AUTO_LOITER), (2, FlightMode.AUTO_RTL),
                                           (3, FlightMode.AUTO_LAND)])
def test_stick_loss_failsafe_after_com_rc_loss_t(rcl_act, mode):
    b, s = flying_with_sticks(NAV_RCL_ACT=rcl_act, COM_RC_LOSS_T=0.5)
    run(b, s, 0.2)
    assert b.set_mode(FlightMode.POSCTL) == A
    last = b.vehicle.state().time_s
    b.run_until(lambda m: b.shim.mode is not FlightMode.POSCTL, 2.0, "the failsafe")
    assert 0.5 - 0.011 <= b.vehicle.state().time_s - last <= 0.5 + 0.03     # COM_RC_LOSS_T after the last one
    assert b.shim.mode is mode
    assert any("Manual control lost" in t for t in reassemble_statustexts(b.inbox))


def test_no_stick_loss_failsafe_when_the_sticks_were_not_there_at_arming_or_the_mode_is_excepted():
    b = Bench(params={"COM_RC_LOSS_T": 0.5})
    b.arm_and_hover(3.0)                                         # armed without a joystick: optional for this flight
    b.run(1.0)
    assert b.shim.mode is FlightMode.AUTO_LOITER
    b, s = flying_with_sticks(COM_RCL_EXCEPT=2, COM_RC_LOSS_T=0.5)   # bit 1: Hold excepted
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    run(b, s, 0.2)
    b.run(1.0)
    assert b.shim.mode is FlightMode.AUTO_LOITER


def test_offboard_loss_to_position_mode_with_a_joystick():
    b, s = flying_with_sticks(COM_OBL_RC_ACT=0, COM_OF_LOSS_T=0.5)
    run(b, s, 0.2)
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    run(b, s, 1.0)                                               # sticks keep coming, the setpoints do not
    assert b.shim.mode is FlightMode.POSCTL


def test_set_attitude_target_tilts_and_its_rates_and_thrust_as_px4_reads_them():
    b = Bench()
    b.arm_and_hover(5.0)
    q = quat_from_euler(math.radians(10.0), 0.0, 0.0)
    att = lambda mask, thrust=0.5 / math.cos(math.radians(10.0)), q=q, rates=(0.0, 0.0, 0.0): b.send(  # noqa: E731
        b.gcs.set_attitude_target_encode(0, 1, 1, mask, q, *rates, thrust))
    att(0x07)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    b.run(1.0, every_tick=lambda: att(0x07))
    st = b.vehicle.state()
    assert math.degrees(st.roll_rad) == pytest.approx(10.0, abs=0.2) and st.vel_ned_m_s[1] > 1.0
    assert abs(st.vel_ned_m_s[2]) < 0.1                         # the hover thrust over cos(roll): level flight
    (t,) = of_type(b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 0, 0, 0, 0, 0, 0)),
                   "ATTITUDE_TARGET")
    assert t.q == pytest.approx(list(q), abs=1e-6)
    # body rates (attitude ignored): the yaw rate asked
    b.run(1.0, every_tick=lambda: att(0x80, 0.5, rates=(0.0, 0.0, 0.4)))
    assert b.vehicle.state().rates_frd_rad_s[2] == pytest.approx(0.4, abs=1e-6)
    n = b.shim.counters.setpoints
    att(0x80 | 0x07)                                             # nothing controlled: not a setpoint
    att(0x07, thrust=NAN)                                        # NaN thrust: refused
    att(0x07, q=(0.0, 0.0, 0.0, 0.0))                            # no attitude in a zero quaternion: refused
    att(0x07 | 32)                                               # THRUST_BODY_SET: this dialect has no thrust_body
    assert b.shim.counters.setpoints == n and b.shim.bad_input.counts.get("setpoint") == 3


def test_a_position_axis_ignored_is_velocity_controlled_when_its_velocity_is_given():
    b = Bench()
    b.arm_and_hover(3.0)
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    # position x, y; velocity z only (mask: z position ignored, vx/vy ignored)
    mask = 0x0FFF & ~((1 << 0) | (1 << 1) | (1 << 5))
    send = lambda: b.send(b.gcs.set_position_target_local_ned_encode(  # noqa: E731
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, 2.0, 1.0, 0.0, 0.0, 0.0, -0.5, 0, 0, 0, 0, 0))
    b.run(4.0, every_tick=send)
    st = b.vehicle.state()
    assert st.vel_ned_m_s[2] == pytest.approx(-0.5, abs=0.01)   # climbing at the velocity asked, not held
    assert st.pos_ned_m[:2] == pytest.approx((2.0, 1.0), abs=0.05)
