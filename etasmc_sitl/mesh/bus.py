"""One process's Zenoh session on the followers' network, in asyncio, with a seeded link impairment and counters.

Each process (the ground station and every follower's on-board computer) is a Zenoh peer: it listens on its
own endpoint and connects to the ground station's; Zenoh's gossip then connects the peers to one another, so
a follower's state goes straight to its neighbours, not through the ground station (multicast scouting is off:
two flights on one machine never meet). Zenoh delivers samples on its own threads; they are handed to the
event loop, where the impairment (`etasmc_sitl.impairment`, one per sending peer, as one Wi-Fi link each)
drops or delays them before the handler sees them. Counted per message kind: messages and payload bytes sent,
received, dropped by the impairment; and for states, the latency from the sender's send to the handler.

In lockstep (`stepped`, every process a participant of the simulator's lockstep, `etasmc_sitl.lockstep`) the
host's timing must not decide when a message reaches its handler, so a stepped mesh:
  - publishes only while its process is in lockstep (`begin_steps` .. `end_steps`; nothing before, so no
    message leaves at a wall-chosen time), each message with an attachment: the vehicle time it was published
    at, its number among its sender's messages and among its key's; the counts per key go to the simulator
    with every grant (`published`);
  - receives on one subscriber of the whole flight's keys, declared at the start, and holds every message;
    at each stop the simulator says how many messages of each key the others had published by the tick before
    (`take`): the mesh waits until it holds all of them, then draws each one's fate from the impairment keyed
    by (sender, number) and releases it at its publication's vehicle time plus its latency, on the event loop's
    clock (the vehicles' in lockstep): at the earliest the stop a tick after it was published;
  - meets its peers before anything counts (`meet`): a publication Zenoh has not matched to a subscriber yet
    is lost, so every process says hello until it has heard every other and every other has heard it.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import struct
import threading
import time
import zlib
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.errors import LinkError
from etasmc_sitl.impairment import DelayLine, Impairment
from etasmc_sitl.mesh import messages as msg

log = logging.getLogger(__name__)

Handler = Callable[[str, bytes, float], None]     # (the key's last part, payload, arrival: the loop's clock)
STEP = struct.Struct("<dII")                      # attachment: vehicle time published, sender's number, key's
MEET_PERIOD_S = 0.05                              # wall: hellos this often until every peer is met
HELLO = "hello"


@dataclass
class Counter:
    messages: int = 0
    bytes: int = 0

    def add(self, n: int) -> None:
        self.messages += 1
        self.bytes += n


def zenoh_config(listen: str, connect: list[str]):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


class Mesh:
    """`async with Mesh(run, listen, connect) as mesh`: publish and subscribe on one flight's keys."""

    def __init__(self, run: str, listen: str, connect: list[str] | None = None, *,
                 impairment: Impairment | None = None, name: str = "", stepped: bool = False) -> None:
        """`impairment`: what every link into this process does to the messages; each sending peer gets its own
        copy of it (its own draws, seeded from this one's seed and the peer's name). `stepped`: this process
        flies in lockstep as participant `name` (module docstring)."""
        self.keys = msg.keys(run)
        self.base = f"{msg.ROOT}/{run}"
        self.name = name
        self.stepped = stepped
        self.listen = listen
        self.connect = list(connect or [])
        self.impairment = impairment or Impairment()
        self.sent: dict[str, Counter] = defaultdict(Counter)
        self.received: dict[str, Counter] = defaultdict(Counter)
        self.dropped: dict[str, int] = defaultdict(int)
        self.latency_s: list[float] = []          # states: sender's send -> this handler (one machine only)
        self.most_peers = 0                       # the most direct peers seen (note_peers)
        self._links: dict[str, Impairment] = {}
        self._line = DelayLine()                  # delayed messages, released in order (ties in arrival order)
        self._timer: asyncio.TimerHandle | None = None
        self._session = None
        self._publishers: dict[str, object] = {}
        self._subscribers: list = []
        self._loop: asyncio.AbstractEventLoop | None = None
        # lockstep (stepped): "before", "on" (between begin_steps and end_steps), then "after" (real time) or
        # "over" (this process left: nothing more is delivered)
        self.steps = "before"
        self._to_loop: Callable[[float], float] = lambda t: t
        self._vehicle_time: Callable[[], float] = lambda: 0.0
        self.published: dict[str, int] = {}          # key (after the flight's base) -> messages published in steps
        self._sender_seq = 0
        self._handlers: dict[str, Handler] = {}
        self._cv = threading.Condition()
        self._held: dict[str, dict[int, tuple]] = defaultdict(dict)   # key -> its number -> the message
        self._taken: dict[str, int] = defaultdict(int)                # key -> messages taken so far
        self._hellos: dict[str, set[str]] = {}       # peer -> the peers it said it heard
        self.held_back = 0                            # not sent: published before the steps began
        self.unstepped = 0                            # received without an attachment while in steps: ignored
        self.after_steps = 0                          # received after this process left lockstep: dropped unread

    async def __aenter__(self) -> Mesh:
        import zenoh

        self._loop = asyncio.get_running_loop()
        try:
            self._session = await asyncio.to_thread(zenoh.open, zenoh_config(self.listen, self.connect))
        except zenoh.ZError as exc:
            raise LinkError(f"middleware: cannot open a Zenoh session listening on {self.listen!r}, connecting to "
                            f"{self.connect}: {exc}") from None
        if self.stepped:
            self._subscribers.append(self._session.declare_subscriber(f"{self.base}/**", self._on_held,
                                                                      allowed_origin=zenoh.Locality.REMOTE))
        return self

    async def __aexit__(self, *exc) -> None:
        if self._timer is not None:
            self._timer.cancel()
        session, self._session = self._session, None
        for s in self._subscribers:
            s.undeclare()
        self._subscribers.clear()
        self._publishers.clear()
        if session is not None:
            await asyncio.to_thread(session.close)

    # ------------------------------------------------------------------ out
    def _publisher(self, kind: str, suffix: str):
        key = self.keys[kind] + (f"/{suffix}" if suffix else "")
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self._session.declare_publisher(key)
        return pub

    def publish(self, kind: str, payload: bytes, suffix: str = "") -> None:
        """Put `payload` on this flight's `kind` key (with `/suffix`: one follower's). A subscriber Zenoh does not
        know of yet (its declaration still on its way) does not get it. Stepped: not sent before the steps
        began; during them, with its attachment, counted (module docstring)."""
        if self.stepped and self.steps == "before":
            self.held_back += 1
            return
        if self.stepped and self.steps == "on":
            key = kind + (f"/{suffix}" if suffix else "")
            n = self.published[key] = self.published.get(key, 0) + 1
            self._sender_seq += 1
            att = STEP.pack(self._vehicle_time(), self._sender_seq, n) + self.name.encode()
            self._publisher(kind, suffix).put(payload, attachment=att)
        else:
            self._publisher(kind, suffix).put(payload)
        self.sent[kind].add(len(payload))

    def matched(self, kind: str, suffix: str = "") -> bool:
        """Some other peer subscribes to `kind` (/suffix), as far as Zenoh knows now."""
        return bool(self._publisher(kind, suffix).matching_status.matching)

    # ------------------------------------------------------------------ in
    def subscribe(self, kind: str, handler: Handler) -> None:
        """`handler(suffix, payload, arrival)` in the event loop for every `kind` message of another peer."""
        import zenoh

        if self.stepped:                             # the flight's one subscriber holds them (`_on_held`)
            self._handlers[kind] = handler
            return
        base = self.keys[kind]
        loop = self._loop

        def on_sample(sample) -> None:               # a Zenoh thread
            key = str(sample.key_expr)
            suffix = key[len(base) + 1:] if key.startswith(base + "/") else ""
            loop.call_soon_threadsafe(self._arrive, kind, suffix, sample.payload.to_bytes(), handler)

        expr = base if kind in ("leader", "command") else base + "/*"
        self._subscribers.append(self._session.declare_subscriber(expr, on_sample,
                                                                  allowed_origin=zenoh.Locality.REMOTE))

    def _link(self, kind: str, suffix: str) -> Impairment:
        """The impairment of the link from the peer that sent `kind`/`suffix` (one per sender)."""
        sender = suffix if kind in ("state", "status") else "ground"
        imp = self._links.get(sender)
        if imp is None:
            i = self.impairment
            imp = self._links[sender] = dataclasses.replace(i, seed=i.seed * 7919 + zlib.crc32(sender.encode()))
        return imp

    def _arrive(self, kind: str, suffix: str, payload: bytes, handler: Handler) -> None:
        now = self._loop.time()
        if self.impairment.active:
            release = self._link(kind, suffix).release_time(now)
            if release is None:
                self.dropped[kind] += 1
                return
            if release > now or len(self._line):
                self._line.push(release, (kind, suffix, payload, handler))
                self._arm()
                return
        self._deliver(kind, suffix, payload, handler)

    def _arm(self) -> None:
        """The timer for the next delayed message (on the event loop's clock, as every arrival time here)."""
        due = self._line.next_release_s()
        if due is None:
            return
        if self._timer is not None:
            if self._timer.when() <= due:
                return
            self._timer.cancel()
        self._timer = self._loop.call_at(due, self._drain)

    def _drain(self) -> None:
        if self._timer is not None:          # called at once (`take`): the timer for a later release is re-armed
            self._timer.cancel()
        self._timer = None
        for item in self._line.pop_due(self._loop.time()):
            self._deliver(*item)
        self._arm()

    def _deliver(self, kind: str, suffix: str, payload: bytes, handler: Handler) -> None:
        if self._session is None:
            return
        now = self._loop.time()
        self.received[kind].add(len(payload))
        if kind == "state" and len(payload) == msg.STATE.size:
            sent_ns = msg.STATE.unpack_from(payload)[2]
            self.latency_s.append(msg.now_ns() * 1e-9 - sent_ns * 1e-9)
        try:
            handler(suffix, payload, now)
        except (ValueError, KeyError, TypeError, struct.error) as exc:   # a malformed message: dropped, never fatal
            self.dropped[kind] += 1
            log.warning("middleware: malformed %s message from %r dropped: %s", kind, suffix, exc)

    # ------------------------------------------------------------------ lockstep (stepped)
    def _on_held(self, sample) -> None:
        """Every message of the flight (a Zenoh thread): a hello noted, a stepped one held for `take`."""
        rel = str(sample.key_expr)[len(self.base) + 1:]
        kind, _, suffix = rel.partition("/")
        payload = sample.payload.to_bytes()
        if kind == HELLO:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                said = json.loads(payload)
                with self._cv:
                    self._hellos[str(said["name"])] = {str(n) for n in said["heard"]}
            return
        att = sample.attachment
        att = att.to_bytes() if att is not None else b""
        with self._cv:
            if self.steps == "over":            # this process left lockstep, its flight done
                self.after_steps += 1
            elif self.steps == "after":         # real time again: as a mesh out of lockstep receives it
                self._loop.call_soon_threadsafe(self._arrive_now, kind, suffix, payload)
            elif len(att) >= STEP.size:
                t_pub, sender_seq, n = STEP.unpack_from(att)
                self._held[rel][n] = (t_pub, att[STEP.size:].decode(errors="replace"), sender_seq, kind, suffix,
                                      payload)
                self._cv.notify_all()
            else:                              # from a process not (or no longer) in lockstep: not counted
                self.unstepped += 1

    def _arrive_now(self, kind: str, suffix: str, payload: bytes) -> None:
        handler = self._handlers.get(kind)
        if handler is not None and self._session is not None:
            self._arrive(kind, suffix, payload, handler)

    async def meet(self, names: list[str], timeout_s: float) -> None:
        """Say hello (wall clock, before lockstep) until every process in `names` has been heard and has said it
        heard this one: from then on what one publishes reaches the others' subscribers (LinkError naming those
        not met after `timeout_s`)."""
        others = set(names) - {self.name}
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cv:
                heard = set(self._hellos)
                met = others <= heard and all(self.name in self._hellos[n] for n in others)
            # the last hello (once met) tells every peer it was heard
            self._publisher(HELLO, self.name).put(json.dumps({"name": self.name, "heard": sorted(heard)}).encode())
            if met:
                return
            if time.monotonic() > deadline:
                missing = sorted(n for n in others if n not in heard or self.name not in self._hellos[n])
                raise LinkError(f"middleware: {self.name} did not meet {', '.join(missing)} within {timeout_s:g} s "
                                "(wall): a peer that is not met could lose what is published to it")
            await asyncio.sleep(MEET_PERIOD_S)

    def begin_steps(self, vehicle_time: Callable[[], float], to_loop: Callable[[float], float]) -> None:
        """This process joined lockstep: publications count from now on, stamped with `vehicle_time()`; a release
        at vehicle time v is `to_loop(v)` on the event loop's clock."""
        self._vehicle_time, self._to_loop = vehicle_time, to_loop
        self.steps = "on"

    def end_steps(self, deliver: bool = True) -> None:
        """Lockstep is over. `deliver` (the simulator ended it: the flight goes on in real time): what is held
        goes to its handlers now, in its order, and what comes from now on as it comes. Not `deliver` (this
        process left, its flight done): what is held and what comes is dropped unread (`after_steps`), so what
        the host still delivered at the end changes no count."""
        if not self.stepped or self.steps in ("after", "over"):
            return
        with self._cv:
            self.steps = "after" if deliver else "over"
            rest = sorted((item for held in self._held.values() for item in held.values()),
                          key=lambda it: (it[0], it[1], it[2]))
            self._held.clear()
            if not deliver:
                self.after_steps += len(rest)
                return
        for _t, _sender, _seq, kind, suffix, payload in rest:
            self._loop.call_soon(self._arrive_now, kind, suffix, payload)

    def take(self, expected: dict[str, int], timeout_s: float) -> dict[str, int]:
        """At a stop (the event loop's thread, blocking): wait until every message the others had published by the
        tick before (`expected`: key -> count, the simulator's) is held, then release each at its publication's
        vehicle time plus its latency (keyed draws: `Impairment.keyed_release`), on the loop's clock, ahead of
        the loop's timers due now. Returns what did not come within `timeout_s` of wall time (given up)."""
        def missing() -> dict[str, int]:
            out = {}
            for key, n in expected.items():
                held, k = self._held.get(key, {}), self._taken[key]
                while k < n and k + 1 in held:
                    k += 1
                if k < n:
                    out[key] = n - k
            return out

        with self._cv:
            self._cv.wait_for(lambda: not missing(), timeout_s)
            lost = missing()
            batch = []
            for key, n in expected.items():
                held = self._held.get(key, {})
                for k in range(self._taken[key] + 1, n + 1):
                    if k in held:
                        batch.append(held.pop(k))
                self._taken[key] = max(self._taken[key], n)
        batch.sort(key=lambda it: (it[0], it[1], it[2]))
        for t_pub, sender, sender_seq, kind, suffix, payload in batch:
            handler = self._handlers.get(kind)
            if handler is None:
                continue                     # a kind this process does not listen to
            release = self._link(kind, suffix).keyed_release(t_pub, sender, sender_seq)
            if release is None:
                self.dropped[kind] += 1
                continue
            self._line.push(self._to_loop(release), (kind, suffix, payload, handler))
        if batch:
            self._loop.call_soon(self._drain)
        return lost

    # ------------------------------------------------------------------ what it did
    @property
    def zid(self) -> str:
        """This session's Zenoh id."""
        return str(self._session.zid())

    def peer_ids(self) -> set[str]:
        """The Zenoh ids of the peers this session is connected to directly."""
        return {str(z) for z in self._session.info.peers_zid()} if self._session is not None else set()

    def peers(self) -> int:
        return len(self.peer_ids())

    def note_peers(self) -> int:
        """The direct peers now, kept as `most_peers` if more than before: at a flight's end the others may have
        closed their sessions already, so the flight reports the most it had."""
        n = self.peers()
        self.most_peers = max(self.most_peers, n)
        return n

    def counts(self) -> dict:
        """Messages and payload bytes per kind sent, received and dropped; state latency median and p95 (ms)."""
        lat = sorted(self.latency_s)

        def q(p: float) -> float:
            return 1e3 * lat[min(len(lat) - 1, int(p * len(lat)))] if lat else math.nan

        return {"sent": {k: vars(c).copy() for k, c in sorted(self.sent.items())},
                "received": {k: vars(c).copy() for k, c in sorted(self.received.items())},
                "dropped": dict(sorted(self.dropped.items())),
                "state_latency_ms": {"median": q(0.5), "p95": q(0.95), "n": len(lat)}}
