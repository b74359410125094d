"""External vision without GPS (etasmc_sitl.shim.vision): the shim driven byte by byte, on its own clock,
with a mocap feed made from the kinematic vehicle's truth in a room frame offset from the plant's."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, TICK_S, Bench, of_type, reassemble_statustexts

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.shim import FlightMode
from etasmc_sitl.shim.vision import MAV_FRAME_MOCAP_NED, LocalFrame

A, T, D = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_DENIED
EV = {"EKF2_GPS_CTRL": 0, "EKF2_EV_CTRL": 3, "EKF2_HGT_REF": 3}
ROOM = (3.0, -2.0, 0.0)           # the plant's origin in the mocap room (NED)
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
VPE = mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION


class Mocap:
    """Sends the vehicle's true pose in the room frame every `every` ticks, `latency_s` old."""

    def __init__(self, b: Bench, *, every: int = 3, latency_s: float = 0.0) -> None:
        self.b, self.every, self.latency_s = b, every, latency_s
        self.on = True
        self._n = 0
        self._past: collections.deque = collections.deque()

    def __call__(self) -> None:
        st = self.b.vehicle.state()
        self._past.append((st.time_s, st.pos_ned_m, st.yaw_rad))
        while self._past[0][0] < st.time_s - self.latency_s - 1e-9:
            self._past.popleft()
        self._n += 1
        if self.on and self._n % self.every == 0:
            _, p, yaw = self._past[0]
            self.b.send(self.b.gcs.vision_position_estimate_encode(
                int(st.time_s * 1e6), p[0] + ROOM[0], p[1] + ROOM[1], p[2] + ROOM[2], 0.0, 0.0, yaw))


def texts(msgs) -> list[str]:
    return reassemble_statustexts(msgs)


def truth_in_room(b: Bench) -> np.ndarray:
    return np.add(b.vehicle.state().pos_ned_m, ROOM)


def started(params: dict | None = None, **mocap) -> tuple[Bench, Mocap]:
    """A vision-mode vehicle after 1.5 s of mocap (past PX4's 1 s probation)."""
    b = Bench(params={**EV, **(params or {})})
    feed = Mocap(b, **mocap)
    b.run(1.5, every_tick=feed)
    assert b.shim.local_position_valid()
    return b, feed


def offboard_climb(b: Bench, feed: Mocap, vel=(0.0, 0.0, -0.5), seconds: float = 2.0) -> None:
    def tick() -> None:
        feed()
        b.velocity(*vel)

    b.velocity(*vel)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    assert b.command(ARM, 1).result == A
    b.run(seconds, every_tick=tick)


# ------------------------------------------------------------------ before any pose
def test_no_pose_no_local_position_no_arming_and_no_gps_at_all():
    b = Bench(params=EV)
    out = b.run(2.0)
    for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "HOME_POSITION", "LOCAL_POSITION_NED"):
        assert not of_type(out, name), name
    ss = of_type(out, "SYS_STATUS")[-1]
    assert not ss.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert ss.onboard_control_sensors_present & VPE and not ss.onboard_control_sensors_health & VPE
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    b.inbox.clear()
    assert b.command(ARM, 1).result == D
    said = texts(b.inbox)
    assert "Preflight Fail: No valid local position estimate" in said
    assert "Preflight Fail: No valid global position estimate" in said     # Hold needs it too
    ack = b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    assert ack.result == T and not b.shim.armed


# ------------------------------------------------------------------ with poses
def test_local_position_is_the_received_pose_in_the_room_frame():
    b, feed = started()
    out = b.run(0.5, every_tick=feed)
    lp = of_type(out, "LOCAL_POSITION_NED")[-1]
    np.testing.assert_allclose((lp.x, lp.y, lp.z), truth_in_room(b), atol=1e-3)
    np.testing.assert_allclose(b.shim.local_origin_plant_ned_m, np.negative(ROOM), atol=1e-9)
    ss = of_type(out, "SYS_STATUS")[-1]
    assert ss.onboard_control_sensors_health & VPE
    assert not of_type(out, "GLOBAL_POSITION_INT") and not of_type(out, "HOME_POSITION")


def test_probation_of_one_second_after_the_first_pose():
    b = Bench(params=EV)
    feed = Mocap(b)
    b.run(0.9, every_tick=feed)
    assert not b.shim.local_position_valid()
    b.run(0.2, every_tick=feed)
    assert b.shim.local_position_valid()


def test_hold_and_return_need_a_global_position_takeoff_and_land_do_not():
    b, feed = started({"MIS_TAKEOFF_ALT": 1.0})
    b.inbox.clear()
    assert b.command(ARM, 1).result == D                          # in Hold (boot mode)
    assert "Preflight Fail: No valid global position estimate" in texts(b.inbox)
    assert b.set_mode(FlightMode.AUTO_RTL) == T
    assert any("'Return' is currently not possible: No valid global position" in t for t in texts(b.inbox))
    # a take-off altitude AMSL needs a global home
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 500.0).result == D
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == A
    assert b.shim.mode is FlightMode.AUTO_TAKEOFF
    assert b.command(ARM, 1).result == A
    b.run(6.0, every_tick=feed)
    # take-off done, but Hold cannot run: PX4 stays in Takeoff, loitering at its height
    assert b.shim.mode is FlightMode.AUTO_TAKEOFF
    assert b.shim.local_position_ned_m()[2] == pytest.approx(-1.0, abs=0.1)
    assert b.set_mode(FlightMode.AUTO_LOITER) == T
    assert b.command(mavlink.MAV_CMD_NAV_LAND).result == A
    b.run(8.0, every_tick=feed)
    assert not b.shim.armed


def test_offboard_velocity_flight_and_position_setpoints_in_the_room_frame():
    b, feed = started()
    offboard_climb(b, feed, vel=(0.5, 0.0, -0.5), seconds=3.0)
    assert b.shim.mode is FlightMode.OFFBOARD and b.shim.armed
    lp = b.shim.local_position_ned_m()
    assert lp[0] > ROOM[0] + 1.0 and lp[2] < -1.0
    # a position setpoint in the room frame is reached in the room frame
    target = (4.0, -1.0, -1.5)

    def tick() -> None:
        feed()
        b.position(*target)

    b.run(8.0, every_tick=tick)
    np.testing.assert_allclose(b.shim.local_position_ned_m(), target, atol=0.05)
    np.testing.assert_allclose(truth_in_room(b), target, atol=0.05)


@pytest.mark.parametrize("ev_delay_ms, lag_m", [(100.0, 0.0), (0.0, 0.1)])
def test_prediction_over_the_sample_delay(ev_delay_ms, lag_m):
    """Poses 100 ms old at 1 m/s north: with EKF2_EV_DELAY = 100 ms the estimate is the truth; with 0 it
    lags the truth by the 0.1 m flown meanwhile."""
    b, feed = started({"EKF2_EV_DELAY": ev_delay_ms}, latency_s=0.1)
    offboard_climb(b, feed, vel=(0.0, 0.0, -1.0), seconds=1.0)

    def tick() -> None:
        feed()
        b.velocity(1.0, 0.0, 0.0)

    b.run(3.0, every_tick=tick)
    err = np.subtract(b.shim.local_position_ned_m(), truth_in_room(b))
    assert b.vehicle.state().vel_ned_m_s[0] == pytest.approx(1.0, abs=0.02)
    assert err[0] == pytest.approx(-lag_m, abs=0.02)
    assert abs(err[1]) < 0.02 and abs(err[2]) < 0.02


def test_between_poses_the_estimate_is_carried_by_the_motion():
    b, feed = started(every=10)            # 10 Hz: the estimate must move between samples
    offboard_climb(b, feed, vel=(1.0, 0.0, -0.5), seconds=2.0)
    feed.on = False
    lp0 = np.array(b.shim.local_position_ned_m())
    b.run(0.5, every_tick=lambda: b.velocity(1.0, 0.0, -0.5))
    np.testing.assert_allclose(b.shim.local_position_ned_m(), truth_in_room(b), atol=0.02)
    assert b.shim.local_position_ned_m()[0] - lp0[0] > 0.4


def test_yaw_from_vision_rotates_the_local_frame():
    b = Bench(params={**EV, "EKF2_EV_CTRL": 11})
    yaw_off = 0.5

    def feed() -> None:
        st = b.vehicle.state()
        p = LocalFrame(yaw_off, ROOM).to_local(st.pos_ned_m)
        b.send(b.gcs.vision_position_estimate_encode(0, *p, 0.0, 0.0, st.yaw_rad + yaw_off))

    out = b.run(1.5, every_tick=feed)
    att = of_type(out, "ATTITUDE")[-1]
    assert att.yaw == pytest.approx(b.vehicle.state().yaw_rad + yaw_off, abs=1e-4)
    # a velocity setpoint north in the rotated frame flies along the rotated axis
    b.velocity(0.0, 0.0, -0.5)
    assert b.set_mode(FlightMode.OFFBOARD) == A and b.command(ARM, 1).result == A
    b.run(1.5, every_tick=lambda: (feed(), b.velocity(0.0, 0.0, -0.5)))
    b.run(1.0, every_tick=lambda: (feed(), b.velocity(1.0, 0.0, 0.0)))
    v = b.vehicle.state().vel_ned_m_s
    np.testing.assert_allclose(v[:2], (math.cos(yaw_off), -math.sin(yaw_off)), atol=0.05)


# ------------------------------------------------------------------ loss of the poses
def test_vision_lost_for_the_dead_reckoning_limit_descends_lands_and_disarms():
    b, feed = started({"COM_DISARM_LAND": 1.0})
    offboard_climb(b, feed, seconds=2.0)
    feed.on = False
    keep = lambda: b.velocity(0.0, 0.0, 0.0)   # noqa: E731 - the setpoints keep coming
    b.run(4.9, every_tick=keep)                # EKF2_NOAID_TOUT 5 s after the last pose
    assert b.shim.mode is FlightMode.OFFBOARD and b.shim.local_position_valid()
    b.inbox.clear()
    b.run(0.3, every_tick=keep)
    assert not b.shim.local_position_valid()
    assert b.shim.commander.nav_state == "DESCEND"
    assert "Failsafe activated, triggering Descend: No valid local position estimate" in texts(b.inbox)
    hb = of_type(b.inbox, "HEARTBEAT")[-1]
    assert hb.custom_mode == FlightMode.AUTO_LAND.custom_mode       # PX4 reports Descend as AUTO.LAND
    assert not of_type(b.run(0.5, every_tick=keep), "LOCAL_POSITION_NED")
    b.run(10.0, every_tick=keep)
    assert not b.shim.armed and b.vehicle.state().landed
    # the poses back: the position is valid again, the mode stays where the failsafe put it
    feed.on = True
    b.run(1.5, every_tick=feed)
    assert b.shim.local_position_valid() and b.shim.mode is FlightMode.AUTO_LAND


def test_offboard_loss_with_a_local_position_lands_instead_of_holding():
    b, feed = started()
    offboard_climb(b, feed, seconds=2.0)
    b.inbox.clear()
    b.run(1.5, every_tick=feed)                # setpoints stop, poses continue
    assert b.shim.mode is FlightMode.AUTO_LAND and b.shim.commander.nav_state == "AUTO_LAND"
    assert any(t.startswith("Failsafe activated, triggering Land") for t in texts(b.inbox))


# ------------------------------------------------------------------ bad input
def test_bad_vision_messages_are_counted_and_ignored():
    b, feed = started()
    n = b.shim.counters.vision_samples
    lp = b.shim.local_position_ned_m()
    b.send(b.gcs.vision_position_estimate_encode(0, NAN, 0.0, 0.0, 0.0, 0.0, 0.0))
    b.send(b.gcs.vision_position_estimate_encode(0, 1.0, 2.0, 3.0, 0.0, math.inf, 0.0))
    nan21 = [NAN] * 21
    q = (1.0, 0.0, 0.0, 0.0)

    def odom(frame: int, est: int, x: float = 50.0, quat=q):
        return b.gcs.odometry_encode(0, frame, mavlink.MAV_FRAME_BODY_FRD, x, 0.0, -1.0, quat, NAN, NAN, NAN,
                                     NAN, NAN, NAN, nan21, nan21, 0, est, 100)

    b.send(odom(mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_ESTIMATOR_TYPE_VISION))      # frame refused
    b.send(odom(MAV_FRAME_MOCAP_NED, mavlink.MAV_ESTIMATOR_TYPE_GPS))                # estimator refused
    b.send(odom(MAV_FRAME_MOCAP_NED, mavlink.MAV_ESTIMATOR_TYPE_VISION, quat=(NAN, 0, 0, 0)))
    b.send(odom(MAV_FRAME_MOCAP_NED, mavlink.MAV_ESTIMATOR_TYPE_MOCAP))              # PX4: not fused
    assert b.shim.counters.vision_samples == n
    assert b.shim.input_record()["bad_input"]["vision"] == 5
    assert b.shim.input_record()["bad_input"]["ev_not_fused"] == 1
    np.testing.assert_allclose(b.shim.local_position_ned_m(), lp, atol=1e-9)
    # ODOMETRY from a vision estimator in MOCAP_NED is fused
    b.send(odom(MAV_FRAME_MOCAP_NED, mavlink.MAV_ESTIMATOR_TYPE_VISION))
    assert b.shim.counters.vision_samples == n + 1
    np.testing.assert_allclose(b.shim.local_position_ned_m(), (50.0, 0.0, -1.0), atol=1e-6)


def test_with_gps_vision_messages_stay_ignored_and_nothing_changes():
    b = Bench()
    b.run(0.5)
    b.send(b.gcs.vision_position_estimate_encode(0, 10.0, 10.0, 10.0, 0.0, 0.0, 0.0))
    assert b.shim.ignored_types["VISION_POSITION_ESTIMATE"] == 1 and b.shim.counters.vision_samples == 0
    np.testing.assert_allclose(b.shim.local_position_ned_m(), (0.0, 0.0, 0.0), atol=1e-9)
    assert of_type(b.run(0.5), "GLOBAL_POSITION_INT")


# ------------------------------------------------------------------ params=
def test_params_keyword_errors_name_the_parameter_and_what_is_accepted():
    with pytest.raises(ConfigError, match=r"unknown parameter 'EKF2_EV_CRTL'"):
        Bench(params={"EKF2_EV_CRTL": 3})
    with pytest.raises(ConfigError, match=r"EKF2_EV_CTRL: value 16.0 out of range; accepted: a whole number in \[0, 15\]"):
        Bench(params={"EKF2_EV_CTRL": 16})
    with pytest.raises(ConfigError, match=r"EKF2_HGT_REF: value 1.5 is not a whole number"):
        Bench(params={"EKF2_HGT_REF": 1.5})
    with pytest.raises(ConfigError, match=r"EKF2_EV_DELAY: value 301.0 out of range; accepted: a finite number in \[0, 300\] ms"):
        Bench(params={"EKF2_EV_DELAY": 301})
    b = Bench(params={"EKF2_NOAID_TOUT": 1_000_000, **EV})
    assert b.shim.params.get("EKF2_NOAID_TOUT") == 1_000_000 and b.shim.vision_mode


def test_the_px4_defaults():
    p = Bench().shim.params
    assert [p.get(n) for n in ("EKF2_EV_CTRL", "EKF2_EV_DELAY", "EKF2_GPS_CTRL", "EKF2_HGT_REF",
                               "EKF2_NOAID_TOUT")] == [0, 0.0, 7, 1, 5_000_000]
    assert TICK_S > 0
