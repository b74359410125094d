"""The ground station as a lockstep participant: its event loop runs on the vehicles' clock.

In lockstep (`etasmc_sitl.lockstep`: the simulator waits for its participants) the ground station's whole flight
runs as it does in real time, on an event loop whose clock is the vehicles': `LockstepLoop.time()` moves only when
the simulator says vehicle time moved ("at"), and the simulator moves it only when this loop has nothing left to
do (every task waits for a timer or for the vehicles). So every poll, deadline, tick and timeout of the flight is
vehicle time, and a stall of the host (a loaded machine, a debugger) delays the flight without changing it.

When the loop would block (its selector is asked to wait), the participant:
  1. makes sure everything the simulator sent it has been handed over by MAVSDK: at every stop the simulator
     puts a marker (NAMED_VALUE_INT) after the last message it sent on each vehicle's link, and MAVSDK delivers
     a link's messages in order, so once this process holds every marker of the stop it holds all of it; with
     motion capture, the newest frame the simulator sent by then (it says which: its bodies' positions; the
     mocap client's reader reports the newest frame it handed to the loop, `fleet.mocap_stop`);
  2. makes sure every operation it handed to MAVSDK (a command, a parameter, a setpoint, a forwarded pose:
     `expect`) has reached its vehicle: the simulator lists what it received; an operation whose MAVSDK call has
     returned (its answer came) needs no more;
  3. then grants the simulator time up to the loop's next timer, and waits for its next "at".
Before it joins (while MAVSDK connects) the loop runs on the wall clock and the simulator stands still at its
start; from the join on the loop's clock continues from where it was, at the vehicles' rate.

A marker or an operation not seen within STUCK_WALL_S of wall time (a lost datagram, an operation MAVSDK did not
send) is given up with a warning: the flight goes on, and the run is then no longer exactly repeatable.
"""

from __future__ import annotations

import asyncio
import logging
import math
import selectors
import socket
import threading
import time
from dataclasses import dataclass

from etasmc_sitl import lockstep
from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.mesh_stop import MeshStop
from etasmc_sitl.fleet.mocap_stop import MocapStop

log = logging.getLogger(__name__)

STUCK_WALL_S = 3.0          # wall: what has not come by then is given up (with a warning)
POLL_WALL_S = 0.25          # wall: how often a blocked wait looks at the clock
JOIN_ANSWER_WALL_S = 10.0   # wall: the simulator answers a join at once
DUE_S = 1e-6                # a timer this close is due now (the clock's float rounding): no grant for it


@dataclass
class Op:
    sysid: int
    kind: str
    key: list
    started_wall: float
    confirmed: bool = False            # the simulator got it
    delivered: bool = False            # ... and handed it to its vehicle, which answers at once
    done: bool = False                 # its MAVSDK call returned
    handed: bool = False               # its MAVSDK call is under way (in MAVSDK's thread: the loop need not run)
    answered: bool = False             # the simulator sent its answer (over an impaired link, after its delay)

    @property
    def settled(self) -> bool:
        """Nothing more to wait for before the vehicles' time may move. A setpoint or a pose (its call returns at
        once): the simulator got it. A command or a parameter: its answer came (the call returned), or the
        simulator got it but holds it or its answer for the link's latency (the answer needs vehicle time)."""
        if self.kind in ("command", "param"):
            return self.done or (self.confirmed and not self.delivered and not self.answered)
        if self.kind == "setpoint":
            return self.handed or self.done or self.confirmed   # the grant names it, the simulator waits for it
        # a forwarded pose: got, and its call returned (what its task does next must not wait for time to move)
        return self.confirmed and self.done


class Participant:
    """This process's side of the lockstep channel (module docstring)."""

    def __init__(self, host: str, port: int, name: str = "ground") -> None:
        self.name = name
        self.sim = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.joined = False
        self.left = False
        self.ended: dict | None = None         # the simulator ended lockstep: {"t_s", "reason"}
        self.heard_wall = time.monotonic()     # when the simulator last said anything
        self.t_s = 0.0                         # the vehicles' time at the last "at"
        self.expected: dict[int, int] = {}     # sysid -> the marker of the last stop
        self.seen: dict[int, int] = {}         # sysid -> the newest marker MAVSDK handed over
        self.ops: list[Op] = []
        self.setpoints: dict[int, list] = {}   # sysid -> the last setpoint sent (declared with every grant)
        self.fresh: set[int] = set()           # sysids sent a setpoint since the last grant
        self.waiting_since: float | None = None
        self.wake_on_data = False              # grants ask to be woken by anything sent (else answers only)
        self.stops = 0
        self.given_up = 0
        self._seen_cv = threading.Condition()
        self.mocap = MocapStop()               # with motion capture: each stop's newest frame
        self.mesh = MeshStop()                 # decentralized: the middleware's messages of each stop
        self.loop_time = lambda vehicle_s: vehicle_s   # the loop's clock at a vehicle time (LockstepLoop.start)

    def close(self) -> None:
        if self.joined and not self.left:
            self.leave()
        self.sock.close()

    def _send(self, msg: dict) -> None:
        try:
            self.sock.sendto(lockstep.encode(msg), self.sim)
        except OSError as exc:
            log.warning("lockstep: cannot reach the simulator: %s", exc)

    def join(self, ports: list[int]) -> None:
        self._send({"op": "join", "name": self.name, "ports": sorted(ports)})
        self.joined = True

    def leave(self) -> None:
        self._send({"op": "leave", "name": self.name, "published": self.mesh.published()})
        self.left = True

    def grant(self, until_s: float | None) -> None:
        """Time up to `until_s` (the loop's next timer): its telemetry meanwhile is not asked for (every wait of the
        flight has a timer; a law tick's is its sample's time), only answers to what it asked; over an impaired
        link (`wake_on_data`) it is: a sample then comes after its latency, and the law ticks when it comes."""
        self._send({"op": "grant", "name": self.name, "until_s": until_s, "data": self.wake_on_data,
                    "setpoints": {str(k): v for k, v in self.setpoints.items()}, "await": sorted(self.fresh),
                    "published": self.mesh.published()})
        self.fresh.clear()

    # ------------------------------------------------------------------ what was sent and got
    def expect(self, sysid: int, kind: str, key: list) -> Op:
        op = Op(sysid, kind, key, time.monotonic())
        if self.joined and not self.left:
            self.ops.append(op)
            if kind == "setpoint":
                self.setpoints[sysid] = key
                self.fresh.add(sysid)
        else:
            op.confirmed = True
        return op

    def forget(self, op: Op) -> None:
        """An operation that will not be sent after all (a setpoint superseded before it was handed over)."""
        if op in self.ops:
            self.ops.remove(op)

    def marker(self, sysid: int, value: int) -> None:
        """A marker MAVSDK handed over (from its callback thread)."""
        with self._seen_cv:
            self.seen[sysid] = max(self.seen.get(sysid, -1), int(value))
            self._seen_cv.notify_all()

    def watch_mocap(self, source) -> None:
        """A mocap client (`fleet.link.mocap.MocapSource`) feeds this flight: at every stop, wait for its newest
        frame to be the simulator's (`MocapStop`)."""
        self.mocap.watch(source, self._seen_cv)

    def watch_mesh(self, mesh) -> None:
        """A stepped middleware session (`mesh.bus.Mesh`) of this process flies in this lockstep (`MeshStop`)."""
        self.mesh.watch(mesh, lambda: self.t_s, self.loop_time)

    def _markers_in(self) -> bool:
        return all(self.seen.get(s, -1) >= q for s, q in self.expected.items()) and self.mocap.is_in()

    def _missing(self) -> dict:
        missing: dict = {s: q for s, q in self.expected.items() if self.seen.get(s, -1) < q}
        if not self.mocap.is_in():
            missing["mocap"] = f"frame {self.mocap.expected.get('frame')}"
        return missing

    def _give_up_missing(self) -> dict:
        missing = self._missing()
        self.seen.update({s: q for s, q in missing.items() if isinstance(s, int)})
        self.mocap.expected = None
        return missing

    def wait_markers(self) -> None:
        """Block until MAVSDK has handed over every marker of the last stop: then everything the simulator sent
        before them is in the event loop's queue, ahead of the timers the new time makes due."""
        with self._seen_cv:
            if self._seen_cv.wait_for(self._markers_in, STUCK_WALL_S):
                return
            missing = self._give_up_missing()
            log.warning("lockstep: gave up waiting after %.1f s (wall) for markers %s at vehicle time %.3f s: this "
                        "run may not repeat exactly", STUCK_WALL_S, missing, self.t_s)
            self.given_up += 1

    def handle(self, msg: dict) -> bool:
        """A message from the simulator; True for an "at" (or the end of lockstep). Only an "at" that stops (`stop`:
        the simulator ran on the grant, or answers a join) counts as a stop: an update while it stands still does
        not end a grant's wait."""
        if msg.get("op") == "end":
            if self.ended is None:
                self.ended = {"t_s": float(msg.get("t_s", self.t_s)), "reason": str(msg.get("reason", "?"))}
            return True
        if msg.get("op") != "at":
            return False
        self.t_s = float(msg["t_s"])
        self.stops += bool(msg.get("stop", True))
        for k, v in (msg.get("markers") or {}).items():
            self.expected[int(k)] = int(v)
        if msg.get("mocap") is not None:
            self.mocap.expected = msg["mocap"]
        if isinstance(msg.get("mesh"), dict):
            self.mesh.expected = {str(k): int(n) for k, n in msg["mesh"].items()}
        for sysid, kind, key, stage in msg.get("received") or []:
            if stage in ("answered", "lost"):
                self._answer(sysid, kind, key, stage)
                continue
            for op in self.ops:
                if op.sysid == sysid and op.kind == kind and op.key == key and not (
                        op.delivered if stage == "delivered" else op.confirmed):
                    op.confirmed = True
                    op.delivered |= stage == "delivered"
                    break
        return True

    def _answer(self, sysid: int, kind: str, key: list, stage: str) -> None:
        """The simulator sent the answer to one of our commands or parameters ("answered": time waits until its
        MAVSDK call returns) or the link lost it ("lost": time waits, standing still, for MAVSDK's retry). An
        acknowledgement names only its command id."""
        for op in self.ops:
            if op.sysid != sysid or op.kind != kind or op.done or not op.confirmed or op.answered:
                continue
            if op.key == key or (kind == "command" and len(key) == 1 and op.key[:1] == key):
                if stage == "answered":
                    op.answered = True
                else:
                    op.confirmed = False
                return

    def read(self) -> bool:
        """Every side-channel message waiting; True if one was an "at"."""
        got = False
        while True:
            try:
                data, _ = self.sock.recvfrom(lockstep.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:
                return got
            msg = lockstep.decode(data)
            if msg is not None:
                self.heard_wall = time.monotonic()
                got |= self.handle(msg)

    def settled(self) -> bool:
        """Every operation handed to MAVSDK has got where it must, and every marker of an answer the simulator
        sent while standing still is in (`Op.settled`)."""
        # a command or parameter stays until its call returns (its answer may be on its way: `_answer`)
        self.ops = [op for op in self.ops if not (op.settled if op.kind == "vision" else
                                                  op.done or (op.settled and op.kind not in ("command", "param")))]
        waiting = [op for op in self.ops if not op.settled]
        with self._seen_cv:
            markers_in = self._markers_in()
        if markers_in and not waiting:
            self.waiting_since = None
            return True
        now = time.monotonic()
        if self.waiting_since is None:
            self.waiting_since = now
        elif now - self.waiting_since > STUCK_WALL_S:
            with self._seen_cv:
                missing = self._give_up_missing()
            log.warning("lockstep: gave up waiting after %.1f s (wall) for markers %s and operations %s at vehicle "
                        "time %.3f s: this run may not repeat exactly", STUCK_WALL_S, missing,
                        [(o.sysid, o.kind, o.key) for o in waiting], self.t_s)
            self.given_up += 1
            self.ops = [op for op in self.ops if op.settled]
            self.waiting_since = None
            return True
        return False


_SIDE = object()


class _LockstepSelector(selectors.BaseSelector):
    """The loop's selector: before the join, the real one; after it, a wait means 'grant and wait for the
    vehicles' clock' once everything is in (module docstring)."""

    def __init__(self, loop: "LockstepLoop") -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self):
        self._real.close()

    def watch(self, sock: socket.socket) -> None:
        """The side channel wakes a wait too (its events are the selector's own, never the loop's)."""
        self._real.register(sock, selectors.EVENT_READ, _SIDE)

    def unwatch(self, sock: socket.socket) -> None:
        try:
            self._real.unregister(sock)
        except (KeyError, ValueError):
            pass

    def _select(self, timeout):
        return [(k, e) for k, e in self._real.select(timeout) if k.data is not _SIDE]

    def select(self, timeout=None):
        p = self._loop.participant
        if p is None or not p.joined or p.left:
            return self._select(timeout)
        p.read()
        if p.ended is not None:
            self._loop.lockstep_ended()
            return self._select(0)
        ready = self._select(0)
        if ready or (timeout is not None and timeout <= DUE_S):
            return ready                     # a timer due now (to the clock's rounding): the loop runs it
        if not p.settled():
            return self._select(POLL_WALL_S)        # MAVSDK's callbacks and the simulator's answers wake it
        until = None if timeout is None else p.t_s + timeout
        p.grant(until)
        before = p.stops
        while p.stops == before and p.ended is None:
            r, _, _ = _wait_readable(p.sock, POLL_WALL_S)
            if r:
                p.read()
            elif time.monotonic() - p.heard_wall > lockstep.SIM_SILENT_WALL_S:
                p.ended = {"t_s": p.t_s, "reason": f"the simulator silent for more than {lockstep.SIM_SILENT_WALL_S:g} "
                                                   "s of wall time"}
        if p.ended is not None:
            self._loop.lockstep_ended()
        else:
            p.wait_markers()
            # the stop's mocap frame goes to the loop behind MAVSDK's callbacks of the stop (queued before their
            # markers came) and ahead of the timers now due: every task of the stop sees it and that telemetry
            p.mocap.take()
            # and the middleware's messages the others published by the tick before (ahead of the timers too)
            p.given_up += p.mesh.take(STUCK_WALL_S, p.t_s)
        return []


def clock_base(now_s: float) -> float:
    """The loop's clock at vehicle time 0 in lockstep: 2^24 s (past any monotonic clock of a machine up for less
    than 194 days, so the clock never runs backwards at the join), else the next power of two."""
    return 2.0 ** max(24, math.ceil(math.log2(now_s + 1.0)))


def _wait_readable(sock: socket.socket, timeout_s: float):
    import select

    return select.select([sock], [], [], timeout_s)


class LockstepLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock is the vehicles' once `participant` has joined (module docstring)."""

    def __init__(self) -> None:
        self.participant: Participant | None = None
        self._base_wall: float | None = None     # the loop's clock at the join
        self._t_join = 0.0                        # the vehicles' time at the join
        self._left_base = self._left_wall = 0.0   # the loop's clock and the wall when it left
        super().__init__(_LockstepSelector(self))
        # timers this close are due: asyncio's default (the monotonic clock's 1 ns) is below the float resolution of
        # the lockstep clock (CLOCK_BASE_S + the vehicles' time), and a due timer would never fire
        # ... and twice DUE_S: a timer the selector takes for due (at most DUE_S ahead, to the clock's rounding)
        # must be one the loop then runs, else the loop spins without granting
        self._clock_resolution = 2 * DUE_S

    def loop_time(self, vehicle_s: float) -> float:
        """The loop's clock at the vehicles' time `vehicle_s` (in lockstep)."""
        return self._base_wall + (vehicle_s - self._t_join)

    def vehicle_time(self) -> float | None:
        """The vehicles' time by this loop's clock once it has joined (after lockstep too: the clock runs on from
        where it was), None before."""
        p = self.participant
        if p is not None and p.joined and not p.left:
            return p.t_s                  # exactly the simulator's (the loop's clock would round it)
        return None if self._base_wall is None else self.time() - self._base_wall + self._t_join

    def time(self) -> float:
        p = self.participant
        if p is None or self._base_wall is None:
            return time.monotonic()
        if p.left:
            return self._left_base + (time.monotonic() - self._left_wall)
        return self._base_wall + (p.t_s - self._t_join)

    def start(self, host: str, port: int, ports: list[int], name: str = "ground") -> Participant:
        """Join the simulator's lockstep at `host:port` as the participant receiving on `ports`; the simulator
        answers with its vehicle time (LinkError when it does not within JOIN_ANSWER_WALL_S)."""
        p = Participant(host, port, name)
        p.join(ports)
        deadline = time.monotonic() + JOIN_ANSWER_WALL_S
        while p.stops == 0:
            if time.monotonic() > deadline:
                p.sock.close()
                raise LinkError(f"lockstep: the simulator at {host}:{port} did not answer {name}'s join within "
                                f"{JOIN_ANSWER_WALL_S:g} s")
            r, _, _ = _wait_readable(p.sock, POLL_WALL_S)
            if r:
                p.read()
        # the loop's clock from now on: CLOCK_BASE_S + the vehicles' time, a fixed offset (not the wall clock at the
        # join), so that every time the flight computes rounds the same way in every run
        self._base_wall, self._t_join = clock_base(time.monotonic()), 0.0
        p.loop_time = self.loop_time
        self.participant = p
        self._selector.watch(p.sock)
        log.info("lockstep: %s joined at vehicle time %.3f s", name, p.t_s)
        return p

    def leave_lockstep(self) -> None:
        """Leave lockstep (the loop's clock runs on the wall again, from where it is)."""
        p = self.participant
        if p is not None and p.joined and not p.left:
            self._left_base = self.time()
            self._left_wall = time.monotonic()
            p.leave()
            p.mocap.unwatch()
            p.mesh.end(deliver=False)
            self._selector.unwatch(p.sock)

    def lockstep_ended(self) -> None:
        """The simulator ended lockstep (`Participant.ended`): the loop's clock runs on the wall from where it is,
        as the vehicles' time does."""
        p = self.participant
        if p is None or p.left:
            return
        self._left_base = self._base_wall + (p.t_s - self._t_join)
        self._left_wall = time.monotonic()
        p.left = True
        p.mocap.unwatch()
        p.mesh.end(deliver=True)
        self._selector.unwatch(p.sock)
        log.warning("lockstep: the simulator ended it at vehicle time %.3f s (%s): this flight goes on in real "
                    "time and will not repeat exactly", p.ended["t_s"], p.ended["reason"])

    def close(self) -> None:
        if self.participant is not None:
            self.leave_lockstep()
            self.participant.sock.close()
        super().close()


def participant() -> Participant | None:
    """This event loop's lockstep participant, when it runs in lockstep (None in real time)."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return None
    return participant_of(loop)


def participant_of(loop: asyncio.AbstractEventLoop) -> Participant | None:
    """`loop`'s lockstep participant, when it runs in lockstep (None in real time); from any thread."""
    p = getattr(loop, "participant", None)
    return p if p is not None and p.joined and not p.left else None


def expect(sysid: int, kind: str, *values) -> Op | None:
    """Note an operation about to be handed to MAVSDK for vehicle `sysid` (lockstep only; None otherwise)."""
    p = participant()
    return None if p is None else p.expect(sysid, kind, lockstep.op_key(kind, *values))


def forget(op: Op | None) -> None:
    """An operation noted by `expect` that was not sent after all (its MAVSDK call failed)."""
    p = participant()
    if p is not None and op is not None:
        p.forget(op)


def run(main, *, lockstep_on: bool):
    """`asyncio.run(main)` on a `LockstepLoop` (it joins when the flight's links are up) or on Python's own."""
    if not lockstep_on:
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=LockstepLoop) as runner:
        return runner.run(main)
