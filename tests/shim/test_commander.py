"""PX4's commander on its own: no MAVLink, a kinematic vehicle, parameters from a dict, events read back."""

from __future__ import annotations

import pytest

from etasmc_sitl.plant.interface import Guidance, Setpoint
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim.battery import SimulatedBattery
from etasmc_sitl.shim.commander import (HEALTH_FAILURES_TEXT, Commander, Notice, Outcome, Sensor, Severity,
                                        StateReport)
from etasmc_sitl.shim.modes import FlightMode, LandedState

TICK_S = 0.01
PARAMS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0,
          "MIS_TAKEOFF_ALT": 1.0, "NAV_MC_ALT_RAD": 0.05}


class Rig:
    def __init__(self, **params: float) -> None:
        self.params = {**PARAMS, **params}
        self.vehicle = KinematicVehicle()
        self.battery = SimulatedBattery()
        st = self.vehicle.state()
        self.c = Commander(self.vehicle, st, param=self.params.__getitem__, battery=self.battery,
                           home_down_m=st.pos_ned_m[2], boot_s=st.time_s)
        self.wall_s = 0.0

    def run(self, seconds: float, every_tick=None) -> list:
        events = []
        for _ in range(round(seconds / TICK_S)):
            if every_tick is not None:
                every_tick()
            self.vehicle.advance(TICK_S)
            self.wall_s += TICK_S
            self.c.observe(self.vehicle.state())
            self.c.update(self.wall_s)
            events += self.c.drain_events()
        return events

    def hover(self) -> None:
        assert self.c.arm().outcome is Outcome.ACCEPTED
        assert self.c.takeoff(1.0).outcome is Outcome.ACCEPTED
        self.run(5.0)
        assert self.c.mode is FlightMode.AUTO_LOITER and not self.vehicle.state().landed
        self.c.drain_events()


def texts(events) -> list[str]:
    return [e.text for e in events if isinstance(e, Notice)]


def test_boots_in_hold_disarmed_and_arming_reports_in_order():
    r = Rig()
    assert r.c.mode is FlightMode.AUTO_LOITER and not r.c.state.armed
    assert r.c.preflight_failures() == [] and r.c.landed_state() is LandedState.ON_GROUND
    assert r.c.arm().outcome is Outcome.ACCEPTED
    events = r.c.drain_events()
    assert events[0] == Notice(Severity.INFO, "Armed by external command")
    assert isinstance(events[1], StateReport) and events[1].state.armed and events[1].mode is FlightMode.AUTO_LOITER
    assert r.c.state.armed and r.c.state.guidance is Guidance.GROUND      # the state follows its own actions
    assert r.c.arm().outcome is Outcome.ACCEPTED and r.c.drain_events() == []


def test_health_failures_deny_arming_with_px4s_words_unless_forced():
    r = Rig()
    r.c.inject_failure(Sensor.GPS)
    r.battery.forced_empty = True
    r.battery.update(0.0, False, 60.0, 50.0)
    assert r.c.arm().outcome is Outcome.DENIED
    assert r.c.drain_events() == [Notice(Severity.CRITICAL, "Preflight Fail: gps sensor unhealthy"),
                                  Notice(Severity.CRITICAL, "Low battery level"),
                                  Notice(Severity.CRITICAL, HEALTH_FAILURES_TEXT)]
    assert not r.c.healthy() and not r.vehicle.state().armed
    assert r.c.arm(force=True).outcome is Outcome.ACCEPTED and r.vehicle.state().armed


def test_takeoff_then_hold_at_its_height_and_disarm_only_on_the_ground():
    r = Rig()
    assert r.c.takeoff(0.0) == r.c.takeoff(-1.0)
    assert r.c.takeoff(0.0).text == "Takeoff denied: MIS_TAKEOFF_ALT is 0"
    r.c.arm()
    r.c.takeoff(1.0)
    assert r.c.mode is FlightMode.AUTO_TAKEOFF and r.vehicle.state().guidance is Guidance.TAKEOFF
    events = r.run(5.0)
    assert "Takeoff complete, holding" in texts(events) and r.c.mode is FlightMode.AUTO_LOITER
    assert r.c.height_m() == pytest.approx(1.0, abs=0.06) and r.c.landed_state() is LandedState.IN_AIR
    reply = r.c.disarm()
    assert (reply.outcome, reply.text) == (Outcome.DENIED, "Disarming denied: not landed")
    assert r.c.disarm(force=True).outcome is Outcome.ACCEPTED and not r.vehicle.state().armed
    assert "Disarmed (external command)" in texts(r.c.drain_events())


def test_offboard_entry_needs_a_recent_setpoint_and_setpoints_reach_the_vehicle_in_offboard_only():
    r = Rig()
    r.hover()
    reply = r.c.request_mode(FlightMode.OFFBOARD)
    assert (reply.outcome, reply.text) == (Outcome.TEMPORARILY_REJECTED,
                                           "Switching to Offboard is currently not available")
    r.c.offboard_setpoint(Setpoint(vel_ned_m_s=(1.0, 0.0, 0.0)), wall_s=r.wall_s)
    assert r.vehicle.state().guidance is Guidance.HOLD                    # not in offboard yet
    assert r.c.offboard_available() and r.c.request_mode(FlightMode.OFFBOARD).outcome is Outcome.ACCEPTED
    assert r.vehicle.state().guidance is Guidance.OFFBOARD
    r.run(2.0, every_tick=lambda: r.c.offboard_setpoint(Setpoint(vel_ned_m_s=(1.0, 0.0, 0.0)), wall_s=r.wall_s))
    assert r.vehicle.state().vel_ned_m_s[0] == pytest.approx(1.0, abs=0.01)
    assert r.c.request_mode(FlightMode.POSCTL).text == "Switching to POSCTL is currently not available"


@pytest.mark.parametrize("action, mode, guidance", [(5, FlightMode.AUTO_LOITER, Guidance.HOLD),
                                                    (4, FlightMode.AUTO_LAND, Guidance.LAND),
                                                    (7, FlightMode.AUTO_LOITER, Guidance.IDLE)])
def test_offboard_loss_failsafe_after_com_of_loss_t(action, mode, guidance):
    r = Rig(COM_OF_LOSS_T=0.5, COM_OBL_RC_ACT=action)
    r.hover()
    r.c.offboard_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0)), wall_s=r.wall_s)
    r.c.request_mode(FlightMode.OFFBOARD)
    last = r.vehicle.time_s
    events = []
    while r.c.mode is FlightMode.OFFBOARD:
        events += r.run(TICK_S)
    assert 0.5 < r.c.state.time_s - last <= 0.5 + TICK_S + 1e-9
    assert r.c.mode is mode and r.vehicle.state().guidance is guidance
    assert texts(events)[0].startswith("Failsafe: offboard signal lost")
    (loss,) = r.c.offboard_losses
    assert loss["since_setpoint_s"] == pytest.approx(0.51, abs=TICK_S) and set(loss) == {
        "time_s", "since_setpoint_s", "since_setpoint_wall_s"}


def test_auto_disarm_without_takeoff_and_after_landing():
    r = Rig(COM_DISARM_PRFLT=1.0)
    r.c.arm()
    events = r.run(1.2)
    assert "Disarmed (auto-disarm: no takeoff)" in texts(events) and not r.c.state.armed
    r = Rig(COM_DISARM_LAND=0.5)
    r.hover()
    assert r.c.land().outcome is Outcome.ACCEPTED and r.c.landed_state() is LandedState.LANDING
    events = r.run(4.0)
    assert "Disarmed (auto-disarm after landing)" in texts(events) and not r.c.state.armed


def test_modes_chosen_while_disarmed_take_over_when_arming():
    r = Rig()
    assert r.c.request_mode(FlightMode.AUTO_TAKEOFF).outcome is Outcome.ACCEPTED
    assert r.vehicle.state().guidance is Guidance.IDLE                    # nothing flies disarmed
    r.c.arm()
    assert r.vehicle.state().guidance is Guidance.TAKEOFF
    r.run(5.0)
    assert r.c.mode is FlightMode.AUTO_LOITER


def test_a_plant_refusing_an_action_still_leaves_the_state_fresh():
    r = Rig()
    r.c.arm()
    r.params["MIS_TAKEOFF_ALT"] = 0.0
    with pytest.raises(Exception, match="takeoff_alt_m"):
        r.c.request_mode(FlightMode.AUTO_TAKEOFF)          # the plant refuses a height of 0
    assert r.c.state == r.vehicle.state()
