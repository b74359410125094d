"""One follower's law on its own on-board computer: `etasmc-sitl follower` (a decentralized flight, issue 14).

What the paper's ground station does for every follower, done here for one: a MAVSDK link to this follower's
vehicle only (connect, checks, take-off, offboard, the law's ticks on its clock, every safety rule of `Flight`,
landing). What it reads of the others comes over the middleware (`etasmc_sitl.mesh`, Zenoh):
  - its neighbours' relative states xt_j, as they broadcast them (`[communication]`: every tick, or when their
    broadcast trigger fires, `laws.broadcast`); the law's consensus term reads the last one heard, as it is
    (no prediction), exactly as the numerical study's event mode;
  - the virtual leader's state, published by the ground station at the law's rate; the newest one is moved to
    the tick's mission time by the leader's velocity (at most LEADER_HORIZON_S: a leader flies straight
    segments, so this is exact within one);
  - the ground station's commands: "go" (every follower ready: the law starts) and "land".
It broadcasts its own xt_i to the followers that hear it, and a status at `[mesh] status_hz` (of vehicle
time: at the speed factor in SITL), which
is its neighbours' liveness: in event mode a neighbour may be quiet for long, a silent status means it is lost.
A lost neighbour is flown on at its last state for `[safety] neighbour_timeout_s`, then this follower holds
and lands (`Flight`'s rule); a silent leader, the same. A killed follower process leaves its vehicle to PX4:
without setpoints it fails over after COM_OF_LOSS_T (COM_OBL_RC_ACT), as a real one would.

Between "offboard" and "law" there is one more phase, "ready": hovering in OFFBOARD, this follower sends its
state (at the status rate, from the leader's state at mission time 0) so that its neighbours have one before
their first tick, and waits for "go". Its records and events go into the shared run folder as its own files
(`FlightRecorder(name=...)`); its outcome to followers/ALG-fN.json.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet import vehicles as vh
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.runner import Flight, FlightOutcome, FlightRun, SafetyStop, fly_mission
from etasmc_sitl.laws import broadcast
from etasmc_sitl.mesh import messages as msg
from etasmc_sitl.impairment import Impairment
from etasmc_sitl.mesh.bus import Mesh

log = logging.getLogger(__name__)

LEADER_HORIZON_S = 0.5        # vehicle s: the newest leader state is moved at most this far by its velocity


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


class OnboardFlight(Flight):
    """`Flight` for the one follower of `links`, its neighbours and leader read from `mesh`."""

    def __init__(self, mission: Mission, algorithm: str, links, recorder, *, mesh: Mesh, **kw) -> None:
        super().__init__(mission, algorithm, links, recorder, **kw)
        if len(self.links) != 1:
            raise ConfigError(f"an on-board flight flies one vehicle, got {len(self.links)}")
        (self.me,) = self.links.followers
        self.mesh = mesh
        self.comm = mission.communication
        self.heard_by = bool(broadcast.listened(np.asarray(mission.graph.graph.adjacency))[self.me])
        self.xb: dict[int, np.ndarray] = {}          # neighbour -> the relative state it broadcast last
        self.alive_wall: dict[int, float] = {}        # neighbour -> its last message's arrival (time.monotonic)
        self.leader_msg: msg.Leader | None = None
        self.leader_wall = math.nan
        self.go = asyncio.Event()
        self.arm = asyncio.Event()
        self.land_asked = ""
        self.own_xb: np.ndarray | None = None         # what this follower broadcast last in the law phase
        self.broadcasts = 0                           # states sent in the law phase (the records' `broadcast`)
        self.seq = 0
        self.status_seq = 0
        self.t_m = math.nan                           # mission time of the last tick

    # ------------------------------------------------------------------ the middleware
    def _on_state(self, _suffix: str, payload: bytes, arrival: float) -> None:
        s = msg.State.unpack(payload)
        j = s.follower - 1
        if j in self.neighbours[self.me]:
            self.xb[j] = np.array(s.xt, float)
            self.alive_wall[j] = arrival

    def _on_status(self, suffix: str, _payload: bytes, arrival: float) -> None:
        j = int(suffix) - 1
        if j in self.neighbours[self.me]:
            self.alive_wall[j] = arrival

    def _on_leader(self, _suffix: str, payload: bytes, arrival: float) -> None:
        lead = msg.Leader.unpack(payload)
        if self.leader_msg is None or lead.seq > self.leader_msg.seq:
            self.leader_msg, self.leader_wall = lead, arrival

    def _on_command(self, _suffix: str, payload: bytes, _arrival: float) -> None:
        c = msg.unpack_json(payload)
        if c.get("command") == "arm":
            self.arm.set()
        elif c.get("command") == "go":
            self.go.set()
        elif c.get("command") == "land" and not self.land_asked:
            self.land_asked = str(c.get("reason", ""))
            log.warning("follower %d: the ground station asks to land (%s)", self.me + 1, self.land_asked)
            if self.stopper is not None:
                self.stopper.request("the ground station's land command")

    def _send_state(self, t_m: float, xt_i: np.ndarray) -> None:
        self.seq += 1
        self.mesh.publish("state", msg.State(self.me + 1, self.seq, msg.now_ns(), float(t_m),
                                             tuple(float(v) for v in xt_i)).pack(), str(self.me + 1))

    def status(self) -> bytes:
        lt = self.links[self.me].latest
        self.status_seq += 1
        return msg.Status(self.me + 1, self.status_seq, msg.now_ns(), self.t_m, self.phase, lt.flight_mode,
                          bool(lt.armed), bool(lt.in_air), self.events[self.me], self.broadcasts).pack()

    async def _status_task(self) -> None:
        period = 1.0 / (self.m.mesh.status_hz * self.speed)
        while True:
            self.mesh.publish("status", self.status(), str(self.me + 1))
            await asyncio.sleep(period)

    # ------------------------------------------------------------------ the law's inputs
    def leader_state(self, t_m: float) -> tuple[np.ndarray, np.ndarray]:
        lead = self.leader_msg
        if lead is None:
            raise LinkError("no state of the virtual leader from the ground station")
        age_s = (time.monotonic() - self.leader_wall) * self.speed
        if age_s > self.m.safety.neighbour_timeout_s:
            raise SafetyStop(f"the virtual leader (the ground station) silent for {age_s:.2f} s, more than [safety] "
                             f"neighbour_timeout_s = {self.m.safety.neighbour_timeout_s:g}, at mission time "
                             f"{t_m:.2f} s: holding and landing")
        u0 = np.array(lead.u0)
        dt = min(max(t_m - lead.t_s, -LEADER_HORIZON_S), LEADER_HORIZON_S)
        return np.array(lead.x0) + u0 * dt, u0

    def relative_states(self, i: int, t_s: float, horizon_s: float, stale: dict[int, float],
                        x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Its own position moved to t_s (`Flight.tick_positions`), its neighbours' last broadcasts as they are;
        the law reads no other row (zero)."""
        pos = self.tick_positions(i, t_s, horizon_s, stale)
        xt = np.zeros_like(pos)
        xt[i] = pos[i] - x0 + self.delta[i]
        for j in self.neighbours[i]:
            xt[j] = self.xb[j]
        return pos, xt

    # `Flight._stale_neighbours` on the middleware: a neighbour's last message (a state or a status) is its
    # position's arrival, and the status rate its sample rate
    def _position_wall_s(self, j: int) -> float:
        return super()._position_wall_s(j) if j == self.me else self.alive_wall.get(j, -math.inf)

    def _stale_limit_s(self) -> float:
        """Two status periods plus 0.2 s of wall time."""
        return 2.0 / self.m.mesh.status_hz + 0.2 * self.speed

    def after_tick(self, i: int, t_m: float, xt_i: np.ndarray) -> dict:
        """Broadcast xt_i when the rule says so (continuous: every tick; event: laws.broadcast.due), to the
        followers that hear it (none: nothing is sent)."""
        self.t_m = t_m
        sent = self.own_xb is not None
        xb = self.own_xb if sent else xt_i
        thr = float(self.comm.threshold_m(t_m))
        send = self.heard_by and (not self.comm.event or bool(broadcast.due(xt_i[None], xb[None], np.array([sent]),
                                                                            thr)[0]))
        if send:
            self._send_state(t_m, xt_i)
            self.own_xb = np.array(xt_i, float)
            self.broadcasts += 1
        return {"broadcast": send}

    # ------------------------------------------------------------------ the sequence
    async def _ready_states(self) -> None:
        """While waiting for "go": this follower's state at mission time 0, at the status rate."""
        period = 1.0 / (self.m.mesh.status_hz * self.speed)
        while True:
            if self.leader_msg is not None and self.heard_by:
                x0 = np.array(self.leader_msg.x0)
                self._send_state(0.0, self.paper_positions()[self.me] - x0 + self.delta[self.me])
            await asyncio.sleep(period)

    async def gate(self):
        """Its own vehicle's pre-arm checks, then "armable" until the ground station's "arm": as centralized,
        nothing arms unless every vehicle passed (a follower refused ends, and the ground station lands the others,
        which have not armed)."""
        checks = await super().gate()
        self.phase = "armable"
        sm = self.m.safety
        await vh.wait_until(lambda: self.arm.is_set(), sm.connect_timeout_s + self.wall(sm.takeoff_timeout_s),
                            "the ground station's arm (every follower passed its pre-arm checks)")
        return checks

    async def law_phase(self, laws) -> None:
        self.phase = "ready"
        sm = self.m.safety
        async with asyncio.TaskGroup() as tg:
            sending = tg.create_task(self._ready_states(), name="ready-states")
            try:
                await vh.wait_until(lambda: self.go.is_set(), self.wall(sm.takeoff_timeout_s) + sm.connect_timeout_s,
                                    "the ground station's go (every follower ready)")
                need = self.neighbours[self.me]
                await vh.wait_until(lambda: all(j in self.xb for j in need), self.wall(sm.neighbour_timeout_s, 1.0),
                                    f"a state from every neighbour ({', '.join(str(j + 1) for j in need)})")
            finally:
                sending.cancel()
        self.phase = "law"
        await super().law_phase(laws)

    async def fly(self, *, dry_run: bool = False, run: FlightRun | None = None) -> FlightOutcome:
        for kind, handler in (("state", self._on_state), ("status", self._on_status), ("leader", self._on_leader),
                              ("command", self._on_command)):
            self.mesh.subscribe(kind, handler)
        status = asyncio.ensure_future(self._status_task())
        try:
            outcome = await super().fly(dry_run=dry_run, run=run)
        finally:
            status.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await status
            self.phase = "done"
            self.mesh.publish("status", self.status(), str(self.me + 1))
        f = self.me + 1
        outcome.broadcasts = {f: self.broadcasts}
        outcome.mesh = {f: self.mesh.counts() | {"peers": self.mesh.peers()}}
        if self.land_asked:
            outcome.reason += f"; the ground station asked to land: {self.land_asked}"
        return outcome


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
    with Interrupts() as intr, FlightRecorder(out, name=recorder_name(args.algorithm, f)) as rec:
        outcome = asyncio.run(_fly(mission, args, rec, intr))
    path = outcome_path(out, args.algorithm, f)
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(outcome.as_json(), indent=2))
    tmp.replace(path)
    print(f"follower {f} ({args.algorithm}): {outcome.reason} (ended in {outcome.phase})", file=sys.stderr)
    if intr.requested:
        return intr.exit_code
    return 2 if outcome.refused else 0 if outcome.completed else 1


async def _fly(mission: Mission, args: argparse.Namespace, rec, intr: Interrupts) -> FlightOutcome:
    m = mission.mesh
    impairment = Impairment(m.loss, m.latency_ms / 1e3, m.jitter_ms / 1e3, m.seed + args.follower)
    stopper = Stopper(intr)
    try:
        async with Mesh(args.run, args.listen, args.peer, impairment=impairment) as mesh:
            return await fly_mission(mission, args.algorithm, [args.connect], rec, speed=args.speed,
                                     sysids=[args.sysid or args.follower], followers=[args.follower - 1],
                                     progress=False, stopper=stopper, logs=not args.no_logs, tlog=not args.no_tlog,
                                     flight_type=OnboardFlight, flight_options={"mesh": mesh})
    except LinkError as exc:
        return FlightOutcome(args.algorithm, False, str(exc), phase="middleware")
    finally:
        stopper.close()
