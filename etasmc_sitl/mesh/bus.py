"""One process's Zenoh session on the followers' network, in asyncio, with a seeded link impairment and counters.

Each process (the ground station and every follower's on-board computer) is a Zenoh peer: it listens on its
own endpoint and connects to the ground station's; Zenoh's gossip then connects the peers to one another, so
a follower's state goes straight to its neighbours, not through the ground station (multicast scouting is off:
two flights on one machine never meet). Zenoh delivers samples on its own threads; they are handed to the
event loop, where the impairment (`etasmc_sitl.impairment`, one per sending peer, as one Wi-Fi link each)
drops or delays them before the handler sees them. Counted per message kind: messages and payload bytes sent,
received, dropped by the impairment; and for states, the latency from the sender's send to the handler.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
import struct
import zlib
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.errors import LinkError
from etasmc_sitl.impairment import DelayLine, Impairment
from etasmc_sitl.mesh import messages as msg

log = logging.getLogger(__name__)

Handler = Callable[[str, bytes, float], None]     # (the key's last part, payload, arrival: the loop's clock)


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
                 impairment: Impairment | None = None) -> None:
        """`impairment`: what every link into this process does to the messages; each sending peer gets its own
        copy of it (its own draws, seeded from this one's seed and the peer's name)."""
        self.keys = msg.keys(run)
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

    async def __aenter__(self) -> Mesh:
        import zenoh

        self._loop = asyncio.get_running_loop()
        try:
            self._session = await asyncio.to_thread(zenoh.open, zenoh_config(self.listen, self.connect))
        except zenoh.ZError as exc:
            raise LinkError(f"middleware: cannot open a Zenoh session listening on {self.listen!r}, connecting to "
                            f"{self.connect}: {exc}") from None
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
        know of yet (its declaration still on its way) does not get it."""
        self._publisher(kind, suffix).put(payload)
        self.sent[kind].add(len(payload))

    def matched(self, kind: str, suffix: str = "") -> bool:
        """Some other peer subscribes to `kind` (/suffix), as far as Zenoh knows now."""
        return bool(self._publisher(kind, suffix).matching_status.matching)

    # ------------------------------------------------------------------ in
    def subscribe(self, kind: str, handler: Handler) -> None:
        """`handler(suffix, payload, arrival)` in the event loop for every `kind` message of another peer."""
        import zenoh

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
