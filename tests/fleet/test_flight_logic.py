"""The flight's sequence, safety rules and endings, flown on scripted fake vehicles on a virtual clock
(tests/fleet/fake_link.py): every phase change and every way a flight ends, each in about a second of CPU and
independent of the machine's load. The same `Flight` flies MAVSDK links in the SITL tests."""

from __future__ import annotations

import numpy as np
import pytest
from flight_logic import fakes_for, fly, logic_mission

from etasmc_sitl.fleet.outcome import Ending, Phase
from etasmc_sitl.runlog.flight import read_records

NORMAL = [Phase.PREFLIGHT, Phase.GATE, Phase.TAKEOFF, Phase.OFFBOARD, Phase.LAW, Phase.LANDING]


def _landed(flown) -> bool:
    return all(flown.outcome.landed.values())


def test_a_flight_goes_through_every_phase_and_ends_completed(tmp_path):
    m = logic_mission(tmp_path)
    f = fly(m, fakes_for(m), tmp_path / "run")
    o = f.outcome
    assert o.completed and o.ending == Ending.COMPLETED and o.reason == "completed", o.reason
    assert f.flight.state.history == NORMAL and o.phase == Phase.LAW
    assert _landed(f) and all(v.mode == "LAND" and not v.armed for v in f.fakes)
    # every tick of the law phase served, none skipped, on time (the fake's samples come on schedule)
    n = round(m.sequence.law_duration_s * m.law.rate_hz)
    assert all(t["skipped"] == 0 and t["extrapolated"] == 0 and abs(t["served"] - n) <= 1 for t in o.ticks.values())
    rec = read_records(tmp_path / "run")
    assert sorted(rec.follower.unique()) == [1, 2, 3] and rec.groupby("follower").size().min() >= n - 1
    # the commands each vehicle got, in the sequence's order
    names = [c for _, c in f.fakes[0].commands if not c.startswith("get ")]
    assert names == ["set_takeoff_altitude", "arm", "takeoff", "offboard_start", "offboard_stop", "land"], names


def test_a_vehicle_far_from_its_slot_is_refused_at_the_gate_and_nothing_arms(tmp_path):
    m = logic_mission(tmp_path, lambda d: d["sim"].update(spawn=[[-2.0, -2.3], [-3.0, 1.3], [-9.0, 0.2]]))
    f = fly(m, fakes_for(m), tmp_path / "run")
    o = f.outcome
    assert o.ending == Ending.REFUSED and o.refused and not o.completed and o.phase == Phase.GATE
    assert "follower 3 (sysid 3)" in o.reason and "from its slot" in o.reason
    assert not any(c == "arm" for v in f.fakes for _, c in v.commands)
    assert "follower 3" in o.preflight_table


def test_unsafe_parameters_and_a_flat_battery_are_each_named(tmp_path):
    m = logic_mission(tmp_path)
    fakes = fakes_for(m)
    fakes[0].params["COM_OBL_RC_ACT"] = 7.0
    fakes[1].battery_percent = 12.0
    o = fly(m, fakes, tmp_path / "run").outcome
    assert o.refused and "COM_OBL_RC_ACT = 7 (Disarm)" in o.reason and "battery 12 %" in o.reason


def test_the_dry_run_stops_after_the_gate(tmp_path):
    m = logic_mission(tmp_path)
    f = fly(m, fakes_for(m), tmp_path / "run", dry_run=True)
    assert f.outcome.ending == Ending.DRY_RUN and f.outcome.completed and f.outcome.phase == Phase.GATE
    assert not any(v.armed for v in f.fakes) and "dry run" in f.outcome.reason


def test_offboard_start_refused_for_now_is_asked_again(tmp_path):
    m = logic_mission(tmp_path)
    fakes = fakes_for(m)
    fakes[1].refuse["offboard_start"] = ["UNKNOWN", "COMMAND_DENIED"]     # PX4's TEMPORARILY_REJECTED, as MAVSDK reads it
    fakes[0].refuse["offboard_start"] = ["NO_SETPOINT_SET"]               # MAVSDK forgot it at a heartbeat
    fakes[2].refuse["takeoff"] = ["TIMEOUT"]                              # a lost answer
    f = fly(m, fakes, tmp_path / "run")
    assert f.outcome.completed, f.outcome.reason
    assert [c for _, c in fakes[1].commands].count("offboard_start") == 3
    assert [c for _, c in fakes[0].commands].count("offboard_start") == 2
    assert [c for _, c in fakes[2].commands].count("takeoff") == 2


def test_a_refused_arm_ends_the_flight_and_lands_the_others(tmp_path):
    m = logic_mission(tmp_path)
    fakes = fakes_for(m)
    fakes[2].refuse["arm"] = ["COMMAND_DENIED", "COMMAND_DENIED", "COMMAND_DENIED"]
    f = fly(m, fakes, tmp_path / "run")
    o = f.outcome
    assert o.ending == Ending.LINK_LOST and "vehicle 3: arm failed" in o.reason and o.phase == Phase.TAKEOFF
    assert _landed(f)


def test_the_geofence_ends_the_law_phase_and_everyone_lands(tmp_path):
    m = logic_mission(tmp_path, lambda d: d.setdefault("safety", {}).update(geofence_radius_m=3.0), form_up_s=6.0)
    fakes = fakes_for(m)
    fakes[1].at(12.0, lambda v: setattr(v, "drift_m_s", np.array([4.0, 0.0, 0.0])))     # pushed north, hard
    f = fly(m, fakes, tmp_path / "run")
    o = f.outcome
    assert o.ending == Ending.SAFETY_STOP and o.reason.startswith("geofence: follower 2"), o.reason
    assert "from the leader's path (accepted: [safety] geofence_radius_m = 3)" in o.reason
    assert o.phase == Phase.LAW and _landed(f)


def test_divergence_and_saturation_each_end_the_flight(tmp_path):
    m = logic_mission(tmp_path, lambda d: d.setdefault("safety", {}).update(max_error_m=0.5, divergence_time_s=1.0),
                      form_up_s=1.0, hover_s=4.0)
    fakes = fakes_for(m)
    for v in fakes:
        v.stuck = True                          # flies no setpoint: the leader goes, the error grows
    o = fly(m, fakes, tmp_path / "run").outcome
    assert o.ending == Ending.SAFETY_STOP and "more than 0.5 m from its slot for 1 s" in o.reason, o.reason

    m = logic_mission(tmp_path, lambda d: d.setdefault("safety", {}).update(max_speed_m_s=0.2, max_saturation_s=1.0,
                                                                            max_error_m=50.0), form_up_s=4.0)
    o = fly(m, fakes_for(m), tmp_path / "run2").outcome
    assert o.ending == Ending.SAFETY_STOP and "commanded at the speed limit 0.2 m/s for 1 s" in o.reason, o.reason


@pytest.mark.parametrize("policy", ["hold", "continue"])
def test_a_pilot_taking_over_gets_no_further_command(tmp_path, policy):
    m = logic_mission(tmp_path, lambda d: d.setdefault("safety", {}).update(takeover_policy=policy), form_up_s=10.0)
    fakes = fakes_for(m)
    took = {}

    def pilot(v):
        took["t"] = v.time_s
        v.set_mode("POSCTL")

    fakes[1].at(9.0, pilot)                   # the law starts near 3 s of the vehicles' clock
    f = fly(m, fakes, tmp_path / "run")
    o = f.outcome
    assert o.taken_over == [2] and not o.completed and "taken over: follower 2 (sysid 2, POSCTL)" in o.reason
    after = [(t, c) for t, c in fakes[1].commands if t >= took["t"]]
    assert not after, after
    assert fakes[1].armed and fakes[1].mode == "POSCTL"            # still the pilot's
    assert o.landed[1] and o.landed[3]
    if policy == "hold":
        assert o.ending == Ending.SAFETY_STOP and "takeover_policy = 'hold'" in o.reason
    else:
        assert o.ending == Ending.COMPLETED           # the others flew the law phase to its end
        rec = read_records(tmp_path / "run")
        end = m.sequence.law_duration_s
        assert rec[rec.follower == 1].t_s.max() >= end - 0.05 and rec[rec.follower == 2].t_s.max() < end - 1.0


def test_a_silent_vehicle_holds_its_listeners_and_ends_the_flight(tmp_path):
    m = logic_mission(tmp_path, lambda d: d.setdefault("safety", {}).update(neighbour_timeout_s=0.5,
                                                                            vehicle_timeout_s=1.0), form_up_s=6.0)
    fakes = fakes_for(m)
    fakes[2].at(12.0, lambda v: setattr(v, "silent", True))       # follower 3: heard by 1 and 2
    f = fly(m, fakes, tmp_path / "run")
    o = f.outcome
    assert o.ending == Ending.LINK_LOST and "vehicle 3: no telemetry" in o.reason, o.reason
    assert f.flight.state.held == {0, 1}
    assert "vehicles [3] fell silent: landing not confirmed" in o.reason
    assert o.landed[1] and o.landed[2] and not o.landed[3]


def test_a_stop_request_lands_everyone_and_a_second_stops_waiting(tmp_path):
    m = logic_mission(tmp_path, form_up_s=30.0)
    fakes = fakes_for(m)

    def setup(flight, stopper):
        fakes[0].at(11.0, lambda v: stopper.request("SIGINT"))

    f = fly(m, fakes, tmp_path / "run", setup=setup)
    o = f.outcome
    assert o.ending == Ending.INTERRUPTED and o.interrupted == "SIGINT" and o.phase == Phase.LAW
    assert o.reason == "interrupted by SIGINT during law" and _landed(f)

    def twice(flight, stopper):
        flight.fleet[0].at(11.0, lambda v: stopper.request("SIGINT"))
        flight.fleet[0].at(11.5, lambda v: stopper.request("SIGINT"))

    o = fly(m, fakes_for(m), tmp_path / "run2", setup=twice).outcome
    assert "second interrupt: not waiting for vehicles [1, 2, 3]" in o.reason
    assert "the simulator stops now with them where they are" in o.reason
    o = fly(m, fakes_for(m), tmp_path / "run3", setup=twice, simulated=False).outcome
    assert "(Land was sent; PX4 lands them on its own)" in o.reason


def test_vehicles_whose_link_is_gone_are_not_asked_to_land(tmp_path):
    """The simulator ended: the flight knows its vehicles are gone, so the landing sends nothing and waits for
    nothing (it used to try offboard stop and land three times each against them)."""
    m = logic_mission(tmp_path, form_up_s=30.0)
    fakes = fakes_for(m)
    gone = {"now": False}

    def die(v):
        gone["now"] = True
        for u in fakes:
            u.silent = True

    fakes[0].at(11.0, die)
    f = fly(m, fakes, tmp_path / "run", gone=lambda: gone["now"])
    o = f.outcome
    assert o.ending == Ending.LINK_LOST and "their link is gone: landing not confirmed" in o.reason, o.reason
    late = [c for v in fakes for t, c in v.commands if t >= 11.0]
    assert not late, late
    assert o.time_to_land_s < 0.1


def test_the_indoor_sequence_arms_in_offboard_and_lands_in_offboard(tmp_path):
    def indoor(d):
        d["sequence"].update(takeoff="offboard", landing="offboard")
    m = logic_mission(tmp_path, indoor)
    f = fly(m, fakes_for(m), tmp_path / "run")
    o = f.outcome
    assert o.completed, o.reason
    assert f.flight.state.history == [Phase.PREFLIGHT, Phase.OFFBOARD, Phase.GATE, Phase.TAKEOFF, Phase.LAW,
                                      Phase.LANDING]
    names = [c for _, c in f.fakes[0].commands if not c.startswith("get ")]
    assert names == ["set_takeoff_altitude", "offboard_start", "arm"], names   # no Takeoff, Land or offboard stop
    assert _landed(f)
    assert f.flight.state.phase_before_landing == Phase.LAW      # the log's "ends in phase law", not "None"


def _event_to_setpoint_s(flown) -> dict[tuple[int, float], float | None]:
    """For every law event (follower, mission time), the time from its tick to the vehicle's set_velocity_ned call
    with its command (the fake's clock, which stamps the samples the ticks run on; it moves in 5 ms steps), None
    when the command never went out."""
    import pandas as pd

    out = {}
    for e in pd.read_csv(flown.out / "events.csv").itertuples():
        sent = [t - e.vehicle_time_s for t, sp in flown.fakes[e.follower - 1].setpoints
                if np.allclose(sp[:3], (e.cmd_north_m_s, e.cmd_east_m_s, e.cmd_down_m_s), atol=1e-12)
                and t >= e.vehicle_time_s - 1e-9]
        out[(e.follower, e.t_s)] = min(sent) if sent else None
    return out


def test_the_ground_stations_compute_delay_holds_each_events_setpoint_that_long(tmp_path):
    """Issue 22, item 2: `[sim] compute_delay_ms` is the ground station's compute latency as a model: every law
    event's setpoint reaches MAVSDK that long after its tick (30 ms, to the fake's 5 ms step; without it, at the
    tick), none is lost before the last 30 ms (then the landing's setpoints take over), the flight completes;
    with real vehicles it is not applied."""
    m0 = logic_mission(tmp_path)
    m30 = logic_mission(tmp_path, lambda d: d["sim"].update(compute_delay_ms=30.0))
    base = _event_to_setpoint_s(fly(m0, fakes_for(m0), tmp_path / "run0"))
    delayed_flight = fly(m30, fakes_for(m30), tmp_path / "run30")
    delayed = _event_to_setpoint_s(delayed_flight)
    assert delayed_flight.outcome.completed, delayed_flight.outcome.reason
    assert len(base) > 20 and len(delayed) > 20
    assert all(d is not None and abs(d) < 1e-9 for d in base.values()), base
    end_s = m30.sequence.law_duration_s
    late = {k: d for k, d in delayed.items() if k[1] <= end_s - 0.030}
    assert all(d is not None and 0.025 - 1e-9 <= d <= 0.030 + 1e-9 for d in late.values()), late
    real = fly(m30, fakes_for(m30), tmp_path / "real", simulated=False)
    assert all(d is not None and abs(d) < 1e-9 for d in _event_to_setpoint_s(real).values())


def test_a_compute_delay_out_of_range_is_refused(tmp_path):
    from etasmc_sitl.errors import ConfigError

    with pytest.raises(ConfigError, match=r"compute_delay_ms = -1.0: expected a number in \[0.0, 1000.0\]"):
        logic_mission(tmp_path, lambda d: d["sim"].update(compute_delay_ms=-1.0))
