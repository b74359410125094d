"""The failure detector's rules, pure (etasmc_sitl.fleet.safety): each a function of what was observed."""

from __future__ import annotations

import numpy as np
import pytest

from etasmc_sitl.fleet import safety
from etasmc_sitl.fleet.mission import SafetySpec
from etasmc_sitl.fleet.outcome import Ending, FlightOutcome, Phase, conclude
from etasmc_sitl.fleet.safety import Verdict
from etasmc_sitl.fleet.state import NEXT_PHASES, FlightState

START, END = (-2.5, 0.0, 0.5), (1.5, 0.0, 0.5)


def test_geofence_radius_from_the_leaders_path():
    s = SafetySpec(geofence_radius_m=2.0, geofence_max_alt_m=0.0)
    assert safety.geofence(np.array([0.0, 1.9, 0.5]), s, START, END).ok
    j = safety.geofence(np.array([0.0, 2.1, 0.5]), s, START, END)
    assert j.verdict is Verdict.GEOFENCE and "2.1 m from the leader's path" in j.detail
    # beyond the path's end the distance is to its end point
    assert safety.geofence(np.array([3.6, 0.0, 0.5]), s, START, END).verdict is Verdict.GEOFENCE
    assert safety.geofence(np.array([3.6, 0.0, 0.5]), SafetySpec(geofence_radius_m=0.0, geofence_max_alt_m=0.0),
                           START, END).ok


def test_geofence_height_and_box():
    s = SafetySpec(geofence_radius_m=0.0, geofence_max_alt_m=3.0)
    assert safety.geofence(np.array([0.0, 0.0, 2.9]), s, START, END).ok
    assert "3.1 m high" in safety.geofence(np.array([0.0, 0.0, 3.1]), s, START, END).detail
    box = SafetySpec(geofence_radius_m=0.0, geofence_max_alt_m=0.0, geofence_box=[[-1, 1], [-1, 1], [0, 2]])
    assert safety.geofence(np.array([0.0, 0.0, 1.0]), box, START, END).ok
    for outside in ([1.1, 0, 1], [0, -1.1, 1], [0, 0, 2.1]):
        assert "geofence_box" in safety.geofence(np.array(outside, float), box, START, END).detail


def test_divergence_needs_the_error_for_the_whole_time_and_resets():
    w = safety.DivergenceWatch(max_error_m=1.0, divergence_time_s=2.0, max_saturation_s=5.0, max_speed_m_s=3.0)
    assert w.observe(0.0, 1.5, False).ok
    assert w.observe(1.9, 1.5, False).ok
    assert w.observe(2.0, 0.5, False).ok           # back within: the clock starts again
    assert w.observe(2.1, 1.5, False).ok
    assert w.observe(4.0, 1.5, False).ok
    j = w.observe(4.2, 1.5, False)
    assert j.verdict is Verdict.DIVERGENCE and "more than 1 m from its slot for 2 s" in j.detail


def test_saturation_for_max_saturation_s():
    w = safety.DivergenceWatch(max_error_m=10.0, divergence_time_s=2.0, max_saturation_s=1.0, max_speed_m_s=3.0)
    assert w.observe(0.0, 0.1, True).ok
    assert w.observe(0.5, 0.1, False).ok
    assert w.observe(0.6, 0.1, True).ok
    j = w.observe(1.6, 0.1, True)
    assert j.verdict is Verdict.SATURATION and "speed limit 3 m/s for 1 s" in j.detail


def test_takeover_is_any_mode_but_offboard():
    assert safety.takeover("OFFBOARD").ok
    for mode in ("HOLD", "POSCTL", "LAND", "RETURN_TO_LAUNCH"):
        j = safety.takeover(mode)
        assert j.verdict is Verdict.TAKEN_OVER and mode in j.detail


def test_neighbour_silence_and_link_loss():
    assert safety.neighbour_silence({}, 1.0).ok
    assert safety.neighbour_silence({2: 0.9}, 1.0).ok
    j = safety.neighbour_silence({0: 0.5, 2: 1.2}, 1.0)
    assert j.verdict is Verdict.NEIGHBOUR_SILENT and "neighbours [1, 3]" in j.detail
    assert safety.link_loss(1.9, 2.0, "body uav1").ok
    assert safety.link_loss(2.1, 2.0, "body uav1").verdict is Verdict.LINK_LOST


def test_which_verdicts_stop_the_flight():
    assert {v for v in Verdict if v.stops_the_flight} == {Verdict.GEOFENCE, Verdict.DIVERGENCE, Verdict.SATURATION,
                                                           Verdict.LINK_LOST}


# ------------------------------------------------------------------ phases and endings
def test_the_phase_table_refuses_a_skipped_step():
    s = FlightState([0, 1])
    with pytest.raises(RuntimeError, match="cannot go from preflight to law"):
        s.enter(Phase.LAW)
    for phase in (Phase.GATE, Phase.TAKEOFF, Phase.OFFBOARD, Phase.LAW):
        s.enter(phase)
    s.landing()
    assert s.phase_before_landing == Phase.LAW and s.history[-1] == Phase.LANDING
    assert Phase.LAW not in NEXT_PHASES[Phase.GATE]       # nothing reaches the law without taking off


@pytest.mark.parametrize("ending, detail, kw, completed, reason", [
    (Ending.COMPLETED, "", {}, True, "completed"),
    (Ending.DRY_RUN, "dry run: connected", {}, True, "dry run: connected"),
    (Ending.SAFETY_STOP, "geofence: follower 1", {}, False, "geofence: follower 1"),
    (Ending.COMPLETED, "", {"held": {1: 2.0}, "neighbour_timeout_s": 1.0}, False,
     "followers [2] held (a neighbour fell silent for more than 1 s); every vehicle landed"),
    (Ending.COMPLETED, "", {"landing_note": "vehicles [2] fell silent"}, False,
     "completed; landing: vehicles [2] fell silent"),
    (Ending.SAFETY_STOP, "x", {"taken_over": {1: (2, "POSCTL")}}, False, "x; taken over: follower 2 (sysid 2, POSCTL)"),
    (Ending.REFUSED, "refused before arming: far", {}, False, "refused before arming: far"),
])
def test_the_reason_is_derived_from_the_ending(ending, detail, kw, completed, reason):
    o = FlightOutcome("proposed", False, "")
    conclude(o, ending, detail, **kw)
    assert (o.completed, o.reason, o.ending, o.refused) == (completed, reason, ending, ending == Ending.REFUSED)
