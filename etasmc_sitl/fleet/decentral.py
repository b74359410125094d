"""`fly --decentralized`: one process per follower, as each UAV's on-board computer; the ground station only
starts, monitors, records and lands (issue 14; docs/decentralized.md).

The ground station:
  - starts one `etasmc-sitl follower` process per follower (onboard.py), each given its own vehicle's URL
    and the middleware's endpoints (Zenoh peers on loopback here; each listens on its own port and reaches
    the others through the ground station's gossip, so the followers' states go straight to their neighbours);
  - publishes the virtual leader's state at the law's rate: at mission time 0 until "go", then on the
    followers' mission clock (the newest mission time their statuses report, moved on by the wall time since
    at the speed factor);
  - when every follower has passed its own pre-arm checks ("armable"), sends "arm" (as centralized, nothing
    arms unless every vehicle passed); when every follower reports "ready" (hovering in OFFBOARD), sends "go"
    (each repeated until every follower is past that phase); on a signal, or a follower that ends before it is ready, sends "land" (repeated until
    every process has ended);
  - watches each process and each status: a follower process that dies is reported; its vehicle is PX4's from
    then on (without setpoints its offboard-loss failsafe, COM_OF_LOSS_T then COM_OBL_RC_ACT, takes it:
    Hold by default). The ground station opens its own MAVSDK link to that vehicle (the one the dead process
    held: a real ground station's telemetry radio), waits for PX4's failsafe to take it out of OFFBOARD, then
    lands it, unless a pilot flies it (a manual mode). The others fly on, and their own rule (a neighbour silent for `[safety] neighbour_timeout_s`: hold,
    land) decides;
  - records: decentral-ALG.jsonl (every status change, process event and command, line-flushed), each
    follower's log (follower-ALG-fN.log); the followers write their own records, events and outcome into
    the same run folder, and the flight's outcome is assembled from theirs.
In SITL the flight is in the simulator's lockstep (`lockstep`): every follower process and this ground station
are participants (it owns no vehicle port); the leader is then published from the event loop at the law's rate
of vehicle time, the middleware's messages are delivered in vehicle time (docs/sim.md), and the ground station
leaves lockstep once every follower process has ended.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import secrets
import signal
import sys
import threading
import time
from pathlib import Path

from etasmc_sitl.errors import EtasmcError, LinkError
from etasmc_sitl.fleet.interrupts import Stopper, StopRequested
from etasmc_sitl.fleet.landing import SAFETY_TIMEOUT_S, LandingPlan, land_one, wait_down
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.link import vehicles as vh
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.modes import OFFBOARD, UNKNOWN, piloted
from etasmc_sitl.fleet.onboard import MEET_TIMEOUT_S, check_decentralized, outcome_path, participant_names
from etasmc_sitl.fleet.outcome import Ending, FlightOutcome, FlightRun, Phase
from etasmc_sitl.fleet.tasks import first_of
from etasmc_sitl.fleet.timebase import Pace, wait_until
from etasmc_sitl.mesh import messages as msg
from etasmc_sitl.mesh.bus import Mesh
from etasmc_sitl.ports import free_ports

log = logging.getLogger(__name__)

COMMAND_PERIOD_S = 0.1        # wall: "go" and "land" are repeated this often until every follower has them
AFTER_LAW = (Phase.LANDING, Phase.DONE)
ENDED = "ended"                 # a follower whose process has ended (not a phase of its own)
TERMINATE_WAIT_S = 10.0       # wall: a follower process asked to stop (SIGTERM) gets this long, then SIGKILL


class Ground:
    """The ground station of one decentralized flight of `algorithm` on the vehicles at `urls`."""

    def __init__(self, mission: Mission, algorithm: str, urls: list[str], out: Path, *, speed: float,
                 stopper: Stopper, logs: dict, sysids: list[int] | None = None, connected: bool = False,
                 lockstep: tuple[str, int] | None = None) -> None:
        """`urls`: the vehicles' links, `sysids` their system ids, follower i flying the vehicle of the i-th
        system id (default 1..N); in SITL (`connected` False) the simulator's instance j has system id j + 1
        and the j-th URL; with --connect the i-th URL is follower i's. `lockstep`: the simulator's side channel
        (host, port): this ground station and every follower process are its participants (speed 1: the
        clock is the vehicles')."""
        check_decentralized(mission)
        self.m = mission
        self.algorithm = algorithm
        self.out = Path(out)
        self.lockstep = lockstep
        self.speed = 1.0 if lockstep is not None else speed
        self.participant = None
        self.stopper = stopper
        self.logs = logs
        self.n = mission.n_followers
        self.sysids = list(sysids or range(1, self.n + 1))
        self.vehicle_url = {f: urls[f - 1] if connected else urls[s - 1]
                            for f, s in zip(range(1, self.n + 1), self.sysids)}
        self.run_id = f"{algorithm}-{secrets.token_hex(4)}"
        ports = free_ports(self.n + 1, "tcp")
        self.endpoint = f"tcp/127.0.0.1:{ports[0]}"
        self.endpoints = {f: f"tcp/127.0.0.1:{p}" for f, p in zip(range(1, self.n + 1), ports[1:])}
        self.leader = VirtualLeader(mission.sequence)
        self.status: dict[int, dict] = {}
        self.status_wall: dict[int, float] = {}
        self.procs: dict[int, asyncio.subprocess.Process] = {}
        self.ended: dict[int, dict] = {}
        self.go_wall = math.nan
        self.rescues: dict[int, asyncio.Task] = {}
        self._rescuing: asyncio.TaskGroup | None = None     # the flight's task group: orphans' landings, the leader
        self.clock = time.monotonic                          # the event loop's clock once flying (fly)
        self.phase = Phase.START_UP
        self._journal = (self.out / f"decentral-{algorithm}.jsonl").open("a")

    # ------------------------------------------------------------------ records
    def note(self, kind: str, **data) -> None:
        self._journal.write(json.dumps({"wall_s": time.time(), "kind": kind, **data}) + "\n")
        self._journal.flush()

    def _on_status(self, suffix: str, payload: bytes, arrival: float) -> None:
        s = msg.Status.unpack(payload).as_dict()
        f = int(suffix)
        old = self.status.get(f, {})
        self.status[f], self.status_wall[f] = s, arrival
        if (old.get("phase"), old.get("mode"), old.get("armed")) != (s.get("phase"), s.get("mode"), s.get("armed")):
            self.note("status", **s)

    # ------------------------------------------------------------------ the processes
    async def start(self) -> None:
        processes, cores = self.n + 2, os.cpu_count() or 1
        if self.lockstep is None and self.speed > 1 and processes > cores:
            log.warning("%d processes (the simulator, this ground station, %d followers) on %d cores at speed %g: a "
                        "follower stalled for COM_OF_LOSS_T / %g of wall time loses OFFBOARD, one silent for "
                        "neighbour_timeout_s / %g is taken for lost; fly decentralized at speed 1 on a small machine",
                        processes, self.n, cores, self.speed, self.speed, self.speed)
        mission_path = self.out / "mission.toml"
        for f in range(1, self.n + 1):
            args = [sys.executable, "-m", "etasmc_sitl.cli", "follower", str(mission_path), "--follower", str(f),
                    "--algorithm", self.algorithm, "--connect", self.vehicle_url[f],
                    "--sysid", str(self.sysids[f - 1]), "--run", self.run_id,
                    "--listen", self.endpoints[f], "--peer", self.endpoint, "--out", str(self.out),
                    "--speed", repr(self.speed)]
            if self.lockstep is not None:
                args += ["--lockstep", f"{self.lockstep[0]}:{self.lockstep[1]}"]
            if not self.logs.get("logs", True):
                args.append("--no-logs")
            if not self.logs.get("tlog", True):
                args.append("--no-tlog")
            logfile = (self.out / f"follower-{self.algorithm}-f{f}.log").open("w")
            # a session of its own: a terminal's Ctrl-C reaches the ground station, which tells the followers
            self.procs[f] = await asyncio.create_subprocess_exec(*args, stdin=asyncio.subprocess.DEVNULL,
                                                                 stdout=logfile, stderr=logfile,
                                                                 start_new_session=True)
            logfile.close()
            self.note("process", follower=f, pid=self.procs[f].pid, args=args[3:])

    def alive(self) -> list[int]:
        return [f for f, p in self.procs.items() if p.returncode is None]

    def _reap(self) -> None:
        for f, p in self.procs.items():
            if p.returncode is not None and f not in self.ended:
                sig = -p.returncode if p.returncode < 0 else None
                phase = self.status.get(f, {}).get("phase", Phase.START_UP)
                if phase != Phase.DONE and self._landed_by_itself(f):
                    # its last status may not have reached us (in lockstep one published after the process left
                    # is not delivered), but the outcome it wrote before it ended says its vehicle is down
                    phase = Phase.DONE
                self.ended[f] = {"pid": p.pid, "returncode": p.returncode,
                                 "signal": signal.Signals(sig).name if sig else None, "phase": phase,
                                 "log": f"follower-{self.algorithm}-f{f}.log"}
                self.note("exit", follower=f, **self.ended[f])
                if phase != Phase.DONE:
                    log.warning("follower %d's process ended (%s) in phase %s: its vehicle is PX4's (without "
                                "setpoints, its offboard-loss failsafe); the ground station lands it", f,
                                signal.Signals(sig).name if sig else f"exit code {p.returncode}", phase)
                    self.rescues[f] = self._rescuing.create_task(self.land_orphan(f), name=f"orphan-{f}")

    def _landed_by_itself(self, f: int) -> bool:
        """Follower f's process wrote its outcome, and its vehicle landed."""
        try:
            o = json.loads(outcome_path(self.out, self.algorithm, f).read_text())
        except (OSError, ValueError):
            return False
        landed = o.get("landed") or {}
        return bool(landed) and all(landed.values())

    async def land_orphan(self, f: int) -> None:
        """Land follower f's vehicle over a link of the ground station's own, its process gone; what happened goes
        into `ended[f]["ground_landing"]`."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        sysid = self.sysids[f - 1]
        result = self.ended[f]["ground_landing"] = {"sent": False, "landed": False, "mode": None, "failsafe_mode": None,
                                                    "error": ""}
        sm = self.m.safety
        pace = Pace(self.speed)

        def failed(exc: EtasmcError) -> None:
            result["error"] = str(exc)
            log.error("follower %d's vehicle (sysid %d) could not be landed by the ground station: %s", f, sysid, exc)

        try:
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as m:
                v = (await vh.connect([m], [self.vehicle_url[f]], [sysid], sm.connect_timeout_s))[sysid]
                async with asyncio.TaskGroup() as tg:
                    pumps = [tg.create_task(c) for c in v.telemetry_tasks()]
                    try:
                        await self._land(v, result, pace)
                    except EtasmcError as exc:   # inside the task group: it would wrap it in an ExceptionGroup
                        failed(exc)
                    finally:
                        for p in pumps:
                            p.cancel()
        except EtasmcError as exc:
            failed(exc)
        self.note("ground_landing", follower=f, **result)

    async def _land(self, v, result: dict, pace: Pace) -> None:
        sm = self.m.safety
        await wait_until(lambda: v.latest.flight_mode != UNKNOWN and v.latest.time_s is not None,
                         SAFETY_TIMEOUT_S, f"vehicle {v.sysid}'s mode and position")
        # PX4 first: its offboard-loss failsafe (COM_OF_LOSS_T, at most [safety] max_offboard_loss_s) takes the
        # vehicle out of OFFBOARD; a Land sent before would pre-empt it
        with contextlib.suppress(LinkError):
            await wait_until(lambda: v.latest.flight_mode != OFFBOARD, sm.max_offboard_loss_s / self.speed + 2.0,
                             f"vehicle {v.sysid} out of OFFBOARD (PX4's offboard-loss failsafe)")
        result["mode"] = result["failsafe_mode"] = v.latest.flight_mode
        if piloted(v.latest.flight_mode):
            result["error"] = f"a pilot flies it ({v.latest.flight_mode}): not landed by the ground station"
        elif v.latest.armed or v.latest.in_air:
            plan = LandingPlan(None, sm.vehicle_timeout_s / self.speed + 1.0)
            failed = await land_one(v, plan, in_offboard_before=False)
            result["sent"] = not failed
            note = await wait_down([v], pace, sm.land_timeout_s, sm.vehicle_timeout_s, plan.silent_after_s, None,
                                   simulated=False)
            if note:
                result["error"] = note
        result["landed"] = not v.latest.armed and not v.latest.in_air
        result["mode"] = v.latest.flight_mode

    async def terminate(self) -> None:
        """Every follower process still running: SIGTERM (it lands its vehicle), then SIGKILL."""
        for p in self.procs.values():
            if p.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    p.terminate()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(TERMINATE_WAIT_S):
                for p in self.procs.values():
                    await p.wait()
        for p in self.procs.values():
            if p.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                await p.wait()
        self._reap()

    # ------------------------------------------------------------------ the leader, the commands
    def mission_time(self) -> float:
        """The followers' mission clock: 0 until "go"; then the newest mission time a follower in its law phase
        reported, moved on by the wall time since its status at the speed factor (the wall time since "go" until
        the first)."""
        now = self.clock()
        if math.isnan(self.go_wall):
            return 0.0
        fresh = 2.0 / (self.m.mesh.status_hz * self.speed)
        walls = dict(self.status_wall)           # copies: the leader's thread reads what the event loop writes
        times = [s["t_s"] + (now - walls[f]) * self.speed for f, s in list(self.status.items())
                 if s.get("phase") == Phase.LAW and s.get("t_s") is not None and f in walls and now - walls[f] < fresh]
        return max(times) if times else (now - self.go_wall) * self.speed

    def _leader_state(self, seq: int) -> bytes:
        t = min(self.mission_time(), self.leader.duration_s)
        x0, u0 = self.leader.state(t)
        return msg.Leader(seq, msg.now_ns(), t, tuple(map(float, x0)), tuple(map(float, u0))).pack()

    async def leader_steps(self, mesh: Mesh) -> None:
        """In lockstep: the leader's state at the law's rate of vehicle time, from the event loop (whose clock is
        the vehicles'): each is published at a vehicle time of the loop's choosing, never of the host's."""
        period = 1.0 / self.m.law.rate_hz
        seq = 0
        while True:
            mesh.publish("leader", self._leader_state(seq))
            seq += 1
            await asyncio.sleep(period)

    async def join_lockstep(self, mesh: Mesh) -> None:
        """Lockstep: every process met on the middleware (`Mesh.meet`), then this ground station joins as a
        participant with no vehicle of its own, and its middleware counts from there."""
        await self.stopper.run(mesh.meet(participant_names(self.n), MEET_TIMEOUT_S), Phase.MIDDLEWARE)
        loop = asyncio.get_running_loop()
        self.participant = loop.start(*self.lockstep, [], "ground")
        self.participant.watch_mesh(mesh)
        self.note("lockstep", joined_at_s=self.participant.t_s)

    def leave_lockstep(self) -> None:
        """Out of lockstep (once every follower process has ended, or the flight is over): from here on the ground
        station waits for processes and threads, which only the wall clock times."""
        if self.participant is not None:          # joined: the loop is a fleet.lockstep.LockstepLoop
            asyncio.get_running_loop().leave_lockstep()

    def publish_leader(self, mesh: Mesh, stop: threading.Event) -> None:
        """The leader's state at the law's rate, on a thread of its own: the event loop may stall (opening a MAVSDK
        instance to land an orphaned vehicle blocks it for 50 ms on a quiet machine, more on a loaded one), and
        every follower holds once the leader is silent for neighbour_timeout_s."""
        period = 1.0 / (self.m.law.rate_hz * self.speed)
        seq = 0
        next_wall = self.clock()
        while not stop.is_set():
            mesh.publish("leader", self._leader_state(seq))
            seq += 1
            next_wall = max(next_wall + period, self.clock())
            stop.wait(max(0.0, next_wall - self.clock()))

    async def command(self, mesh: Mesh, command: str, until, reason: str = "") -> None:
        """Send `command` every COMMAND_PERIOD_S until `until()` (or every process has ended)."""
        self.note("command", command=command, reason=reason)
        while True:
            self._reap()
            if until() or not self.alive():
                return
            mesh.publish("command", msg.pack_json({"command": command, "reason": reason}))
            await asyncio.sleep(COMMAND_PERIOD_S)

    async def _wait(self, predicate, timeout_wall_s: float | None, what: str) -> None:
        """`timebase.wait_until` (None: no deadline), the processes reaped at every poll: a follower's end is noticed,
        and its vehicle landed, while the ground station waits for something else."""
        await wait_until(lambda: (self._reap(), predicate())[1], timeout_wall_s, what, poll_s=0.05)

    def phase_of(self, f: int) -> str:
        return self.status.get(f, {}).get("phase", Phase.START_UP) if f not in self.ended else ENDED

    async def sequence(self, mesh: Mesh) -> None:
        sm = self.m.safety
        if self.lockstep is not None:
            self.phase = Phase.MIDDLEWARE
            await self.join_lockstep(mesh)
            self._leading = self._rescuing.create_task(self.leader_steps(mesh), name="leader")
        self.phase = Phase.GATE
        await self._wait(lambda: all(self.phase_of(f) == Phase.ARMABLE for f in self.procs) or
                         any(self.phase_of(f) in (ENDED, *AFTER_LAW) for f in self.procs), sm.connect_timeout_s + 60.0,
                         "every follower through its pre-arm checks: " + ", ".join(
                             f"{f}: {self.phase_of(f)}" for f in self.procs))
        refused = [f for f in self.procs if self.phase_of(f) != Phase.ARMABLE]
        if refused:
            raise LinkError(f"followers {refused} ended before every follower passed its pre-arm checks: nothing "
                            "armed")
        await self.command(mesh, "arm", lambda: all(self.phase_of(f) != Phase.ARMABLE for f in self.procs))
        self.phase = Phase.READY
        ready_s = sm.connect_timeout_s + sm.takeoff_timeout_s / self.speed + 30.0
        await self._wait(lambda: all(self.phase_of(f) == Phase.READY for f in self.procs) or
                         any(self.phase_of(f) in (ENDED, *AFTER_LAW) for f in self.procs), ready_s,
                         "every follower ready (in OFFBOARD, hovering): " + ", ".join(
                             f"{f}: {self.phase_of(f)}" for f in self.procs))
        early = [f for f in self.procs if self.phase_of(f) != Phase.READY]
        if early:
            raise LinkError(f"followers {early} ended before every follower was ready ("
                            + ", ".join(f"{f}: {self.status.get(f, {}).get('phase', 'start-up')}" for f in early)
                            + "): the others land")
        self.go_wall = self.clock()
        self.phase = Phase.LAW
        log.warning("%s: every follower ready: go", self.algorithm)
        await self.command(mesh, "go", lambda: all(self.phase_of(f) in (Phase.LAW, ENDED, *AFTER_LAW)
                                                   for f in self.procs))
        await self._wait(lambda: not self.alive(), None, "every follower process to end")
        self.leave_lockstep()
        await self.rescued()

    async def rescued(self) -> None:
        """Every orphaned vehicle's landing (`land_orphan`) finished."""
        self._reap()
        for task in list(self.rescues.values()):
            with contextlib.suppress(Exception):
                await task

    async def fly(self, run: FlightRun) -> FlightOutcome:
        self.clock = asyncio.get_running_loop().time
        t_wall = self.clock()
        outcome = run.outcome = FlightOutcome(self.algorithm, False, "not started", phase=Phase.START_UP,
                                              sysids=dict(zip(range(1, self.n + 1), self.sysids)),
                                              clock="lockstep" if self.lockstep is not None else "realtime")
        run.changed()
        reason = ""
        self._leading: asyncio.Task | None = None
        try:
            async with Mesh(self.run_id, self.endpoint, name="ground", stepped=self.lockstep is not None) as mesh, \
                    asyncio.TaskGroup() as self._rescuing:
                mesh.subscribe("status", self._on_status)
                stop_leader = threading.Event()
                # real time: on a thread of its own (publish_leader); lockstep: a task of the loop (sequence)
                leader = threading.Thread(target=self.publish_leader, args=(mesh, stop_leader), name="leader",
                                          daemon=True)
                if self.lockstep is None:
                    leader.start()
                try:
                    await self.start()
                    try:
                        await self.stopper.run(self.sequence(mesh), lambda: self.phase)
                    except (StopRequested, LinkError) as exc:
                        reason = str(exc)
                        if isinstance(exc, StopRequested):
                            outcome.interrupted = exc.signame
                        log.warning("%s: %s: every follower lands", self.algorithm, reason)
                        self.phase = Phase.LANDING
                        # every follower lands its own vehicle; a second signal stops waiting (SIGTERM to each)
                        first, _ = await first_of(self.command(mesh, "land", lambda: False, reason),
                                                  self.stopper.second.wait())
                        if first == 1:
                            log.warning("%s: second interrupt: not waiting for the followers to land", self.algorithm)
                finally:
                    # what is left waits for processes and threads (the wall clock's): out of lockstep first
                    self.leave_lockstep()
                    stop_leader.set()
                    if self._leading is not None:
                        self._leading.cancel()
                    if leader.is_alive():
                        await asyncio.to_thread(leader.join)
                    await self.terminate()
                    await self.rescued()
        finally:
            self.leave_lockstep()
            self._journal.close()
        self._assemble(outcome, reason)
        outcome.wall_s = self.clock() - t_wall
        run.changed()
        return outcome

    def _assemble(self, outcome: FlightOutcome, reason: str) -> None:
        """The flight's outcome from each follower's (followers/ALG-fN.json) and its process's end."""
        self._follower_outcomes: dict[int, dict | None] = {}
        reasons, completed, phases = [], True, []
        for f in range(1, self.n + 1):
            path = outcome_path(self.out, self.algorithm, f)
            ended = self.ended.get(f, {})
            outcome.processes[f] = ended
            try:
                o = json.loads(path.read_text())
            except (OSError, ValueError):
                o = None
            self._follower_outcomes[f] = o
            if o is None:
                completed = False
                how = ended.get("signal") or f"exit code {ended.get('returncode')}"
                gl = ended.get("ground_landing") or {}
                outcome.landed[f] = bool(gl.get("landed"))
                outcome.final[f] = {"sysid": self.sysids[f - 1], "mode": gl.get("mode"),
                                    "landed_by_ground_station": bool(gl.get("sent"))}
                then = "landed by the ground station" if gl.get("landed") else \
                    f"not landed by the ground station ({gl.get('error') or 'not tried'})"
                reasons.append(f"follower {f}: its process ended ({how}) in phase {ended.get('phase', '?')} without "
                               f"an outcome; its vehicle was left to PX4's failsafe, then {then}")
                continue
            completed &= bool(o["completed"])
            phases.append(o["phase"])
            if not o["completed"]:
                reasons.append(f"follower {f}: {o['reason']}")
            for name in ("events", "setpoint_messages", "landed", "final", "ticks", "logs", "broadcasts", "mesh"):
                getattr(outcome, name).update({int(k): v for k, v in (o.get(name) or {}).items()})
            outcome.taken_over += [int(k) for k in o.get("taken_over", [])]
            outcome.sysids.update({int(k): v for k, v in o.get("sysids", {}).items()})
            outcome.telemetry_rate_hz = o.get("telemetry_rate_hz") or outcome.telemetry_rate_hz
            outcome.refused |= bool(o.get("refused"))
        outcome.completed = completed and not reason
        outcome.reason = "; ".join(([reason] if reason else []) + reasons) or "completed"
        outcome.ending = (Ending.COMPLETED if outcome.completed else Ending.REFUSED if outcome.refused else
                          Ending.INTERRUPTED if outcome.interrupted else Ending.ERROR)
        outcome.phase = phases[0] if phases and len(set(phases)) == 1 else self.phase
        outcome.taken_over.sort()
        ended = self.participant.ended if self.participant is not None else None
        if ended is not None:
            outcome.clock = f"lockstep, then realtime from {ended['t_s']:.3f} s ({ended['reason']})"
        gave_up = self.participant.given_up if self.participant is not None else 0
        for f in range(1, self.n + 1):            # a follower that left lockstep early says so in its own outcome
            clock = (self._follower_outcomes.get(f) or {}).get("clock", "")
            if clock.startswith("lockstep, then") and ended is None:
                outcome.clock = f"follower {f}: {clock}"
        if gave_up:
            log.warning("%s: the ground station gave up waiting %d time(s) in lockstep: this run may not repeat "
                        "exactly", self.algorithm, gave_up)


async def fly_decentralized(mission: Mission, algorithm: str, urls: list[str], out: Path, *, speed: float,
                            stopper: Stopper, run: FlightRun, logs: dict, sysids: list[int] | None = None,
                            connected: bool = False, lockstep: tuple[str, int] | None = None) -> FlightOutcome:
    """One decentralized flight of `algorithm` on the vehicles at `urls` (`Ground`); with `lockstep` (the
    simulator's side channel) in the simulator's lockstep, every process a participant."""
    return await Ground(mission, algorithm, urls, out, speed=speed, stopper=stopper, logs=logs, sysids=sysids,
                        connected=connected, lockstep=lockstep).fly(run)
