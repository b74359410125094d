"""The mission protocol (shim/missions.py, shim/plan.py) and the navigator (shim/navigator.py) byte by byte:
PX4's transfer rules and refusals, and AUTO.MISSION, Return and go-to flown on the kinematic vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, Bench, of_type, reassemble_statustexts

from etasmc_sitl.geodesy import geodetic_from_ned
from etasmc_sitl.plant.interface import Guidance
from etasmc_sitl.shim import FlightMode
from etasmc_sitl.shim.navigator import MissionState
from etasmc_sitl.shim.plan import MissionType

A = mavlink.MAV_RESULT_ACCEPTED
MISSION, FENCE, RALLY = mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WP, TAKEOFF, LAND, RTL = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
                          mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)


def latlon(b: Bench, n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = geodetic_from_ned((n, e, 0.0), b.shim.home_global())
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def item(b: Bench, seq: int, command: int = WP, n: float = 0.0, e: float = 0.0, alt: float = 5.0, *,
         p1: float = 0.0, p2: float = 1.0, p3: float = 0.0, p4: float = NAN, frame: int = REL,
         mission_type: int = MISSION):
    x, y = latlon(b, n, e) if frame != mavlink.MAV_FRAME_MISSION else (0, 0)
    return b.gcs.mission_item_int_encode(1, 1, seq, frame, command, int(seq == 0), 1, p1, p2, p3, p4, x, y, alt,
                                         mission_type)


def upload(b: Bench, items: list, mission_type: int = MISSION) -> int:
    """The whole upload as a ground station runs it; returns the final MISSION_ACK's result."""
    out = b.send(b.gcs.mission_count_encode(1, 1, len(items), mission_type))
    for msg in items:
        (req,) = of_type(out, "MISSION_REQUEST_INT")
        assert (req.seq, req.mission_type, req.target_system, req.target_component) == (msg.seq, mission_type, 245, 190)
        out = b.send(msg)
    (ack,) = of_type(out, "MISSION_ACK")
    return ack.type


# ------------------------------------------------------------------ the protocol
def test_upload_and_download_of_each_plan_round_trip():
    b = Bench()
    mission = [item(b, 0, TAKEOFF, alt=3.0), item(b, 1, n=10.0), item(b, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED,
               p1=1.0, p2=4.0, p3=-1.0, frame=mavlink.MAV_FRAME_MISSION), item(b, 3, LAND, n=10.0, e=5.0, alt=0.0)]
    assert upload(b, mission) == mavlink.MAV_MISSION_ACCEPTED
    fence = [item(b, i, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, n, e, 0.0, p1=3.0, mission_type=FENCE)
             for i, (n, e) in enumerate([(20, 0), (0, 20), (-20, -20)])]
    assert upload(b, fence, FENCE) == mavlink.MAV_MISSION_ACCEPTED
    rally = [item(b, 0, mavlink.MAV_CMD_NAV_RALLY_POINT, 5.0, 5.0, 10.0, mission_type=RALLY)]
    assert upload(b, rally, RALLY) == mavlink.MAV_MISSION_ACCEPTED
    for sent, mission_type in ((mission, MISSION), (fence, FENCE), (rally, RALLY)):
        (count,) = of_type(b.send(b.gcs.mission_request_list_encode(1, 1, mission_type)), "MISSION_COUNT")
        assert count.count == len(sent)
        for msg in sent:
            (got,) = of_type(b.send(b.gcs.mission_request_int_encode(1, 1, msg.seq, mission_type)), "MISSION_ITEM_INT")
            assert (got.seq, got.frame, got.command, got.x, got.y, got.z, got.param1, got.param2, got.mission_type) \
                == (msg.seq, msg.frame, msg.command, msg.x, msg.y, msg.z, msg.param1, msg.param2, mission_type)
        # the same request again (its answer lost) is answered again; a wrong one ends the transfer
        assert of_type(b.send(b.gcs.mission_request_int_encode(1, 1, len(sent) - 1, mission_type)), "MISSION_ITEM_INT")
        assert b.send(b.gcs.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)) == []
    # the float forms: MISSION_REQUEST -> MISSION_ITEM in degrees, the non-_INT frame
    b.send(b.gcs.mission_request_list_encode(1, 1, MISSION))
    (got,) = of_type(b.send(b.gcs.mission_request_encode(1, 1, 0, MISSION)), "MISSION_ITEM")
    assert got.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT and got.x == pytest.approx(mission[0].x * 1e-7, abs=1e-5)   # float32
    b.send(b.gcs.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, MISSION))
    (ack,) = of_type(b.send(b.gcs.mission_clear_all_encode(1, 1, mavlink.MAV_MISSION_TYPE_ALL)), "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and all(b.shim.plans.count(t) == 0 for t in MissionType)


@pytest.mark.parametrize("bad, result", [
    (dict(command=31000), mavlink.MAV_MISSION_UNSUPPORTED),                       # a command PX4 does not know
    (dict(frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p1=5.0), mavlink.MAV_MISSION_ERROR),  # fence in a mission
    (dict(alt=math.inf), mavlink.MAV_MISSION_INVALID_PARAM7),
])
def test_an_item_px4_refuses_ends_the_upload_and_keeps_the_old_plan(bad, result):
    b = Bench()
    assert upload(b, [item(b, 0, n=1.0)]) == mavlink.MAV_MISSION_ACCEPTED
    out = b.send(b.gcs.mission_count_encode(1, 1, 2, MISSION))
    out = b.send(item(b, 0, n=2.0))
    out = b.send(item(b, 1, **{"n": 3.0, **bad}))
    (ack,) = of_type(out, "MISSION_ACK")
    assert ack.type == result
    assert b.shim.plans.count(MissionType.MISSION) == 1 and b.shim.plans.items[MissionType.MISSION][0].x == \
        latlon(b, 1.0, 0.0)[0]


def test_fence_polygons_need_three_vertices_and_plans_are_bounded():
    b = Bench()
    two = [item(b, i, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, i, 0, 0, p1=2.0, mission_type=FENCE)
           for i in range(2)]
    b.send(b.gcs.mission_count_encode(1, 1, 2, FENCE))
    (ack,) = of_type(b.send(two[0]), "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ERROR
    for mission_type, most in ((MISSION, 1000), (FENCE, 63), (RALLY, 31)):
        (ack,) = b.send(b.gcs.mission_count_encode(1, 1, most + 1, mission_type))
        assert (ack.get_type(), ack.type) == ("MISSION_ACK", mavlink.MAV_MISSION_NO_SPACE)


def test_lost_messages_are_asked_again_and_a_stalled_transfer_times_out():
    b = Bench()
    (req,) = of_type(b.send(b.gcs.mission_count_encode(1, 1, 2, MISSION)), "MISSION_REQUEST_INT")
    out = b.run(0.3)                                # 0.3 s of wall time: the request again (PX4's 250 ms retry)
    assert [m.seq for m in of_type(out, "MISSION_REQUEST_INT")] == [0]
    (req,) = of_type(b.send(b.gcs.mission_count_encode(1, 1, 2, MISSION)), "MISSION_REQUEST_INT")   # COUNT again
    assert req.seq == 0
    other = b.gcs.srcSystem
    b.gcs.srcSystem = 200
    assert "WPM: REJ. CMD: partner id mismatch" in reassemble_statustexts(b.send(item(b, 0)))
    b.gcs.srcSystem = other
    out = b.run(5.5)                                # nobody continues: "Operation timeout", idle again
    assert "Operation timeout" in reassemble_statustexts(out)
    (count,) = of_type(b.send(b.gcs.mission_request_list_encode(1, 1, MISSION)), "MISSION_COUNT")
    assert count.count == 0


# ------------------------------------------------------------------ flying it
def _square(b: Bench) -> list:
    return [item(b, 0, n=10.0, alt=4.0), item(b, 1, n=10.0, e=10.0, alt=4.0, p1=2.0),     # 2 s hold there
            item(b, 2, n=0.0, e=10.0, alt=4.0), item(b, 3, LAND, n=0.0, e=0.0, alt=0.0)]


def test_mission_from_the_ground_takes_off_flies_reports_and_lands():
    b = Bench(params={"MPC_XY_CRUISE": 4.0})
    assert upload(b, _square(b)) == mavlink.MAV_MISSION_ACCEPTED
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A
    assert b.set_mode(FlightMode.AUTO_MISSION) == A
    out = b.run(0.5)
    assert b.vehicle.state().guidance is Guidance.TAKEOFF                 # PX4 takes off first, vertically
    reached, states, hold_s, top = [], [], None, 0.0
    for _ in range(600):
        out = b.run(0.1)
        st = b.vehicle.state()
        top = max(top, math.hypot(st.vel_ned_m_s[0], st.vel_ned_m_s[1]))
        for m in of_type(out, "MISSION_ITEM_REACHED"):
            if m.seq not in reached:
                reached.append(m.seq)
                if m.seq == 0:
                    hold_s = st.time_s
                if m.seq == 1:
                    hold_s = st.time_s - hold_s
        states += [(m.seq, m.total, m.mission_state) for m in of_type(out, "MISSION_CURRENT")]
        if not st.armed:
            break
    assert reached == [0, 1, 2, 3], reached
    assert not b.vehicle.state().armed and b.vehicle.state().landed       # landed at the end, auto-disarmed
    assert math.hypot(*b.vehicle.state().pos_ned_m[:2]) < 1.0             # where the land item is
    assert 2.0 <= hold_s < 2.0 + 10.0 / 4.0 + 2.0                          # held 2 s at item 1, then flew 10 m
    assert top == pytest.approx(4.0, abs=0.1)                             # MPC_XY_CRUISE
    assert [s for s in states if s[2] == MissionState.ACTIVE][0][:2] == (0, 4)
    assert states[-1][2] == MissionState.COMPLETE


def test_mission_speed_loiter_rtl_item_and_set_home():
    b = Bench(params={"RTL_RETURN_ALT": 6.0, "RTL_DESCEND_ALT": 3.0})
    b.arm_and_hover(3.0)
    plan = [item(b, 0, mavlink.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=2.0, p3=-1.0, frame=mavlink.MAV_FRAME_MISSION),
            item(b, 1, n=8.0, alt=3.0),
            item(b, 2, mavlink.MAV_CMD_NAV_DELAY, p1=1.5, p2=-1, p3=-1, p4=-1, frame=mavlink.MAV_FRAME_MISSION),
            item(b, 3, mavlink.MAV_CMD_DO_SET_HOME, p1=1.0, frame=mavlink.MAV_FRAME_MISSION),
            item(b, 4, n=0.0, alt=3.0),
            item(b, 5, RTL, frame=mavlink.MAV_FRAME_MISSION)]
    assert upload(b, plan) == mavlink.MAV_MISSION_ACCEPTED
    assert b.set_mode(FlightMode.AUTO_MISSION) == A
    top = 0.0
    for _ in range(400):
        b.run(0.1)
        st = b.vehicle.state()
        top = max(top, math.hypot(st.vel_ned_m_s[0], st.vel_ned_m_s[1]))
        if b.shim.mode is FlightMode.AUTO_RTL:
            break
    assert b.shim.mode is FlightMode.AUTO_RTL and top == pytest.approx(2.0, abs=0.1)       # DO_CHANGE_SPEED 2 m/s
    home = b.shim.home_plant_ned_m()
    assert home[0] == pytest.approx(8.0, abs=1.0)          # home set where item 3 was done (item 1's radius: 1 m)
    b.run_until(lambda m: b.vehicle.state().landed, 60.0, "landed")
    np.testing.assert_allclose(b.vehicle.state().pos_ned_m[:2], home[:2], atol=0.3)    # Return went to the new home


def test_mission_needs_one_and_resumes_where_it_was_paused():
    b = Bench()
    b.arm_and_hover(3.0)
    assert b.set_mode(FlightMode.AUTO_MISSION) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "'Mission' is currently not possible: No valid mission available" in " ".join(reassemble_statustexts(b.inbox))
    assert upload(b, [item(b, 0, n=6.0, alt=3.0), item(b, 1, n=12.0, alt=3.0)]) == mavlink.MAV_MISSION_ACCEPTED
    assert b.set_mode(FlightMode.AUTO_MISSION) == A
    b.run_until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 0, 20.0, "item 0")
    assert b.set_mode(FlightMode.AUTO_LOITER) == A
    b.run(1.0)
    (cur,) = of_type(b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                     mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 0, 0, 0, 0, 0, 0)),
                     "MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == (1, 2, MissionState.PAUSED, 2)
    assert b.command(mavlink.MAV_CMD_MISSION_START, 1).result == A and b.shim.mode is FlightMode.AUTO_MISSION
    b.run_until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 1, 20.0, "item 1")
    assert b.vehicle.state().pos_ned_m[0] == pytest.approx(12.0, abs=1.1)


def test_reposition_goes_there_and_rtl_lands_at_the_closest_rally_point():
    b = Bench(params={"RTL_RETURN_ALT": 5.0, "RTL_DESCEND_ALT": 4.0})
    b.arm_and_hover(3.0)
    lat, lon, alt = geodetic_from_ned((6.0, -4.0, -5.0), b.shim.home_global())
    ack = b.send(b.gcs.command_int_encode(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                                          2.0, 1, 0, NAN, int(lat * 1e7), int(lon * 1e7), alt))
    assert of_type(ack, "COMMAND_ACK")[0].result == A and b.shim.mode is FlightMode.AUTO_LOITER
    b.run(8.0)
    np.testing.assert_allclose(b.vehicle.state().pos_ned_m, (6.0, -4.0, -5.0), atol=0.05)
    # without the change-mode flag PX4 answers UNSUPPORTED
    assert b.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, alt).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert upload(b, [item(b, 0, mavlink.MAV_CMD_NAV_RALLY_POINT, 10.0, -4.0, 5.0, mission_type=RALLY),
                      item(b, 1, mavlink.MAV_CMD_NAV_RALLY_POINT, -30.0, 0.0, 5.0, mission_type=RALLY)],
                  RALLY) == mavlink.MAV_MISSION_ACCEPTED
    assert b.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == A
    b.run_until(lambda m: b.vehicle.state().landed, 60.0, "landed")
    np.testing.assert_allclose(b.vehicle.state().pos_ned_m[:2], (10.0, -4.0), atol=0.3)   # the closer rally point
