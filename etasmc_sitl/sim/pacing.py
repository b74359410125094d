"""When the simulator's next tick runs: paced by the wall clock (`RealTime`), or in lockstep with its
participants (`Lockstep`, the protocol of `etasmc_sitl.lockstep`).

Real time: every `tick_s` of vehicle time the vehicles step; ticks are paced to `tick_s / speed` of wall time.
When the machine cannot keep up the loop falls behind by at most `MAX_LAG_S` of wall time and at most
`MAX_LAG_VEHICLE_S` of vehicle time, then gives up catching up (the run is slower than asked; `lag_resets` counts
it). It catches up at most `CATCHUP_SPEEDUP` times faster than asked, one tick a pass, never in a burst: a stall of
a few ms (a shared machine's CPU steal, measured: 7.5 % of ticks at speed 5 took over 2 ms of wall time for 1.2 ms
of CPU) used to come out as several ticks back to back, i.e. two or three ODOMETRY samples at once, and a ground
station cannot tick on a sample that another one overtook before it arrived. The vehicle-time bound matters at
high speed factors: a simulator starved for 0.2 s at speed 5 would otherwise run a whole second of vehicle time on
the setpoints it read before the stall, and PX4's offboard failsafe (COM_OF_LOSS_T, 1 s) would fire for a stall of
its own.

Lockstep: a tick runs only when every participant has granted the time it ends at; the simulator stops at the end
of a tick that sent a participant anything (and tells it, with a marker on each vehicle's link) and at a
participant's grant; at `speed` S (finite) it also never runs faster than S x the wall clock, and after standing
still it does not catch up. Before every expected participant has joined it stands still at its start (for at
most `lockstep.JOIN_WAIT_S` of wall time); a participant silent for `silence_s` while waited for, or one that
leaves, makes it leave lockstep and run in real time from then on (`left`, with the reason, in the stop record).
"""

from __future__ import annotations

import logging
import math
import socket
from dataclasses import dataclass, field

from etasmc_sitl import lockstep

_log = logging.getLogger(__name__)

MAX_CATCHUP_TICKS = 8            # ticks a pass of the loop at speed 'max'
CATCHUP_SPEEDUP = 2.0            # behind schedule, ticks at most this much faster than the speed asked
MAX_LAG_S = 0.2
MAX_LAG_VEHICLE_S = 0.25         # a quarter of PX4's default COM_OF_LOSS_T
# a grant this little past a tick's end counts as that tick (the participant's clock is a float on an offset: its
# times of tick boundaries come out a few ns either side, and must not make the simulator run one tick more)
GRANT_TOLERANCE_S = 1e-6


class RealTime:
    """The wall clock's schedule of ticks (module docstring)."""

    def __init__(self, tick_s: float, speed: float, start_wall_s: float) -> None:
        self.tick_wall_s = 0.0 if math.isinf(speed) else tick_s / speed
        self.max_lag_s = 0.0 if math.isinf(speed) else min(MAX_LAG_S, MAX_LAG_VEHICLE_S / speed)
        self.next_tick = start_wall_s
        self.ticked_at = -math.inf       # wall time of the last tick run
        self.min_gap_s = self.tick_wall_s / CATCHUP_SPEEDUP
        self.max_per_pass = MAX_CATCHUP_TICKS if self.tick_wall_s == 0.0 else 1
        self.lag_resets = 0

    def due(self, now: float, n_this_pass: int) -> bool:
        return now >= self.next_tick and now >= self.ticked_at + self.min_gap_s and n_this_pass < self.max_per_pass

    def ticked(self, now: float) -> None:
        self.ticked_at = now
        self.next_tick += self.tick_wall_s

    def settle(self, now: float) -> float:
        """After a pass: the lag reset, and the wall time of the next tick."""
        if self.tick_wall_s > 0.0 and now - self.next_tick > self.max_lag_s:
            self.lag_resets += 1
            self.next_tick = now
        return max(self.next_tick, self.ticked_at + self.min_gap_s)

    def restart(self, now: float) -> None:
        """From now on (after standing still): the next tick now, no catching up."""
        self.next_tick = max(self.next_tick, now)


@dataclass
class Participant:
    name: str
    addr: tuple[str, int]
    ports: set[int]
    grant_s: float = -math.inf           # it lets time run up to here
    waited_since: float | None = None    # wall: since when the simulator waits for its grant
    notified: bool = False               # told "at" for the current stand-still
    setpoints: dict[int, list] = field(default_factory=dict)
    data: bool = True                    # its grant asks to be woken by any message (else by answers only)
    awaited: list[int] = field(default_factory=list)   # its grant's setpoints sent since the one before
    published: dict[str, int] = field(default_factory=dict)   # middleware key -> messages it published (grants)
    told: dict[str, int] = field(default_factory=dict)        # the others' counts it was last told ("mesh")


def _counts(value) -> dict[str, int]:
    """A grant's or leave's `published` ({key: count}); anything else is none."""
    if not isinstance(value, dict):
        return {}
    return {str(k): int(n) for k, n in value.items() if isinstance(n, int) and n >= 0}


class Lockstep:
    """The side channel (a UDP socket on loopback) and the participants' grants (module docstring)."""

    def __init__(self, expect: int, host: str = "127.0.0.1", port: int = 0,
                 silence_s: float = lockstep.DEFAULT_SILENCE_S) -> None:
        self.expect = expect
        self.silence_s = silence_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.participants: dict[str, Participant] = {}
        self.active = True
        self.left: dict | None = None     # why and when lockstep ended
        self.joined_ever = 0
        self.seq = 0
        self.stops = 0
        self.started_wall: float | None = None
        self.waits_s = 0.0                # wall time stood still waiting for grants
        self.departed: dict[str, int] = {}    # what participants that left had published (the middleware)
        self.mesh: dict[str, int] = {}        # every participant's publications by the start of the last tick
        self._mesh_moved = False              # a grant or leave changed the counts since the last snapshot
        self._alive_wall = -math.inf

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()

    def receive(self, t_s: float, now_wall: float) -> list[tuple[Participant, dict]]:
        """Every side-channel message waiting: joins and leaves handled here; grants returned (with their
        participant) for the simulator to apply."""
        grants = []
        while True:
            try:
                data, addr = self.sock.recvfrom(lockstep.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return grants
            except OSError:
                continue
            msg = lockstep.decode(data)
            if msg is None or not isinstance(msg.get("name"), str):
                continue
            name, op = msg["name"], msg["op"]
            if op == "join" and self.active:
                ports = {int(p) for p in msg.get("ports", []) if isinstance(p, int)}
                p = self.participants[name] = Participant(name, addr, ports, grant_s=t_s, waited_since=now_wall)
                self.joined_ever += 1
                _log.info("lockstep: %s joined at vehicle time %.3f s (ports %s)", name, t_s, sorted(ports))
                self.notify(p, t_s, {}, [])                   # the answer: the vehicles' time now
            elif op == "leave" and name in self.participants:
                self.departed |= self.participants.pop(name).published | _counts(msg.get("published"))
                self._mesh_moved = True
                _log.info("lockstep: %s left at vehicle time %.3f s", name, t_s)
                if not self.participants:
                    self.leave(t_s, f"{name} left")
            elif op == "grant" and name in self.participants and not self.active:
                self._send_end(self.participants[name])      # it was stalled: it hears only now
            elif op == "grant" and name in self.participants:
                p = self.participants[name]
                until = msg.get("until_s")
                p.grant_s = math.inf if until is None else float(until)
                p.setpoints = {int(k): v for k, v in (msg.get("setpoints") or {}).items()}
                p.data = bool(msg.get("data", True))
                p.awaited = [int(s) for s in msg.get("await") or []]
                published = _counts(msg.get("published")) or p.published
                self._mesh_moved |= published != p.published
                p.published = published
                p.waited_since, p.notified = None, False
                grants.append((p, msg))

    def ready(self) -> bool:
        """Every expected participant has joined (or lockstep is over)."""
        return not self.active or self.joined_ever >= self.expect

    def may_tick(self, t_s: float) -> bool:
        """Every participant lets time run on from `t_s` (now). A grant that ends inside the next tick lets it run:
        vehicle time moves in ticks, so a participant asking to be woken at T is woken at the first tick ending at
        or after T."""
        if not self.active:
            return True
        if not self.ready():
            return False
        return all(p.grant_s > t_s + GRANT_TOLERANCE_S for p in self.participants.values())

    @staticmethod
    def reached(p: Participant, t_s: float) -> bool:
        """`p`'s grant is used up at vehicle time t_s."""
        return p.grant_s <= t_s + GRANT_TOLERANCE_S

    # ------------------------------------------------------------------ the middleware (decentralized flights)
    def snap_mesh(self) -> None:
        """Before a tick: what every participant has published so far. A participant stopped after the tick is told
        the others' (`mesh_for`), so a message published at vehicle time t reaches the others' handlers at the
        earliest at the end of the tick after t, whenever the host delivered it."""
        if not self._mesh_moved:             # every tick of a flight: only a grant or a leave changes them
            return
        counts = dict(self.departed)
        for p in self.participants.values():
            counts |= p.published
        self.mesh, self._mesh_moved = counts, False

    def mesh_for(self, p: Participant) -> dict[str, int]:
        return {k: n for k, n in self.mesh.items() if k not in p.published}

    def mesh_news(self, p: Participant) -> bool:
        """Others published something `p` has not been told of: it must stop after this tick to take it."""
        return bool(self.mesh) and self.mesh_for(p) != p.told

    def owners(self, ports: set[int]) -> list[Participant]:
        return [p for p in self.participants.values() if p.ports & ports]

    def stop_for(self, p: Participant, now_wall: float, t_s: float) -> None:
        """The simulator stands still for `p` at t_s: its grant is used up."""
        p.grant_s = min(p.grant_s, t_s)
        if p.waited_since is None:
            p.waited_since = now_wall

    def notify(self, p: Participant, t_s: float, markers: dict[int, int], received: list, stop: bool = True,
               mocap: dict | None = None) -> None:
        """Tell `p` the vehicles' time: `stop`, the simulator stands still there after running on its grant (or at
        its join); not `stop`, an update while it stood still (what it got, and answered, since). `mocap`: the
        newest motion-capture frame sent (`MocapServer.newest_digest`), with a mocap server once it sent one."""
        self.seq += 1
        self.stops += stop
        msg = {"op": "at", "t_s": t_s, "seq": self.seq, "stop": stop,
               "markers": {str(k): v for k, v in markers.items()}, "received": received}
        if mocap is not None:
            msg["mocap"] = mocap
        if self.mesh:
            msg["mesh"] = p.told = self.mesh_for(p)
        try:
            self.sock.sendto(lockstep.encode(msg), p.addr)
        except OSError:
            pass
        p.notified = True

    def silent(self, now_wall: float) -> Participant | None:
        """A participant the simulator has waited for longer than `silence_s` of wall time."""
        for p in self.participants.values():
            if p.waited_since is not None and now_wall - p.waited_since > self.silence_s:
                return p
        return None

    def leave(self, t_s: float, why: str) -> None:
        if self.active:
            self.active = False
            self.left = {"vehicle_time_s": round(t_s, 6), "reason": why}
            _log.warning("lockstep ends at vehicle time %.3f s (%s): the simulator runs in real time from now on",
                         t_s, why)
            for p in self.participants.values():
                self._send_end(p)

    def alive(self, t_s: float, now_wall: float) -> None:
        """Every ALIVE_WALL_S of wall time, to every participant: the simulator runs (`lockstep.SIM_SILENT_WALL_S`)."""
        if now_wall - self._alive_wall < lockstep.ALIVE_WALL_S:
            return
        self._alive_wall = now_wall
        data = lockstep.encode({"op": "alive", "t_s": t_s})
        for p in self.participants.values():
            try:
                self.sock.sendto(data, p.addr)
            except OSError:
                pass

    def _send_end(self, p: Participant) -> None:
        msg = {"op": "end", "t_s": self.left["vehicle_time_s"], "reason": self.left["reason"]}
        try:
            self.sock.sendto(lockstep.encode(msg), p.addr)
        except OSError:
            pass

    def record(self) -> dict:
        return {"port": self.port, "participants": sorted(self.participants), "joined": self.joined_ever,
                "stops": self.stops, "left": self.left, "waited_wall_s": round(self.waits_s, 3),
                "silence_s": self.silence_s}
