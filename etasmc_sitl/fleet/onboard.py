"""One follower's law on its own on-board computer: `etasmc-sitl follower` (a decentralized flight, issue 14).

What the paper's ground station does for every follower, done here for one, from the same parts
(`flight.Flight`): a MAVSDK link to this follower's vehicle only (connect, checks, take-off, offboard, the law's
ticks on its clock, every safety rule, landing). What it reads of the others comes over the middleware
(`etasmc_sitl.mesh`, Zenoh), through `MeshInputs`:
  - its neighbours' relative states xt_j, as they broadcast them (`[communication]`: every tick, or when their
    broadcast trigger fires, `laws.broadcast`); the law's consensus term reads the last one heard, as it is
    (no prediction), exactly as the numerical study's event mode;
  - the virtual leader's state, published by the ground station at the law's rate; the newest one is moved to
    the tick's mission time by the leader's velocity (at most LEADER_HORIZON_S: a leader flies straight
    segments, so this is exact within one);
and through `MeshCoordinator` the ground station's commands: "arm" (every follower passed its gate), "go" (every
follower ready: the law starts) and "land".
It broadcasts its own xt_i to the followers that hear it, and a status at `[mesh] status_hz` (of vehicle
time: at the speed factor in SITL), which is its neighbours' liveness: in event mode a neighbour may be quiet for
long, a silent status means it is lost. A lost neighbour is flown on at its last state for
`[safety] neighbour_timeout_s`, then this follower holds and lands (the ticks' rule); a silent leader, the same.
A killed follower process leaves its vehicle to PX4: without setpoints it fails over after COM_OF_LOSS_T
(COM_OBL_RC_ACT), as a real one would.

Between "offboard" and "law" there is one more phase, "ready": hovering in OFFBOARD, this follower sends its
state (at the status rate, from the leader's state at mission time 0) so that its neighbours have one before
their first tick, and waits for "go". Its records and events go into the shared run folder as its own files
(`FlightRecorder(name=...)`); its outcome to followers/ALG-fN.json.

In SITL the ground station passes `--lockstep HOST:PORT`: this process is then a participant of the simulator's
lockstep (`f<N>`), its event loop on the vehicles' clock like the centralized ground station's, its middleware
stepped (`mesh.bus.Mesh`: met before anything counts, publications counted, receptions held to their vehicle
time; `fleet.mesh_stop`); its speed is 1 (the clock is the vehicles').
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet.flight import Flight, central_inputs, flight_sysids
from etasmc_sitl.fleet.inputs import CentralInputs
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper, StopRequested
from etasmc_sitl.fleet.link.session import NotConnected, connected
from etasmc_sitl.fleet.link.telemetry import Sample
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.outcome import Ending, FlightOutcome, FlightRun, Phase, conclude
from etasmc_sitl.fleet.safety import OK, Judgement, SafetyStop, Verdict
from etasmc_sitl.fleet.state import FlightState
from etasmc_sitl.fleet.timebase import Pace, now, wait_until
from etasmc_sitl.impairment import Impairment
from etasmc_sitl.laws import broadcast
from etasmc_sitl.mesh import messages as msg
from etasmc_sitl.mesh.bus import Mesh

log = logging.getLogger(__name__)

LEADER_HORIZON_S = 0.5        # vehicle s: the newest leader state is moved at most this far by its velocity
MEET_TIMEOUT_S = 60.0         # wall: lockstep's start-up, every process met on the middleware (Mesh.meet)


def outcome_path(out: Path, algorithm: str, follower: int) -> Path:
    """Where follower `follower` (1-based) writes its outcome."""
    return Path(out) / "followers" / f"{algorithm}-f{follower}.json"


def recorder_name(algorithm: str, follower: int) -> str:
    return f"{algorithm}-f{follower}"


def check_decentralized(mission: Mission) -> None:
    """What a decentralized flight cannot do (yet), refused before anything starts."""
    if mission.positions.source == "mocap":
        raise ConfigError("a decentralized flight reads each follower's position from its own vehicle "
                          "([positions] source = 'px4'); with motion capture the poses would reach each on-board "
                          "computer through the ground station, which is not built: fly it centralized")
    f = mission.frame
    if f.mode == "home_offsets" and f.reference is None:
        raise ConfigError("a decentralized follower knows only its own vehicle's home: with [frame] mode = "
                          "'home_offsets' give the frame's reference (lat_deg, lon_deg, alt_amsl_m) instead of "
                          "reference_follower, or use mode = 'shared_local'")


class MeshState:
    """What this follower heard on the middleware (filled by `MeshInputs`' handlers, in the event loop)."""

    def __init__(self) -> None:
        self.xb: dict[int, np.ndarray] = {}          # neighbour -> the relative state it broadcast last
        self.alive: dict[int, float] = {}            # neighbour -> its last message's arrival (the loop's clock)
        self.leader: msg.Leader | None = None
        self.leader_at = math.nan
        self.arm = asyncio.Event()
        self.go = asyncio.Event()
        self.land = asyncio.Event()
        self.land_asked = ""


class MeshInputs:
    """`LawInputs` of one decentralized follower: its own position from its vehicle (`own`, a `CentralInputs`
    of its one vehicle), its neighbours' states and the leader from the middleware; after each tick it broadcasts
    its state when the rule says so."""

    def __init__(self, mission: Mission, me: int, own: CentralInputs, mesh: Mesh, heard: MeshState,
                 pace: Pace) -> None:
        self.m, self.me, self.own, self.mesh, self.heard, self.pace = mission, me, own, mesh, heard, pace
        self.sample_period_s = own.sample_period_s
        self.neighbours = own.neighbours
        self.delta = own.delta
        self.comm = mission.communication
        self.heard_by = bool(broadcast.listened(np.asarray(mission.graph.graph.adjacency))[me])
        self.own_xb: np.ndarray | None = None         # what this follower broadcast last in the law phase
        self.broadcasts = 0                           # states sent in the law phase (the records' `broadcast`)
        self.seq = 0
        self.t_m = math.nan                           # mission time of the last tick

    # ------------------------------------------------------------------ the middleware
    def subscribe(self) -> None:
        for kind, handler in (("state", self._on_state), ("status", self._on_status), ("leader", self._on_leader),
                              ("command", self._on_command)):
            self.mesh.subscribe(kind, handler)

    def _on_state(self, _suffix: str, payload: bytes, arrival: float) -> None:
        s = msg.State.unpack(payload)
        j = s.follower - 1
        if j in self.neighbours[self.me]:
            self.heard.xb[j] = np.array(s.xt, float)
            self.heard.alive[j] = arrival

    def _on_status(self, suffix: str, _payload: bytes, arrival: float) -> None:
        j = int(suffix) - 1
        if j in self.neighbours[self.me]:
            self.heard.alive[j] = arrival

    def _on_leader(self, _suffix: str, payload: bytes, arrival: float) -> None:
        lead = msg.Leader.unpack(payload)
        if self.heard.leader is None or lead.seq > self.heard.leader.seq:
            self.heard.leader, self.heard.leader_at = lead, arrival

    def _on_command(self, _suffix: str, payload: bytes, _arrival: float) -> None:
        c, h = msg.unpack_json(payload), self.heard
        if c.get("command") == "arm":
            h.arm.set()
        elif c.get("command") == "go":
            h.go.set()
        elif c.get("command") == "land" and not h.land_asked:
            h.land_asked = str(c.get("reason", "")) or "no reason given"
            h.land.set()
            log.warning("follower %d: the ground station asks to land (%s)", self.me + 1, h.land_asked)

    def send_state(self, t_m: float, xt_i: np.ndarray) -> None:
        self.seq += 1
        self.mesh.publish("state", msg.State(self.me + 1, self.seq, msg.now_ns(), float(t_m),
                                             tuple(float(v) for v in xt_i)).pack(), str(self.me + 1))

    # ------------------------------------------------------------------ LawInputs
    def newest(self, i: int):
        return self.own.newest(i)

    def clock_rate(self, i: int) -> float:
        return self.own.clock_rate(i)

    def new_sample(self, i: int):
        return self.own.new_sample(i)

    def silence(self, i: int, timeout_s: float, t_s: float) -> str:
        return self.own.silence(i, timeout_s, t_s)

    def own_loss(self, i: int, t_m: float) -> Judgement:
        return self.own.own_loss(i, t_m)

    def lost_position(self, i: int) -> str | None:
        return self.own.lost_position(i)

    def stale_neighbours(self, i: int) -> dict[int, float]:
        """A neighbour's last message (a state or a status) is its liveness, and two status periods plus 0.2 s of
        wall time its limit."""
        limit = 2.0 / self.m.mesh.status_hz + 0.2 * self.pace.speed
        t = now()
        ages = {j: (t - self.heard.alive.get(j, -math.inf)) * self.pace.speed for j in self.neighbours[i]}
        return {j: a for j, a in ages.items() if a > limit}

    def leader(self, t_m: float) -> tuple[np.ndarray, np.ndarray]:
        lead = self.heard.leader
        if lead is None:
            raise LinkError("no state of the virtual leader from the ground station")
        age_s = (now() - self.heard.leader_at) * self.pace.speed
        silent = leader_silence(age_s, self.m.safety.neighbour_timeout_s)
        if not silent.ok:
            raise SafetyStop(f"the virtual leader (the ground station) {silent.detail} at mission time {t_m:.2f} s: "
                             "holding and landing", silent.verdict)
        u0 = np.array(lead.u0)
        dt = min(max(t_m - lead.t_s, -LEADER_HORIZON_S), LEADER_HORIZON_S)
        return np.array(lead.x0) + u0 * dt, u0

    def states(self, i: int, t_s: float, horizon_s: float, stale: Mapping[int, float],
               x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Its own position moved to t_s, its neighbours' last broadcasts as they are; the law reads no other row
        (zero)."""
        pos = self.own.tick_positions(i, t_s, horizon_s, stale)
        xt = np.zeros_like(pos)
        xt[i] = pos[i] - x0 + self.delta[i]
        for j in self.neighbours[i]:
            xt[j] = self.heard.xb[j]
        return pos, xt

    def own_sample(self, i: int, t_s: float) -> Sample | None:
        return self.own.own_sample(i, t_s)

    def arrival(self, i: int, own: Sample | None) -> float:
        return self.own.arrival(i, own)

    def velocity(self, i: int, own: Sample | None) -> np.ndarray:
        return self.own.velocity(i, own)

    def shared(self, i: int, t_m: float, xt_i: np.ndarray) -> dict:
        """Broadcast xt_i when the rule says so (continuous: every tick; event: laws.broadcast.due), to the
        followers that hear it (none: nothing is sent)."""
        self.t_m = t_m
        sent = self.own_xb is not None
        xb = self.own_xb if sent else xt_i
        thr = float(self.comm.threshold_m(t_m))
        send = self.heard_by and (not self.comm.event or bool(broadcast.due(xt_i[None], xb[None], np.array([sent]),
                                                                            thr)[0]))
        if send:
            self.send_state(t_m, xt_i)
            self.own_xb = np.array(xt_i, float)
            self.broadcasts += 1
        return {"broadcast": send}


def leader_silence(age_s: float, timeout_s: float) -> Judgement:
    """The leader's last state `age_s` old (vehicle s): silent past [safety] neighbour_timeout_s."""
    if age_s > timeout_s:
        return Judgement(Verdict.NEIGHBOUR_SILENT, f"silent for {age_s:.2f} s, more than [safety] "
                                                   f"neighbour_timeout_s = {timeout_s:g}")
    return OK


class MeshCoordinator:
    """The ground station's say, over the middleware: "arm" after every follower passed its gate, "go" once every
    follower is ready; while ready, this follower sends its state so that its neighbours have one."""

    waits_to_arm = waits_to_go = True

    def __init__(self, mission: Mission, inputs: MeshInputs, pace: Pace) -> None:
        self.m, self.inputs, self.pace = mission, inputs, pace

    async def cleared_to_arm(self) -> None:
        sm = self.m.safety
        await wait_until(lambda: self.inputs.heard.arm.is_set(), sm.connect_timeout_s + self.pace.wall(sm.takeoff_timeout_s),
                         "the ground station's arm (every follower passed its pre-arm checks)")

    async def _ready_states(self) -> None:
        """While waiting for "go": this follower's state at mission time 0, at the status rate."""
        period = 1.0 / (self.m.mesh.status_hz * self.pace.speed)
        inp = self.inputs
        while True:
            if inp.heard.leader is not None and inp.heard_by:
                x0 = np.array(inp.heard.leader.x0)
                inp.send_state(0.0, inp.own.paper_positions()[inp.me] - x0 + inp.delta[inp.me])
            await asyncio.sleep(period)

    async def cleared_to_go(self) -> None:
        sm, inp = self.m.safety, self.inputs
        async with asyncio.TaskGroup() as tg:
            sending = tg.create_task(self._ready_states(), name="ready-states")
            try:
                await wait_until(lambda: inp.heard.go.is_set(), self.pace.wall(sm.takeoff_timeout_s) + sm.connect_timeout_s,
                                 "the ground station's go (every follower ready)")
                need = inp.neighbours[inp.me]
                await wait_until(lambda: all(j in inp.heard.xb for j in need), self.pace.wall(sm.neighbour_timeout_s, 1.0),
                                 f"a state from every neighbour ({', '.join(str(j + 1) for j in need)})")
            finally:
                sending.cancel()


class StatusSender:
    """This follower's status on the middleware at `[mesh] status_hz` of vehicle time: its neighbours' liveness,
    and what the ground station watches."""

    def __init__(self, mission: Mission, inputs: MeshInputs, state: FlightState, vehicle, pace: Pace) -> None:
        self.m, self.inputs, self.state, self.v, self.pace = mission, inputs, state, vehicle, pace
        self.seq = 0

    def publish(self, phase: Phase | None = None) -> None:
        lt, me = self.v.latest, self.inputs.me
        self.seq += 1
        self.inputs.mesh.publish("status", msg.Status(me + 1, self.seq, msg.now_ns(), self.inputs.t_m,
                                                      phase or self.state.phase, lt.flight_mode, bool(lt.armed),
                                                      bool(lt.in_air), self.state.events[me],
                                                      self.inputs.broadcasts).pack(), str(me + 1))

    async def run(self) -> None:
        period = 1.0 / (self.m.mesh.status_hz * self.pace.speed)
        while True:
            self.publish()
            self.inputs.mesh.note_peers()
            await asyncio.sleep(period)


# ---------------------------------------------------------------------- the process
def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.fleet.links import parse_url
    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.laws import registry
    from etasmc_sitl.runlog.flight import FlightRecorder

    mission = load_mission(args.mission)
    check_decentralized(mission)
    registry.check(args.algorithm, "--algorithm")
    if not 1 <= args.follower <= mission.n_followers:
        raise ConfigError(f"--follower {args.follower}: the mission has followers 1..{mission.n_followers}")
    parse_url(args.connect)
    f = args.follower
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    path = outcome_path(out, args.algorithm, f)
    path.parent.mkdir(exist_ok=True)

    def write(outcome: FlightOutcome) -> None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(outcome.as_json(), indent=2))
        tmp.replace(path)

    from etasmc_sitl.fleet.lockstep import run as run_loop

    side = lockstep_address(args.lockstep)
    with Interrupts() as intr, FlightRecorder(out, name=recorder_name(args.algorithm, f)) as rec:
        outcome = run_loop(_fly(mission, args, rec, intr, side), lockstep_on=side is not None)
    write(outcome)
    print(f"follower {f} ({args.algorithm}): {outcome.reason} (ended in {outcome.phase})", file=sys.stderr)
    if intr.requested:
        return intr.exit_code
    return 2 if outcome.refused else 0 if outcome.completed else 1


def lockstep_address(arg: str | None) -> tuple[str, int] | None:
    """`--lockstep HOST:PORT` as (host, port); None without it."""
    if arg is None:
        return None
    host, _, port = arg.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--lockstep {arg!r}: expected HOST:PORT, the simulator's lockstep side channel "
                          "(e.g. 127.0.0.1:20100)")
    return host, int(port)


def participant_names(n_followers: int) -> list[str]:
    """The lockstep participants of a decentralized flight: its ground station and every follower."""
    return ["ground", *(participant_name(f) for f in range(1, n_followers + 1))]


def participant_name(follower: int) -> str:
    return f"f{follower}"


async def _fly(mission: Mission, args: argparse.Namespace, rec, intr: Interrupts,
               side: tuple[str, int] | None = None) -> FlightOutcome:
    m = mission.mesh
    impairment = Impairment(m.loss, m.latency_ms / 1e3, m.jitter_ms / 1e3, m.seed + args.follower)
    stopper = Stopper(intr)
    me = args.follower - 1
    alg = args.algorithm
    sysids = flight_sysids([me], [args.sysid or args.follower])
    outcome = FlightOutcome(alg, False, "", phase=Phase.MIDDLEWARE, sysids={me + 1: sysids[0]})
    run = FlightRun(outcome)
    speed = 1.0 if side is not None else args.speed      # in lockstep the clock is the vehicles'
    pace = Pace(speed)
    heard = MeshState()
    name = participant_name(args.follower)
    try:
        async with Mesh(args.run, args.listen, args.peer, impairment=impairment, name=name,
                        stepped=side is not None) as mesh:
            if side is not None:     # before anything counts, every process's subscriber reaches every other
                await stopper.run(mesh.meet(participant_names(mission.n_followers), MEET_TIMEOUT_S),
                                  Phase.MIDDLEWARE)
            outcome.phase = Phase.CONNECT
            tlog = None if args.no_tlog else rec.out / f"onboard-{alg}-f{args.follower}.tlog"
            async with connected(mission, [args.connect], sysids, [me], tlog, stopper=stopper, speed=speed,
                                 on_tlog=lambda t: setattr(run.outcome, "tlog", t), lockstep=side) as conn:
                own = central_inputs(mission, conn.fleet, [args.connect], speed, None, lockstep=side is not None)
                inputs = MeshInputs(mission, me, own, mesh, heard, pace)
                inputs.subscribe()
                flight = Flight(mission, alg, conn.fleet, rec, central=own, inputs=inputs,
                                coordinator=MeshCoordinator(mission, inputs, pace), pace=pace, progress=False,
                                stopper=stopper, urls=[args.connect], logs=not args.no_logs, lockstep=side,
                                name=name, on_join=lambda p: p.watch_mesh(mesh))
                statuses = StatusSender(mission, inputs, flight.state, conn.fleet[me], pace)
                async with asyncio.TaskGroup() as tg:
                    beside = [tg.create_task(statuses.run(), name="status"),
                              tg.create_task(_land_when_asked(heard, stopper), name="land-command")]
                    try:
                        outcome = await flight.fly(run=run)
                    finally:
                        for task in beside:
                            task.cancel()
                statuses.publish(Phase.DONE)
                outcome.broadcasts = {me + 1: inputs.broadcasts}
                # the most direct peers it had while it flew (after landing the others may be gone)
                outcome.mesh = {me + 1: mesh.counts() | {"peers": max(mesh.note_peers(), mesh.most_peers)}}
                return outcome
    except NotConnected as exc:
        outcome.phase = exc.phase
        conclude(outcome, Ending.REFUSED if exc.refused else Ending.LINK_LOST, str(exc))
    except StopRequested as exc:
        outcome.interrupted = exc.signame
        conclude(outcome, Ending.INTERRUPTED, str(exc))
    except LinkError as exc:
        conclude(outcome, Ending.LINK_LOST, str(exc))
    finally:
        stopper.close()
    return outcome


async def _land_when_asked(heard: MeshState, stopper: Stopper) -> None:
    """The ground station's "land" is a stop request, as a signal is (its reason in the request's name)."""
    await heard.land.wait()
    stopper.request("the ground station's land command", f"the ground station asked to land: {heard.land_asked}")
