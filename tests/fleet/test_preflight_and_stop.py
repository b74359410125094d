"""The pre-arm checks of one vehicle from what it reported (no link needed), and the stop requests that
signals become (a phase is cancelled and named; the second request is told apart from the first)."""

from __future__ import annotations

import asyncio
import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.fleet import preflight as pf
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper, StopRequested
from etasmc_sitl.fleet.links import link_budgets
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.link.telemetry import Latest
from etasmc_sitl.fleet.link.vehicles import VehicleLink

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
GOOD_PARAMS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "MPC_XY_VEL_MAX": 12.0, "COM_DISARM_LAND": 2.0,
               "MIS_TAKEOFF_ALT": 0.5}


def _link(**latest) -> VehicleLink:
    lt = Latest(health_ok=True, health_detail="ok", battery_percent=100.0, flight_mode="HOLD")
    for k, v in latest.items():
        setattr(lt, k, v)
    return VehicleLink(7, None, None, None, None, latest=lt)


def _check(position=None, params=None, link=None, **latest) -> pf.VehicleCheck:
    m = load_mission(MISSIONS / "paper_experiment_nowind.toml")
    slot = np.array(m.sequence.leader_start[:2]) - np.array(m.formation.delta[1][:2])     # follower 2
    pos = np.array([slot[0], slot[1], 0.0]) if position is None else np.asarray(position, float)
    return pf.check_vehicle(m, 1, _link(**latest), pos, dict(GOOD_PARAMS, **(params or {})), [], link)


def test_a_vehicle_on_its_mark_passes():
    c = _check()
    assert c.ok, c.problems
    assert (c.follower, c.sysid, c.distance_to_slot_m) == (2, 7, 0.0)


@pytest.mark.parametrize("kw, problem", [
    ({"position": (-2.5 + 3.5, 0.75, 0.0)}, "3.5 m from its slot (-2.50, 0.75)"),
    ({"battery_percent": 12.0}, "battery 12 % (accepted: >= [safety] min_battery_percent = 30 %)"),
    ({"battery_percent": math.nan}, "battery nan %"),
    ({"armed": True}, "already armed"),
    ({"in_air": True}, "already in the air"),
    ({"health_ok": False}, "not healthy"),
    ({"params": {"COM_OBL_RC_ACT": 6}}, "COM_OBL_RC_ACT = 6 (Terminate): a lost link would drop the vehicle"),
    ({"params": {"COM_OF_LOSS_T": 5.0}}, "COM_OF_LOSS_T = 5 s: accepted (0.15, 2] s"),
    ({"params": {"COM_OF_LOSS_T": 0.1}}, "COM_OF_LOSS_T = 0.1 s"),
    ({"params": {"MPC_XY_VEL_MAX": 2.0}}, "MPC_XY_VEL_MAX = 2 m/s is below [safety] max_speed_m_s = 3"),
    ({"params": {"COM_DISARM_LAND": -1.0}}, "COM_DISARM_LAND = -1: PX4 would not disarm after landing"),
    ({"params": {"MIS_TAKEOFF_ALT": 2.5}}, "MIS_TAKEOFF_ALT = 2.5 m, the mission takes off to 0.5 m"),
    ({"link": link_budgets(["serial:///dev/null:57600"], 3, 50.0)[0]}, "the telemetry the law needs does not fit"),
])
def test_each_problem_is_named(kw, problem):
    c = _check(**kw)
    assert not c.ok
    assert any(problem in p for p in c.problems), c.problems


def test_the_table_lists_every_vehicle_and_its_problems():
    checks = [_check(), _check(battery_percent=10.0)]
    text = pf.format_table(checks)
    lines = text.splitlines()
    assert lines[0].split()[:3] == ["follower", "sysid", "x"]
    assert lines[1].split()[-1] == "ok" and lines[2].split()[-2:] == ["1", "problem(s)"]
    assert "follower 2 (sysid 7): battery 10 %" in text


def test_stop_requests_cancel_the_running_phase_and_name_it():
    async def scenario():
        stopper = Stopper()
        phase = ["takeoff"]

        async def long_phase():
            await asyncio.sleep(3600)

        async def later():
            await asyncio.sleep(0)
            phase[0] = "law"
            stopper.request("SIGINT")

        asyncio.get_running_loop().call_soon(lambda: asyncio.ensure_future(later()))
        with pytest.raises(StopRequested, match="interrupted by SIGINT during law"):
            await stopper.run(long_phase(), lambda: phase[0])
        assert stopper.first.is_set() and not stopper.second.is_set()
        # once stopped, a new phase does not even start
        with pytest.raises(StopRequested):
            await stopper.run(long_phase(), "landing")
        stopper.request("SIGINT")
        assert stopper.second.is_set()
        assert await Stopper().run(asyncio.sleep(0, result=42), "x") == 42

    asyncio.run(scenario())


def test_interrupts_turn_signals_into_requests_and_restore_the_handlers():
    before = signal.getsignal(signal.SIGTERM)

    async def scenario(intr: Interrupts):
        stopper = Stopper(intr)
        os.kill(os.getpid(), signal.SIGTERM)            # delivered to this (main) thread's handler
        await asyncio.wait_for(stopper.first.wait(), 10)
        stopper.close()
        return stopper.signame

    with Interrupts() as intr:
        assert asyncio.run(scenario(intr)) == "SIGTERM"
        assert intr.exit_code == 143 and intr.first is signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before
