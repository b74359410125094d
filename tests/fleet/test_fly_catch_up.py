"""End to end: a ground station that stalls mid-flight catches up tick by tick (issue 11, item 6).

The simulator (kinematic vehicles behind the PX4 shim) flies the calm paper mission at speed 1 through real
MAVSDK; at a known phase (follower 1's 150th law tick) the ground station's event loop is blocked for
STALL_S of wall time, as a shared machine's CPU steal or a long garbage collection would. The samples of
those 60 ms then arrive together. Every follower serves each of the ticks it missed, in
order, on its own time's samples (the ODOMETRY history), instead of jumping to the newest: no tick is
skipped around the stall, the outcome counts the ticks caught up, and their positions are the vehicle's at
their own times, not the newest sample's. (Their `ground_latency_wall_s` does not show this stall: it runs
from the sample's arrival in the event loop, which the stall delayed as well.)"""

from __future__ import annotations

import time

import numpy as np
import pytest

from etasmc_sitl.fleet import law as fleet_law
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.clock import CATCH_UP_PERIODS
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records
from fly_helpers import edited_mission

SPEED = 1.0
STALL_AT_TICK = 150
STALL_S = 0.06          # three law periods: well within CATCH_UP_PERIODS, with the other followers' catch-up


def _short(d: dict) -> None:
    d["sim"]["aircraft"] = "kinematic"
    d["sequence"].update(form_up_s=5.0, hover_s=1.0)


@pytest.mark.timeout(180)
def test_a_stalled_ground_station_catches_up_every_tick_in_order(tmp_path, monkeypatch):
    mission = load_mission(edited_mission(tmp_path, _short))
    period = 1.0 / mission.law.rate_hz
    assert STALL_S * SPEED < 0.5 * CATCH_UP_PERIODS * period     # room for the other followers' catch-up
    calls = {"n": 0, "stalled_at": None}
    tick = fleet_law.FollowerLaw.tick

    def stalling_tick(self, *args, **kwargs):
        if self.index == 0:
            calls["n"] += 1
            if calls["n"] == STALL_AT_TICK:
                calls["stalled_at"] = time.monotonic()
                time.sleep(STALL_S)            # the event loop blocked: the fault this test is about
        return tick(self, *args, **kwargs)

    monkeypatch.setattr(fleet_law.FollowerLaw, "tick", stalling_tick)
    result = fly_all(mission, ["alg37"], tmp_path / "run", speed=SPEED, progress=False, logs=False, tlog=False,
                     lockstep=False)      # a stall in real time: what lockstep does away with
    (o,) = result.outcomes
    assert o.completed, o.reason
    assert calls["stalled_at"] is not None
    rec = read_records(tmp_path / "run")
    stall_k = STALL_AT_TICK - 1                       # follower 1's 150th tick is k = 149 (none skipped before)
    for f, g in rec.groupby("follower"):
        k = np.round((g["vehicle_time_s"].to_numpy() - g["vehicle_time_s"].iloc[0]) / period).astype(int)
        window = (k >= stall_k - 5) & (k <= stall_k + 15)
        kw = k[window]
        # every tick around the stall served, once, in order
        assert list(kw) == list(range(kw[0], kw[0] + len(kw))) and len(kw) == 21, (f, list(kw))
        # caught up: at least one tick served after a later tick's sample was in (how many depends on how many of
        # the stall's samples the simulator, itself on a loaded machine, sent meanwhile: 1 of 3 on one CI run)
        assert o.ticks[f]["caught_up"] >= 1, (f, o.ticks[f])
        # its position is the vehicle's at its own time (a smooth path), not the newest sample's (a step)
        pos = g[["pos_x_m", "pos_y_m", "pos_z_m"]].to_numpy()[window]
        t = kw * period
        fit = np.polynomial.polynomial.polyfit(t, pos, 2)
        resid = pos - np.polynomial.polynomial.polyval(t, fit).T
        moved = np.linalg.norm(pos[-1] - pos[0])
        assert np.abs(resid).max() < max(0.1 * moved, 2e-3), (f, moved, np.abs(resid).max())
