"""Link impairment: datagram loss, latency and jitter, seeded, one instance per direction per link (the
simulator's MAVLink links and the decentralized followers' middleware, `mesh`).

Imitates a Wi-Fi link: each datagram is dropped with probability `loss`, otherwise delivered after
`latency_s + U(-jitter_s, +jitter_s)` (never negative) of wall-clock time, and never before the
datagram sent ahead of it (Wi-Fi rarely reorders, and MAVLink sequence numbers would show it).
Latency is wall-clock time whatever the speed factor: it is the network's, not the vehicle's.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass, field
from typing import Any

from etasmc_sitl.lockstep import seed_of


@dataclass(slots=True)
class Impairment:
    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0
    dropped: int = 0
    passed: int = 0
    _rng: random.Random = field(init=False, repr=False)
    _last_release_s: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.latency_s > 0 or self.jitter_s > 0

    def release_time(self, now_s: float) -> float | None:
        """When a datagram handed over at `now_s` arrives, or None when it is lost."""
        return self._release(now_s, self._rng)

    def _release(self, now_s: float, rng: random.Random) -> float | None:
        if self.loss > 0.0 and rng.random() < self.loss:
            self.dropped += 1
            return None
        self.passed += 1
        delay = self.latency_s
        if self.jitter_s > 0.0:
            delay += rng.uniform(-self.jitter_s, self.jitter_s)
        release = max(now_s + max(delay, 0.0), self._last_release_s)
        self._last_release_s = release
        return release

    def keyed_release(self, now_s: float, *key) -> float | None:
        """`release_time` with its draws taken from a seed of this link's seed and `key` (e.g. sender and sequence
        number) instead of the link's running sequence: the same message gets the same fate whatever else was
        drawn before it (lockstep: the draws are a function of what is sent, not of the order the host delivered
        it in). A link's messages keep their order (never released before the one handed over ahead of it)."""
        return self._release(now_s, random.Random(seed_of(self.seed, *key)))


class DelayLine:
    """Datagrams waiting for their release time (a heap; ties keep insertion order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Any]] = []
        self._seq = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, release_s: float, item: Any) -> None:
        heapq.heappush(self._heap, (release_s, next(self._seq), item))

    def next_release_s(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_s: float) -> list[Any]:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= now_s:
            out.append(heapq.heappop(heap)[2])
        return out
