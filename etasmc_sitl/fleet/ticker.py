"""One follower's law on its clock: inputs -> `FollowerLaw` -> setpoint -> tick record, with the safety rules.

Ticks (`clock.TickSchedule`, pure), the design: follower i's law ticks at t_k = t0 + k / rate_hz of its own clock,
its vehicle's ODOMETRY stamps (time since boot; with motion capture the mocap clock), t0 the newest stamp
when the law starts; the law's dt is the time between the ticks served, records and events carry t_k as
`vehicle_time_s` and k / rate_hz as `t_s`.
  - Tick k is served as soon as a sample stamped t_k or later has arrived (less a quarter of a sample
    period: the stamps are whole microseconds, and a real PX4's jitter).
  - A sample that does not come is not waited for: when the clock, estimated as the newest stamp plus the
    time since its arrival (the ground station's clock) x the clock's rate (measured over its last samples, at
    most the speed factor), is half a sample period past t_k, the tick is served on the newest sample, if that is
    at most one sample period old: one late or lost sample costs no tick. Two missing: the tick waits for data,
    and without any for `[safety] vehicle_timeout_s` LinkError ends the flight.
  - ODOMETRY runs at twice the law's rate where the links and the ground station's budget allow
    (`links.telemetry_rate_hz`; SITL at speed 5: the law's rate), so a sample stamped at t_k is there
    however the stream is phased, and a late one is replaced by one half a period older.
  - Every follower's newest sample (its own and its neighbours') is moved to t_k by that follower's measured
    velocity (ODOMETRY's), at most two sample periods either way (`clock.extrapolate`); a neighbour's stamp is
    put on follower i's clock by the difference of the two `VehicleClock` leads (real vehicles boot at different
    times). A stale sample (a neighbour's the silence check counts; with mocap also a body unseen as long)
    is used as it is, never extrapolated; the silence hold and every other safety check are unchanged.
  - A ground station that fell behind (a sample of a later tick's time is already in when a tick is served:
    the machine stalled it, or MAVSDK handed over a burst) serves every tick in order, each on the samples of
    its own time from the vehicles' ODOMETRY history (`Latest.sample_at`), as long as it is at most
    CATCH_UP_PERIODS law periods behind its newest sample (with motion capture, whose bodies keep only their
    newest pose: within the extrapolation horizon, that pose moved back by the velocity). The law's
    integrators, adaptive gains and trigger so see the period they were designed for. The catch-up ticks run
    without yielding to the event loop and the sender keeps only the newest setpoint: one setpoint goes out,
    the newest tick's, never a late one after it; so a caught-up tick's observer is driven by the command the
    vehicle flies on meanwhile (the last on-time tick's), not by its own, which the vehicle never got. Further
    behind, the newest tick due is served and the ones between are skipped. A tick's `ground_latency_wall_s`
    runs from its own sample's arrival in the event loop (the pump's time): a tick caught up behind other work
    shows how late it was; a stall of the whole loop, which delays the pump as well, does not.

The safety rules (`safety.py`) are judged at every tick, in this order: its own position lost (a mocap body
unseen), the mission over (the task ends), the vehicle out of OFFBOARD (taken over: the policy decides), a
neighbour silent (this follower holds and its task ends), then with the tick's state the geofence, and after the
law's step the divergence and saturation watch.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet import safety
from etasmc_sitl.fleet.clock import CATCH_UP_PERIODS, TickSchedule
from etasmc_sitl.fleet.inputs import LawInputs
from etasmc_sitl.fleet.law import FollowerLaw, Tick
from etasmc_sitl.fleet.link.commands import command
from etasmc_sitl.fleet.link.port import VehiclePort
from etasmc_sitl.fleet.lockstep import DUE_S, participant
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.safety import SafetyStop, Verdict
from etasmc_sitl.fleet.state import FlightState
from etasmc_sitl.fleet.timebase import Pace, now
from etasmc_sitl.frames import paper_to_ned
from etasmc_sitl.runlog.records import K_COLUMNS

log = logging.getLogger(__name__)

SAFETY_TIMEOUT_S = 5.0


class TickEnd(Enum):
    """How a follower's tick loop ended without ending the flight."""

    MISSION_END = "the mission's law phase is over"
    TAKEN_OVER = "taken over, policy continue"
    HELD = "held: a neighbour fell silent"


@dataclass
class TickContext:
    """What a follower's ticks share with the flight."""

    mission: Mission
    algorithm: str
    state: FlightState
    recorder: object                       # runlog.flight.FlightRecorder (event(), tick())
    pace: Pace
    source: str                            # the records' position_source
    duration_s: float                      # the law phase's length (mission time)
    # the ground station's compute latency as SITL models it ([sim] compute_delay_ms): each event's setpoint is
    # handed to MAVSDK this long after its tick (a timer of the ground station's clock: vehicle time in lockstep,
    # on top of the ground station's own latency in real time); 0 with real vehicles
    compute_delay_s: float = 0.0


class FollowerTicker:
    """Follower i's tick loop on its clock (module docstring): `await ticker.run()`."""

    def __init__(self, i: int, law: FollowerLaw, inputs: LawInputs, vehicle: VehiclePort, ctx: TickContext) -> None:
        self.i, self.law, self.inputs, self.v, self.ctx = i, law, inputs, vehicle, ctx
        self.period_s = 1.0 / ctx.mission.law.rate_hz
        self.watch = safety.DivergenceWatch.of(ctx.mission.safety)
        self._delayed: list[asyncio.TimerHandle] = []      # setpoints waiting out compute_delay_s

    def _send(self, cmd_ned, yaw_deg: float) -> None:
        """An event's setpoint to the vehicle: now, or `compute_delay_s` after the tick."""
        delay = self.ctx.compute_delay_s
        if delay <= 0.0:
            self.v.sender.send(*cmd_ned, yaw_deg)
            return
        self._delayed = [h for h in self._delayed if not h.cancelled() and h.when() > now()]
        self._delayed.append(asyncio.get_running_loop().call_later(delay, self.v.sender.send, *cmd_ned, yaw_deg))

    def _drop_delayed(self) -> None:
        """The law is done with this vehicle (the end, a hold, a takeover): no late setpoint after it."""
        for h in self._delayed:
            h.cancel()
        self._delayed.clear()

    async def _wait(self, sched: TickSchedule, timeout_s: float) -> bool:
        """Until the next tick is to be served: its own sample is in (False), or it did not come in time and the
        newest one is extrapolated (True). LinkError after `timeout_s` of the ground station's clock without
        either (the vehicle, or the mocap system, fell silent)."""
        i, inputs = self.i, self.inputs
        event = inputs.new_sample(i)
        deadline = now() + timeout_s
        # in lockstep the simulator stops at the tick's own time too (it is not woken by telemetry: lockstep.py)
        loop = asyncio.get_running_loop()
        at_tick = loop.loop_time(sched.target_s()) if participant() is not None else math.inf
        while True:
            newest_s, newest_wall = inputs.newest(i)
            if newest_s is not None and sched.due(newest_s):
                return False
            t = now()
            wake = sched.wake_wall_s(newest_s, newest_wall, inputs.clock_rate(i)) if newest_s is not None else None
            if wake is not None and t >= wake - DUE_S:       # (to the lockstep clock's rounding)
                return True
            if t >= deadline - DUE_S:
                raise LinkError(inputs.silence(i, timeout_s, sched.target_s()))
            until = min(deadline, deadline if wake is None else wake)
            if at_tick > t + DUE_S:          # (not a tick time reached to the lockstep clock's rounding: a spin)
                until = min(until, at_tick)
            try:
                # (never less than the lockstep clock's rounding: a timer that close would neither run nor let
                # the clock move, and the loop would spin)
                async with asyncio.timeout(max(until - t, 2 * DUE_S)):
                    event.clear()
                    await event.wait()
            except TimeoutError:
                pass

    async def _hold(self) -> None:
        """This follower alone holds where it is: in OFFBOARD at zero velocity indoors (PX4's Hold needs a global
        position), else PX4's Hold."""
        v, ctx = self.v, self.ctx
        self._drop_delayed()
        if ctx.mission.sequence.takeoff == "offboard":
            v.sender.send(0.0, 0.0, 0.0, ctx.state.yaw_deg[self.i])
        else:
            await command(v.hold, SAFETY_TIMEOUT_S, f"vehicle {v.sysid}: hold")
        ctx.state.held.add(self.i)

    async def run(self) -> TickEnd:
        try:
            return await self._run()
        finally:
            self._drop_delayed()

    async def _run(self) -> TickEnd:
        i, v, ctx, inputs = self.i, self.v, self.ctx, self.inputs
        m, sm, state, period = ctx.mission, ctx.mission.safety, ctx.state, self.period_s
        t0, _ = inputs.newest(i)
        # behind its samples, a tick reads its own time's sample from the ODOMETRY history; the mocap bodies keep
        # only their newest pose, moved back by the velocity within the extrapolation horizon
        catch_up_s = math.nan if ctx.source == "mocap" else CATCH_UP_PERIODS * period
        sched = state.schedules[i] = TickSchedule(t0, period, inputs.sample_period_s, catch_up_s)
        state.t0_vehicle[i] = t0
        silent_s = ctx.pace.wall(sm.vehicle_timeout_s, slack_s=0.5)
        flying_rel = None          # the relative control of the last tick served on time (law.tick's input_rel)
        while True:
            late = await self._wait(sched, silent_s)
            newest_s = inputs.newest(i)[0]
            tick_wall = now()
            t_m = sched.next_k(newest_s) * period            # mission time: k periods
            lost = inputs.own_loss(i, t_m)
            if not lost.ok:
                raise LinkError(lost.detail)
            if t_m > ctx.duration_s:
                return TickEnd.MISSION_END
            taken = safety.takeover(v.latest.flight_mode)
            if not taken.ok:
                state.take_over(i, v.latest.flight_mode, v.sysid, sm.takeover_policy)
                if sm.takeover_policy == "continue":
                    return TickEnd.TAKEN_OVER
                raise SafetyStop(f"vehicle {v.sysid} (follower {i + 1}) {taken.detail} at mission time {t_m:.2f} s: "
                                 f"taken over ({self._takeover_cause()}); takeover_policy = 'hold': the others hold "
                                 "and land", Verdict.TAKEN_OVER)
            # own telemetry freshness is checked by the tick's wait; neighbours by their last position
            stale = inputs.stale_neighbours(i)
            silent = safety.neighbour_silence(stale, sm.neighbour_timeout_s)
            if not silent.ok:
                log.warning("follower %d: %s: holding", i + 1, silent.detail)
                await self._hold()
                return TickEnd.HELD
            caught_before = sched.caught_up
            k, now_v, dt = sched.take(newest_s, extrapolated=late)
            # a tick served late with later ticks already due (the schedule counted it): its command reaches the
            # vehicle only after the catch-up, so its observer is driven by what the vehicle flies on meanwhile
            catching_up = sched.caught_up > caught_before
            x0, u0 = inputs.leader(t_m)
            pos, xt = inputs.states(i, now_v, sched.horizon_s, stale, x0)
            own = inputs.own_sample(i, now_v)
            data_age_wall = tick_wall - inputs.arrival(i, own)
            fence = safety.geofence(pos[i], sm, m.sequence.leader_start, m.sequence.leader_end)
            if not fence.ok:
                raise SafetyStop(f"geofence: follower {i + 1} (sysid {v.sysid}) at ({pos[i][0]:.1f}, {pos[i][1]:.1f}, "
                                 f"{pos[i][2]:.1f}) is {fence.detail} at mission time {t_m:.2f} s", fence.verdict)
            tick = self.law.tick(xt, dt, u0, sm.max_speed_m_s, flying_rel=flying_rel if catching_up else None)
            if not catching_up:
                flying_rel = tick.input_rel
            watched = self.watch.observe(t_m, float(np.linalg.norm(xt[i])), tick.saturated)
            if not watched.ok:
                raise SafetyStop(f"divergence: follower {i + 1} (sysid {v.sysid}) {watched.detail}", watched.verdict)
            cmd = tick.cmd
            cmd_ned = paper_to_ned(cmd)
            if tick.event:
                self._send(cmd_ned, state.yaw_deg[i])
                state.events[i] += 1
                ctx.recorder.event({"algorithm": ctx.algorithm, "follower": i + 1, "sysid": v.sysid, "t_s": t_m,
                                    "vehicle_time_s": now_v, "cmd_x_m_s": cmd[0], "cmd_y_m_s": cmd[1],
                                    "cmd_z_m_s": cmd[2], "cmd_north_m_s": cmd_ned[0], "cmd_east_m_s": cmd_ned[1],
                                    "cmd_down_m_s": cmd_ned[2]})
            latency_wall = now() - tick_wall + data_age_wall
            row = tick_row(ctx.algorithm, i + 1, v.sysid, t_m, now_v, pos[i], inputs.velocity(i, own), x0, u0, xt[i],
                           tick, cmd, stale, latency_wall, ctx.source)
            row.update(inputs.shared(i, t_m, xt[i]))
            ctx.recorder.tick(row)

    def _takeover_cause(self) -> str:
        lost = self.inputs.lost_position(self.i)
        if lost:
            return f"PX4's failsafe, most likely: {lost}"
        return "its pilot, or a PX4 failsafe"


def tick_row(alg: str, f: int, sysid: int, t_m: float, now_v: float, pos, vel, x0, u0, xt, tick: Tick, cmd, stale,
             latency_wall: float, source: str) -> dict:
    """One row of records.parquet: the columns, units and frames of runlog.dictionary (docs/records.md)."""
    # vehicle_time_s: the clock the law ticked on (the vehicle's, or the mocap system's: position_source)
    r = {"algorithm": alg, "follower": f, "sysid": int(sysid), "t_s": float(t_m), "vehicle_time_s": float(now_v),
         "position_source": source}
    for stem, unit, vec in (("pos", "m", pos), ("vel", "m_s", vel), ("leader_pos", "m", x0),
                            ("leader_vel", "m_s", u0), ("xt", "m", xt), ("S", "m", tick.S), ("dh", "m_s", tick.dh),
                            ("q", "m_s", tick.q), ("ideal", "m_s", tick.ideal), ("applied", "m_s", tick.applied),
                            ("cmd", "m_s", cmd)):
        for axis, val in zip("xyz", vec):
            r[f"{stem}_{axis}_{unit}"] = float(val)
    for name, val in zip(K_COLUMNS, tick.K):
        r[name] = float(val)
    r["rho_m_s"] = tick.rho
    r["event"] = tick.event
    r["e_norm_m_s"] = tick.e_norm
    r["threshold_m_s"] = float(tick.threshold)
    r["saturated"] = tick.saturated
    r["stale_neighbours"] = len(stale)
    r["ground_latency_wall_s"] = float(latency_wall)   # position arrival -> setpoint handed to MAVSDK
    return r
