"""Fly a mission: connect, check, take off, form up under the event-triggered law, follow the leader, land.

The composition root of the ground station: `Flight` puts the parts together for one algorithm flown once, in
one TaskGroup for the flight's lifetime (every vehicle's telemetry pumps and setpoint sender, the mocap
forwarding) and one for the law's ticks:

  sequence.py   preflight, gate, take-off, offboard (each keyed to what PX4 reports)
  ticker.py     one follower's ticks on its clock: `LawInputs` -> `FollowerLaw` -> setpoint -> tick record
  safety.py     the rules (geofence, divergence, saturation, takeover, neighbour silence, link loss), pure
  landing.py    the landing, whatever ended the flight, shielded from cancellation, under its deadline
  state.py      the phases a flight goes through (`NEXT_PHASES`) and what its parts share
  outcome.py    how it ended (`Ending`) and the record of it, the reason derived in one place
  inputs.py     where a tick's states come from: the vehicles here (`CentralInputs`); a decentralized follower
                passes its own (`onboard.MeshInputs`) and a `Coordinator` of its own (the ground station's
                "arm" and "go")

The sequence: preflight -> [offboard on the ground, indoors] -> gate -> [armable: wait for "arm"] -> takeoff ->
offboard -> [ready: wait for "go"] -> law -> landing -> done. A vehicle that leaves OFFBOARD without our command
in the law phase is taken over by its pilot: it gets no further command, and the others follow
`[safety] takeover_policy`. Signals come in through `interrupts.Stopper`: the first ends the phase that is running
and lands; a second one during the landing stops waiting for touchdown. Run records are written while flying; the
outcome always says how and in which phase the flight ended, and is handed to `FlightRun.on_change` at every
phase (the caller writes it to disk: a killed ground station still leaves one).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from typing import Protocol

from etasmc_sitl.errors import ConfigError, EtasmcError, LinkError
from etasmc_sitl.fleet import preflight as pf
from etasmc_sitl.fleet.clock import VehicleClock
from etasmc_sitl.fleet.inputs import CentralInputs, Fleet, LawInputs
from etasmc_sitl.fleet.law import FollowerLaw
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.link import logs as ulogs
from etasmc_sitl.fleet.link import mocap
from etasmc_sitl.fleet.link.mocap import MocapSource
from etasmc_sitl.fleet.link.session import NotConnected, connected
from etasmc_sitl.fleet.landing import LandingPlan, down, land_one, landing_by_px4, wait_down
from etasmc_sitl.fleet.links import telemetry_rate_hz
from etasmc_sitl.fleet.link.telemetry import NO_HEALTH_REPORT
from etasmc_sitl.fleet.links import parse_url
from etasmc_sitl.fleet.lockstep import LockstepLoop
from etasmc_sitl.fleet.modes import UNKNOWN
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.modes import piloted
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper, StopRequested
from etasmc_sitl.fleet.outcome import Ending, FlightOutcome, FlightRun, Phase, conclude
from etasmc_sitl.fleet.progress import show_progress
from etasmc_sitl.fleet.safety import SafetyStop
from etasmc_sitl.fleet.sequence import MAVSDK_SETPOINT_RATE_HZ, Sequence
from etasmc_sitl.fleet.state import FlightState
from etasmc_sitl.fleet.tasks import first_leaf, shielded
from etasmc_sitl.fleet.ticker import FollowerTicker, TickContext
from etasmc_sitl.fleet.timebase import Pace, now, wait_until
from etasmc_sitl.fleet.tuning import frozen_garbage, switch_interval
from etasmc_sitl.laws import registry

log = logging.getLogger(__name__)

JOIN_SETTLE_S = 2.0      # wall, at most, before joining lockstep: MAVSDK hands over the values it holds


class Coordinator(Protocol):
    """Whom a flight waits for before its vehicles arm, and before its law starts."""

    waits_to_arm: bool            # there is an "armable" phase
    waits_to_go: bool             # there is a "ready" phase

    async def cleared_to_arm(self) -> None: ...
    async def cleared_to_go(self) -> None: ...


class Alone:
    """The centralized ground station: nobody else to wait for (every vehicle passed its gate together)."""

    waits_to_arm = waits_to_go = False

    async def cleared_to_arm(self) -> None:
        return None

    async def cleared_to_go(self) -> None:
        return None


class Flight:
    """One algorithm flown once on the vehicles of `fleet` (follower index -> VehiclePort).

    `central` places the frames, gives the gate its positions and, unless `inputs` says otherwise, the ticks
    their states; `simulated`: the vehicles are the simulator's (the messages say so); `gone()`: their link is
    known to be dead (the simulator ended: nothing is asked of them any more); `lockstep`: the simulator's side
    channel (host, port): the flight joins its lockstep as participant `name` once its telemetry runs (on a
    fleet.lockstep.LockstepLoop), and leaves it when it ends."""

    def __init__(self, mission: Mission, algorithm: str, fleet: Fleet, recorder, *, central: CentralInputs,
                 inputs: LawInputs | None = None, coordinator: Coordinator | None = None, pace: Pace | None = None,
                 progress: bool = True, stopper: Stopper | None = None, urls: list[str] | None = None,
                 mocap_source: MocapSource | None = None, logs: bool = True, logs_timeout_s: float = 60.0,
                 simulated: bool = False, gone: Callable[[], bool] = lambda: False,
                 lockstep: tuple[str, int] | None = None, name: str = "ground",
                 on_join: Callable[[object], None] = lambda _participant: None) -> None:
        self.m, self.algorithm, self.fleet, self.rec = mission, algorithm, fleet, recorder
        self.on_join = on_join
        self.central = central
        self.inputs = inputs or central
        self.coordinator = coordinator or Alone()
        self.pace = pace or Pace(central.speed)
        self.progress, self.stopper, self.urls = progress, stopper, list(urls or [])
        self.mocap = mocap_source
        self.logs, self.logs_timeout_s = logs, logs_timeout_s
        self.simulated, self.gone = simulated, gone
        self.lockstep, self.name = lockstep, name
        self.participant = None            # our side of the lockstep, once joined
        self.state = FlightState(fleet.followers)
        self.leader = VirtualLeader(mission.sequence)
        self.telemetry_rate_hz = central.telemetry_rate_hz
        self.sequence = Sequence(mission, algorithm, fleet, self.state, central, pace=self.pace,
                                 telemetry_rate_hz=self.telemetry_rate_hz, urls=self.urls,
                                 preflight_csv=recorder.out / f"preflight-{algorithm}.csv", mocap=mocap_source)
        self.run: FlightRun | None = None
        self._frozen = contextlib.ExitStack()

    # ------------------------------------------------------------------ phases
    def enter(self, phase: Phase) -> None:
        self.state.enter(phase)
        if self.run is not None:
            self.run.outcome.phase = phase
            self.run.changed()

    async def _sequence(self, laws: dict[int, FollowerLaw], dry_run: bool) -> tuple[Ending, str]:
        seq, indoor = self.sequence, self.m.sequence.takeoff == "offboard"
        await seq.preflight()
        if indoor:
            # OFFBOARD on the ground first: PX4 judges arming in the current mode, and its boot mode (Hold)
            # needs a global position that an indoor vehicle has not got
            self.enter(Phase.OFFBOARD)
            await seq.start_offboard()
            await seq.healthy_in_offboard()
        self.enter(Phase.GATE)
        await seq.gate()
        if dry_run:
            return Ending.DRY_RUN, ("dry run: connected, every check passed, nothing armed"
                                    + (" (the vehicles were switched to OFFBOARD on the ground for it)" if indoor else ""))
        self._frozen.enter_context(frozen_garbage())        # until the flight ends (tuning.py)
        if self.coordinator.waits_to_arm:
            self.enter(Phase.ARMABLE)
            await self.coordinator.cleared_to_arm()
        self.enter(Phase.TAKEOFF)
        if indoor:
            await seq.take_off_offboard()
        else:
            await seq.take_off()
            self.enter(Phase.OFFBOARD)
            await seq.start_offboard()
        if self.coordinator.waits_to_go:
            self.enter(Phase.READY)
            await self.coordinator.cleared_to_go()
        self.enter(Phase.LAW)
        await self._law_phase(laws)
        if self.m.sequence.landing == "offboard" and not self.state.taken_over and not self.state.held:
            self.enter(Phase.LANDING)
            await self._land_offboard()
        return Ending.COMPLETED, ""

    async def _law_phase(self, laws: dict[int, FollowerLaw]) -> None:
        ctx = TickContext(self.m, self.algorithm, self.state, self.rec, self.pace, self.m.positions.source,
                          self.leader.duration_s,
                          compute_delay_s=self.m.sim.compute_delay_ms / 1000.0 if self.simulated else 0.0)
        try:
            # every vehicle heard from since offboard began, or its neighbours would take it for silent
            fresh_after = now()
            await wait_until(lambda: all(v.latest.wall_s > fresh_after for v in self.fleet), self.pace.wall(1.0),
                             "fresh telemetry from every vehicle before the law starts")
            with switch_interval():
                async with asyncio.TaskGroup() as tg:
                    shown = tg.create_task(self._progress(), name="progress")
                    try:
                        async with asyncio.TaskGroup() as laws_tg:
                            for i, law in laws.items():
                                ticker = FollowerTicker(i, law, self.inputs, self.fleet[i], ctx)
                                laws_tg.create_task(ticker.run(), name=f"law-{i + 1}")
                    finally:
                        shown.cancel()
        except* EtasmcError as eg:
            raise first_leaf(eg) from None

    async def _progress(self) -> None:
        if not self.progress:
            return
        first = self.fleet.followers[0]

        def mission_time() -> float | None:
            # on the clock the law ticks on (the mocap system's indoors, not PX4's: the two never share an epoch)
            if first not in self.state.schedules:
                return None
            t = self.inputs.newest(first)[0]
            return None if t is None or not math.isfinite(t) else t - self.state.t0_vehicle[first]

        await show_progress(self.algorithm, self.leader.duration_s, mission_time,
                            lambda t: f"{self.leader.phase(t)} events {sum(self.state.events.values())}")

    async def _land_offboard(self) -> None:
        """Indoor landing without PX4's Land mode: descend in OFFBOARD at `descent_m_s` until PX4's land detector
        reports the vehicle landed and PX4 disarms it (COM_DISARM_LAND)."""
        seq = self.m.sequence
        mine = self.state.ours()
        for i in mine:
            self.fleet[i].sender.send(0.0, 0.0, seq.descent_m_s, self.state.yaw_deg[i])
        await self.pace.within_vehicle_s(lambda: all(not self.fleet[i].latest.armed and not self.fleet[i].latest.in_air
                                                     for i in mine), list(self.fleet), self.m.safety.land_timeout_s,
                                         f"every vehicle landed and disarmed (descending at {seq.descent_m_s:g} m/s in "
                                         "OFFBOARD)", self.m.safety.vehicle_timeout_s)

    # ------------------------------------------------------------------ the landing
    async def land_everyone(self, completed: bool = False) -> str:
        """Stop offboard and land every vehicle we still command (all but the taken-over ones); wait until each
        reports landed and disarmed, and for any taken-over vehicle PX4 is landing on its own. "" when every one
        of ours came down, else what was left undone."""
        state, sm = self.state, self.m.safety
        state.landing()
        for i in state.ours():
            if piloted(self.fleet[i].latest.flight_mode):
                state.take_over(i, self.fleet[i].latest.flight_mode, self.fleet[i].sysid, sm.takeover_policy)
        mine = state.ours()
        log.log(logging.INFO if completed else logging.WARNING,           # the mission's end is no warning
                "%s flight ends in phase %s: landing every vehicle still under our command (system ids %s)",
                self.algorithm, state.phase_before_landing, [self.fleet[i].sysid for i in mine])
        plan = LandingPlan(self.m.sequence.descent_m_s if self.m.sequence.landing == "offboard" else None,
                           sm.vehicle_timeout_s / self.pace.speed + 1.0)

        async def one(i: int) -> None:
            await land_one(self.fleet[i], plan, in_offboard_before=bool(state.offboard_wall[i]),
                           yaw_deg=state.yaw_deg[i], gone=self.gone())
            state.offboard_ended(i, now())

        # each vehicle under its own deadlines, all at once: one dead link does not delay the others
        async with asyncio.TaskGroup() as tg:
            for i in mine:
                tg.create_task(one(i))
        for i in mine:
            if piloted(self.fleet[i].latest.flight_mode):
                state.take_over(i, self.fleet[i].latest.flight_mode, self.fleet[i].sysid, sm.takeover_policy)
        mine = state.ours()
        # a taken-over vehicle that PX4 lands on its own (a failsafe's Land or Descend) gets no command, but the
        # flight waits for it too, under the same deadline, so that its record ends with it on the ground
        px4_landing = [i for i in sorted(state.taken_over) if landing_by_px4(self.fleet[i])]
        note = await wait_down([self.fleet[i] for i in mine + px4_landing], self.pace, sm.land_timeout_s,
                               sm.vehicle_timeout_s, plan.silent_after_s,
                               self.stopper.second if self.stopper is not None else None,
                               simulated=self.simulated, gone=self.gone)
        for i in mine:
            if piloted(self.fleet[i].latest.flight_mode):
                state.take_over(i, self.fleet[i].latest.flight_mode, self.fleet[i].sysid, sm.takeover_policy)
        if not note and not all(down(self.fleet[i]) for i in state.ours()):
            note = "not every vehicle reported landed and disarmed"
        return note

    # ------------------------------------------------------------------ the whole flight
    async def fly(self, *, dry_run: bool = False, run: FlightRun | None = None) -> FlightOutcome:
        """The whole sequence; lands every vehicle it armed before returning, whatever ended it."""
        outcome = FlightOutcome(self.algorithm, False, "not started", phase=self.state.phase,
                                sysids={i + 1: v.sysid for i, v in self.fleet.items()},
                                clock="lockstep" if self.lockstep is not None else "realtime")
        self.run = run = run or FlightRun(outcome)
        run.outcome = outcome
        run.changed()
        t_start = time.monotonic()            # the outcome's wall_s is wall time, whatever the flight's clock
        law = registry.law(self.algorithm)
        laws = {i: FollowerLaw(law, self.m.params(self.algorithm), self.m.graph.graph, i) for i in self.fleet.followers}
        ending, detail, landing_note = Ending.ERROR, "", ""
        stopper = self.stopper
        try:
            with self._frozen:
                async with asyncio.TaskGroup() as tg:
                    background = [tg.create_task(c) for v in self.fleet for c in v.telemetry_tasks(self.lockstep is not None)]
                    background += [tg.create_task(v.sender.run(), name=f"setpoints-{v.sysid}") for v in self.fleet]
                    background += self._forwarding(tg)
                    cancelled = False
                    try:
                        await self._join_lockstep()
                        seq = self._sequence(laws, dry_run)
                        ending, detail = await (stopper.run(seq, lambda: self.state.phase) if stopper else seq)
                    except StopRequested as exc:
                        ending, detail = Ending.INTERRUPTED, str(exc)
                        outcome.interrupted = exc.signame
                    except pf.PreflightRefused as exc:
                        ending, detail = Ending.REFUSED, str(exc)
                    except SafetyStop as exc:
                        ending, detail = Ending.SAFETY_STOP, str(exc)
                    except LinkError as exc:
                        ending, detail = Ending.LINK_LOST, str(exc)
                    except EtasmcError as exc:
                        ending, detail = Ending.ERROR, str(exc)
                    except asyncio.CancelledError:
                        ending, detail, cancelled = Ending.CANCELLED, f"cancelled during {self.state.phase}", True
                        raise
                    finally:
                        outcome.phase = self.state.phase      # before the landing: where the flight ended
                        outcome.preflight_table = pf.format_table(self.sequence.checks) if self.sequence.checks else ""
                        if self.state.armed_any:
                            t_land = now()
                            landing_note = await shielded(self.land_everyone(ending == Ending.COMPLETED))
                            outcome.time_to_land_s = now() - t_land
                            # the vehicles are down: their logs, while telemetry (and mocap forwarding) still run
                            if not cancelled:
                                outcome.logs = await self._download_logs()
                        for task in background:
                            task.cancel()
                        conclude(outcome, ending, detail, landing_note=landing_note, held=dict.fromkeys(self.state.held),
                                 neighbour_timeout_s=self.m.safety.neighbour_timeout_s,
                                 taken_over={i: (self.fleet[i].sysid, mode) for i, mode in self.state.taken_over.items()})
            if stopper is not None and stopper.first.is_set() and not outcome.interrupted:
                outcome.interrupted = stopper.signame   # a signal during the landing of a finished flight
        finally:
            loop = asyncio.get_running_loop()
            if isinstance(loop, LockstepLoop):
                loop.leave_lockstep()
            self._record(outcome, t_start)
            run.changed()
        return outcome

    async def _join_lockstep(self) -> None:
        """Join the simulator's lockstep, once MAVSDK has handed over what it already holds of each vehicle (it
        does so on its own time after a subscription: before the join that is no vehicle time at all). Standing
        still at its start the simulator sends heartbeats and answers, no position: a mode and a health report
        are all there is to hold."""
        if self.lockstep is None:
            return
        with contextlib.suppress(LinkError):
            await wait_until(lambda: all(v.latest.flight_mode != UNKNOWN and v.latest.health_detail != NO_HEALTH_REPORT
                                         for v in self.fleet), JOIN_SETTLE_S, "every vehicle's first mode and health")
        loop = asyncio.get_running_loop()
        self.participant = loop.start(*self.lockstep, [parse_url(u).port for u in self.urls], self.name)
        s = self.m.sim
        # over an impaired link a sample reaches the law after its latency, and the law ticks when it comes:
        # the simulator must stop at every tick that sent anything, not only at our timers and answers
        self.participant.wake_on_data = bool(s.loss or s.latency_ms or s.jitter_ms)
        if self.mocap is not None:            # every frame the simulator sent by a stop is in before we act on it
            self.participant.watch_mocap(self.mocap)
        self.on_join(self.participant)        # e.g. a decentralized follower's middleware (fleet.mesh_stop)
        self.run.outcome.clock = "lockstep"

    def _forwarding(self, tg: asyncio.TaskGroup) -> list[asyncio.Task]:
        """With motion capture forwarded to PX4: one task per vehicle sending its body's pose."""
        mc = self.m.positions.mocap
        if self.mocap is None or mc.forward == "none":
            return []
        return [tg.create_task(mocap.forward(self.mocap, self.central.bodies[i], v.mocap, mc.forward,
                                             mc.forward_rate_hz, mc.lost_timeout_s / self.pace.speed,
                                             sysid=v.sysid),
                               name=f"mocap-{v.sysid}") for i, v in self.fleet.items()]

    def _record(self, outcome: FlightOutcome, t_start: float) -> None:
        state = self.state
        outcome.wall_s = time.monotonic() - t_start
        ended = self.participant.ended if self.participant is not None else None
        if ended is not None:
            outcome.clock = f"lockstep, then realtime from {ended['t_s']:.3f} s ({ended['reason']})"
        outcome.events = {i + 1: n for i, n in state.events.items()}
        outcome.telemetry_rate_hz = self.telemetry_rate_hz
        outcome.ticks = {i + 1: s.counts() for i, s in sorted(state.schedules.items())}
        outcome.setpoint_messages = self.setpoint_messages()
        outcome.taken_over = sorted(i + 1 for i in state.taken_over)
        outcome.landed = {i + 1: not v.latest.armed and not v.latest.in_air for i, v in self.fleet.items()}
        outcome.final = {i + 1: {"sysid": v.sysid, "armed": v.latest.armed, "in_air": v.latest.in_air,
                                 "mode": v.latest.flight_mode} for i, v in self.fleet.items()}
        self.rec.flush()

    async def _download_logs(self) -> dict[int, dict]:
        """Every vehicle's ULog after the landing, or the reason why not; never raises (bar cancellation)."""
        def none(reason: str) -> dict[int, dict]:
            return {i + 1: {"sysid": v.sysid, "path": None, "reason": reason} for i, v in self.fleet.items()}

        stopper = self.stopper
        if not self.logs:
            return none("not downloaded: --no-logs")
        if stopper is not None and stopper.first.is_set():
            return none(f"not downloaded: interrupted by {stopper.signame}")
        landed = {i + 1: not v.latest.armed and not v.latest.in_air for i, v in self.fleet.items()}
        coro = ulogs.download_all(dict(self.fleet.items()), self.rec.out, self.algorithm, self.logs_timeout_s, landed)
        try:
            return await (stopper.run(coro, Phase.LOG_DOWNLOAD) if stopper is not None else coro)
        except StopRequested as exc:
            return none(f"not downloaded: interrupted by {exc.signame} during the download")

    def setpoint_messages(self) -> dict[int, int]:
        """Setpoint messages sent: one per set_velocity_ned call plus MAVSDK's 20 Hz (wall) repetition
        while offboard was active. An estimate from the client side; the simulator counts what arrived."""
        out = {}
        t = now()
        for i, v in self.fleet.items():
            span = self.state.offboard_wall.get(i) or []
            dur = ((span[1] if len(span) == 2 and span[1] == span[1] else t) - span[0]) if span else 0.0
            out[i + 1] = int(v.setpoint_calls + MAVSDK_SETPOINT_RATE_HZ * max(dur, 0.0))
        return out


def flight_sysids(followers: list[int], sysids: list[int] | None) -> list[int]:
    """The system ids of `followers` (0-based), follower i's default i + 1; ConfigError when the count differs."""
    out = list(sysids or (f + 1 for f in followers))
    if len(out) != len(followers):
        raise ConfigError(f"{len(out)} system ids given for {len(followers)} followers")
    return out


def central_inputs(mission: Mission, fleet: Fleet, urls: list[str], speed: float,
                   mocap_source: MocapSource | None, *, lockstep: bool = False) -> CentralInputs:
    """The flight's own inputs. ODOMETRY at `links.telemetry_rate_hz`; in lockstep at the law's rate: every sample
    comes at the tick's own time there, so none is late and none needs a stand-in half a period older."""
    rate = mission.law.rate_hz if lockstep else telemetry_rate_hz(urls, len(fleet), mission.law.rate_hz,
                                                                  mission.safety.link_bytes_per_s, speed=speed)
    for v in fleet:
        v.latest.clock_track = VehicleClock(speed)
    return CentralInputs(mission, fleet, telemetry_rate_hz=rate, speed=speed, mocap=mocap_source)


async def fly_mission(mission: Mission, algorithm: str, urls: list[str], recorder, *, speed: float = 1.0,
                      sysids: list[int] | None = None, dry_run: bool = False, progress: bool = True,
                      interrupts: Interrupts | None = None, stopper: Stopper | None = None,
                      run: FlightRun | None = None, logs: bool = True, logs_timeout_s: float = 60.0,
                      tlog: bool = True, simulated: bool = False, gone: Callable[[], bool] = lambda: False,
                      lockstep: tuple[str, int] | None = None) -> FlightOutcome:
    """Connect to the vehicles at `urls`, fly `algorithm` once (follower i = the i-th of `sysids`), record into
    `recorder`: the centralized ground station. Always returns an outcome for the project's own errors;
    `run.outcome` is the same outcome, up to date, if the flight is cancelled from outside. Stop requests come
    from `stopper` (or one made here from `interrupts`). With `[positions] source = "mocap"` the mocap system of
    `positions.mocap` is connected to first (nothing is armed when it does not answer).

    With `tlog`, everything MAVSDK receives is written to `ground-ALG.tlog` in the run folder (`link/capture.py`).
    With `logs`, once the flight has ended and the vehicles are down, each vehicle's latest ULog is downloaded
    to `logs/ALG-sysidN.ulg` (`link/logs.py`, each under `logs_timeout_s`); `outcome.logs` says what became of each.

    With `lockstep` (the simulator's side channel: host, port), the flight joins the simulator's lockstep once
    connected (fleet.lockstep; this coroutine must run on a LockstepLoop): its clock is then the vehicles', so its
    `speed` is 1 whatever the simulator's."""
    followers = list(range(mission.n_followers))
    sysids = flight_sysids(followers, sysids)
    if lockstep is not None:
        speed = 1.0
    own_stopper = stopper is None
    stopper = stopper or Stopper(interrupts)
    base = FlightOutcome(algorithm, False, "", sysids={f + 1: s for f, s in zip(followers, sysids)},
                         phase=Phase.CONNECT, clock="lockstep" if lockstep is not None else "realtime")
    run = run or FlightRun(base)
    run.outcome = base
    try:
        async with connected(mission, urls, sysids, followers,
                             recorder.out / f"ground-{algorithm}.tlog" if tlog else None, stopper=stopper, speed=speed,
                             on_tlog=lambda t: setattr(run.outcome, "tlog", t), lockstep=lockstep) as conn:
            central = central_inputs(mission, conn.fleet, urls, speed, conn.mocap, lockstep=lockstep is not None)
            flight = Flight(mission, algorithm, conn.fleet, recorder, central=central, progress=progress,
                            stopper=stopper, urls=urls, mocap_source=conn.mocap, logs=logs,
                            logs_timeout_s=logs_timeout_s, simulated=simulated, gone=gone, lockstep=lockstep)
            return await flight.fly(dry_run=dry_run, run=run)
    except StopRequested as exc:
        base.interrupted = exc.signame
        conclude(base, Ending.INTERRUPTED, str(exc))
        return base
    except NotConnected as exc:
        base.phase = exc.phase
        conclude(base, Ending.REFUSED if exc.refused else Ending.LINK_LOST, str(exc))
        return base
    finally:
        if own_stopper:
            stopper.close()
