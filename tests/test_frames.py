"""etasmc_sitl.frames, hand-checked: the paper frame (x east, y north, z up) and NED, a motion-capture room frame,
and body attitudes (FLU in the paper frame, FRD in NED) as PX4 wants them."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etasmc_sitl import rotations
from etasmc_sitl.frames import MocapFrame, flu_paper_to_frd_ned, frd_ned_to_flu_paper, ned_to_paper, paper_to_ned


def test_paper_ned_by_hand():
    np.testing.assert_array_equal(paper_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])     # north = y, east = x
    np.testing.assert_array_equal(ned_to_paper([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])


def test_mocap_room_frame_by_hand():
    room = MocapFrame(origin_m=(1.0, -2.0, 0.0), yaw_deg=90.0)    # the room's x axis points north
    # one metre along the room's x is one metre north of its origin
    np.testing.assert_allclose(room.to_paper([1.0, 0.0, 0.5]), [1.0, -1.0, 0.5], atol=1e-12)
    # along the room's y is west (x negative) of its origin
    np.testing.assert_allclose(room.to_paper([0.0, 2.0, 0.0]), [-1.0, -2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(room.from_paper([1.0, -1.0, 0.5]), [1.0, 0.0, 0.5], atol=1e-12)
    # a body with the room's axes faces the room's x, i.e. north in the paper frame: heading 90 deg in ENU
    q = room.quat_to_paper((1.0, 0.0, 0.0, 0.0))
    assert math.degrees(rotations.yaw_from_quat(q)) == pytest.approx(90.0)


def test_body_attitudes_for_px4_by_hand():
    # FLU body aligned with the paper frame (nose east): in NED, FRD nose east is a heading of 90 deg, level
    roll, pitch, yaw = rotations.euler_from_quat(flu_paper_to_frd_ned((1.0, 0.0, 0.0, 0.0)))
    assert (math.degrees(roll), math.degrees(pitch), math.degrees(yaw)) == pytest.approx((0.0, 0.0, 90.0), abs=1e-9)
    # nose north (paper yaw +90 deg, counter-clockwise from east) is NED heading 0
    q_north = rotations.quat_from_euler(0.0, 0.0, math.radians(90.0))
    assert math.degrees(rotations.yaw_from_quat(flu_paper_to_frd_ned(q_north))) == pytest.approx(0.0, abs=1e-9)
    # nose up 10 deg (FLU pitch about y-left is nose down for positive angle): FRD pitch the same size, nose up
    q_up = rotations.quat_from_euler(0.0, math.radians(-10.0), 0.0)
    _, pitch_frd, _ = rotations.euler_from_quat(flu_paper_to_frd_ned(q_up))
    assert math.degrees(pitch_frd) == pytest.approx(10.0, abs=1e-9)


quats = st.tuples(*[st.floats(-1, 1) for _ in range(4)]).filter(lambda q: sum(c * c for c in q) > 0.1)


@settings(max_examples=200, deadline=None)
@given(q=quats, yaw=st.floats(-180, 180), x=st.floats(-50, 50), y=st.floats(-50, 50))
def test_round_trips(q, yaw, x, y):
    q = rotations.quat_normalized(q)
    room = MocapFrame(origin_m=(x, y, 0.3), yaw_deg=yaw)
    p = np.array([1.5, -2.0, 0.7])
    np.testing.assert_allclose(room.from_paper(room.to_paper(p)), p, atol=1e-9)
    back = room.quat_from_paper(room.quat_to_paper(q))
    assert abs(abs(sum(a * b for a, b in zip(back, q))) - 1.0) < 1e-9          # the same rotation (q or -q)
    back = frd_ned_to_flu_paper(flu_paper_to_frd_ned(q))
    assert abs(abs(sum(a * b for a, b in zip(back, q))) - 1.0) < 1e-9
    # a vector rotated by the body attitude agrees in both conventions
    v_flu = np.array([1.0, 0.5, -0.2])
    v_paper = np.array(rotations.body_to_ned(q, v_flu))            # "body_to_ned" applies R(q): body -> world
    v_ned = np.array(rotations.body_to_ned(flu_paper_to_frd_ned(q), v_flu * [1.0, -1.0, -1.0]))
    np.testing.assert_allclose(v_ned, paper_to_ned(v_paper), atol=1e-9)
