"""The ground station's clock: the event loop's time, and every wait of the flight on it.

Every time the ground station keeps (a sample's arrival, a deadline, a poll, a silence) is the running event
loop's `time()` (`now()`), never `time.monotonic()` read beside it. With Python's own event loop that is the
wall clock; with `VirtualTimeLoop` (the flight logic's tests: a fake link on a virtual clock) time moves only
when every task waits, straight to the next timer, so a flight's rules run in milliseconds and no test of them
depends on the machine's load; in lockstep (`etasmc_sitl.fleet.lockstep`) the loop's time is the vehicles'.

The waits all have a deadline and an error that says what was awaited:
  wait_until(predicate, timeout_s, what)          the predicate, polled, within timeout_s of this clock
  wait_until_vehicle_time(predicate, links, ...)  within a deadline of the vehicles' own time (ODOMETRY stamps)
  wait_vehicle_time(v, t_s, timeout_s)            until a sample stamped t_s or later has arrived
"""

from __future__ import annotations

import asyncio
import math
import selectors
from collections.abc import Callable
from typing import Any

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.lockstep import participant

POLL_S = 0.02


def now() -> float:
    """The ground station's clock: the running event loop's time (seconds; only differences mean anything)."""
    return asyncio.get_running_loop().time()


def poll_delay(poll_s: float) -> float:
    """How long to sleep for the next poll: `poll_s`, or in lockstep to the next multiple of `poll_s` of the
    vehicles' own clock, so that a wait sees a change at the same vehicle time whenever it began."""
    p = participant()
    if p is None:
        return poll_s
    k = math.floor(p.t_s / poll_s + 1e-6)          # the grid point at or just before now (float rounding)
    return (k + 1) * poll_s - p.t_s


async def wait_until(predicate: Callable[[], Any], timeout_s: float | None, what: str, poll_s: float = POLL_S) -> None:
    """Poll `predicate()` (reads latest-value holders) until true, or LinkError naming `what` after `timeout_s`
    of this clock (None: no deadline)."""
    try:
        async with asyncio.timeout(timeout_s):
            while not predicate():
                await asyncio.sleep(poll_delay(poll_s))
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.3g} s (wall) waiting for {what}") from None


async def wait_until_vehicle_time(predicate: Callable[[], Any], links: list, vehicle_s: float, what: str, *,
                                  silence_wall_s: float, max_wall_s: float, poll_s: float = POLL_S) -> None:
    """Poll `predicate()` until true under a deadline of `vehicle_s` of vehicle time, as PX4 measures its own
    timeouts: the time the fastest of `links`' clocks (their ODOMETRY stamps) moved on since the call. A
    simulator that runs slower than its speed factor (a loaded machine) gets the vehicle time it was promised,
    not a wall-time guess of it. LinkError naming `what` at the deadline, when no link's clock moved for
    `silence_wall_s` of this clock (a dead link or simulator), or after `max_wall_s` whatever the clocks say."""
    start = [v.latest.time_s for v in links]
    t_wall0 = moved_wall = now()
    newest = list(start)

    def elapsed() -> float:
        return max((v.latest.time_s - s for v, s in zip(links, start)
                    if s is not None and v.latest.time_s is not None), default=0.0)

    while not predicate():
        t = now()
        clocks = [v.latest.time_s for v in links]
        if clocks != newest:
            newest, moved_wall = clocks, t
        waited = elapsed()
        if waited >= vehicle_s:
            raise LinkError(f"timed out after {vehicle_s:.3g} s of vehicle time ({t - t_wall0:.3g} s wall) "
                            f"waiting for {what}")
        if t - moved_wall > silence_wall_s:
            raise LinkError(f"no telemetry for {silence_wall_s:.3g} s (wall), {waited:.3g} of {vehicle_s:.3g} s "
                            f"of vehicle time into waiting for {what}")
        if t - t_wall0 > max_wall_s:
            raise LinkError(f"timed out after {max_wall_s:.3g} s (wall; {waited:.3g} of {vehicle_s:.3g} s of "
                            f"vehicle time) waiting for {what}")
        await asyncio.sleep(poll_delay(poll_s))


async def wait_vehicle_time(v: Any, t_s: float, timeout_s: float) -> None:
    """Until a position stamped at vehicle time >= t_s has arrived on `v` (a link with `latest` and `sysid`), or
    LinkError after `timeout_s` of this clock."""
    lt = v.latest
    try:
        async with asyncio.timeout(timeout_s):
            if participant() is not None:
                # lockstep: noticed on the polls' grid of vehicle time, not at whichever stop brought the sample
                # (an answer to one of MAVSDK's own wall-clock requests makes a stop at a time the wall clock chose)
                while lt.pos_time_s is None or lt.pos_time_s < t_s:
                    await asyncio.sleep(poll_delay(POLL_S))
                return
            while lt.pos_time_s is None or lt.pos_time_s < t_s:
                lt.clock.clear()
                await lt.clock.wait()
    except TimeoutError:
        raise LinkError(f"vehicle {v.sysid}: no telemetry for {timeout_s:.3g} s (wall) while waiting for vehicle "
                        f"time {t_s:.3f} s (last {lt.time_s})") from None


# ---------------------------------------------------------------------- a virtual clock
class _VirtualSelector(selectors.BaseSelector):
    """The loop's selector, but a wait with a deadline moves the virtual clock to that deadline at once instead of
    sleeping (real file descriptors still answer first; a wait without a deadline blocks for real: threads and
    signals still wake the loop)."""

    def __init__(self, clock: "VirtualTimeLoop") -> None:
        self._real = selectors.DefaultSelector()
        self._clock = clock

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def select(self, timeout=None):
        ready = self._real.select(0)
        if ready or timeout == 0:
            return ready
        if timeout is None:
            return self._real.select(None)
        self._clock.advance(timeout)
        return []

    def close(self):
        self._real.close()

    def get_map(self):
        return self._real.get_map()


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on a virtual clock: `time()` starts at `start_s` and moves only when every task waits, to
    the next timer. For tests of the flight's logic (a fake link, no thread, no socket): `asyncio.Runner(
    loop_factory=VirtualTimeLoop)`. A thread (run_in_executor) would see the virtual clock rush past it: keep
    them out of what runs on this loop."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self._virtual_s = float(start_s)
        super().__init__(_VirtualSelector(self))

    def time(self) -> float:
        return self._virtual_s

    def advance(self, seconds: float) -> None:
        if seconds > 0:
            self._virtual_s += seconds


def run_virtual(main, start_s: float = 1000.0):
    """`asyncio.run(main)` on a `VirtualTimeLoop`."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(start_s)) as runner:
        return runner.run(main)


class Pace:
    """The vehicles' time against the ground station's clock: `speed` vehicle seconds per second of it (the
    simulator's speed factor in real time; 1 for real vehicles, and in lockstep, where the clock is theirs)."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = float(speed)

    def wall(self, vehicle_s: float, slack_s: float = 5.0) -> float:
        """A vehicle-time deadline on the ground station's clock (plus slack for start-up and the link)."""
        return vehicle_s / self.speed + slack_s

    async def within_vehicle_s(self, predicate: Callable[[], Any], links: list, vehicle_s: float, what: str,
                               vehicle_timeout_s: float) -> None:
        """`predicate()` within `vehicle_s` of the vehicles' own time (`wait_until_vehicle_time`): the take-off
        and landing deadlines, which a simulator slower than its speed factor must not cut short. Silence for
        `vehicle_timeout_s` ([safety]; at the speed factor, plus slack) or four times the deadline's estimate on
        this clock ends the wait anyway."""
        await wait_until_vehicle_time(predicate, links, vehicle_s, what,
                                      silence_wall_s=self.wall(vehicle_timeout_s, slack_s=1.0),
                                      max_wall_s=4.0 * self.wall(vehicle_s))
