"""The ground station's clocks, pure: no I/O, no asyncio, no clock read here (every time is an argument).

- `VehicleClock`: one vehicle's clock (its ODOMETRY stamps, time since boot) against the ground station's
  monotonic clock (the event loop's: wall time in real time, vehicle time in lockstep), from its last samples'
  stamps and arrivals: how far it leads, and how fast it runs.
- `TickSchedule`: the law's ticks on one clock, and which one to serve given the newest sample.
- `extrapolate`: a sample's position moved in time by its measured velocity, within a horizon.

The design of the ticks (what waits for what, and what a late or lost sample costs) is in
`etasmc_sitl.fleet.ticker`'s docstring.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

CLOCK_WINDOW = 32             # samples: VehicleClock's window
CATCH_UP_PERIODS = 8          # a ground station this many law periods behind its samples serves each tick


class VehicleClock:
    """A vehicle's clock (its ODOMETRY stamps) against this machine's monotonic wall clock, from the last
    `window` samples' stamps and arrivals:

    `lead_s`: how far the vehicle's clock is ahead of wall time x speed (speed: the simulator's factor, 1 for
    real vehicles), the largest `stamp - arrival x speed` of the window, i.e. its least delayed sample. It
    holds the link's smallest delay as a constant, so it is no clock sync; but two vehicles' leads differ by
    the difference of their clocks (their boot times), which is what puts one vehicle's stamp on another's
    clock (`lead_j - lead_i`), the arrivals' jitter filtered out by the maximum.

    `rate`: vehicle seconds per wall second over the window (the speed factor when the simulator keeps up; less
    when it cannot, and then a vehicle's next sample comes later than the speed factor says).

    A window of samples, not for ever: a simulator that runs slower than its speed factor drifts against the
    wall clock, the same for every vehicle it runs."""

    def __init__(self, speed: float = 1.0, window: int = CLOCK_WINDOW) -> None:
        self.speed = float(speed)
        self.window = int(window)
        self.samples = 0
        self._max: deque[tuple[int, float]] = deque()     # (sample index, lead), leads decreasing
        self._recent: deque[tuple[float, float]] = deque(maxlen=self.window)   # (stamp, arrival)

    def add(self, stamp_s: float, arrival_wall_s: float) -> None:
        lead = stamp_s - arrival_wall_s * self.speed
        q = self._max
        while q and q[-1][1] <= lead:
            q.pop()
        q.append((self.samples, lead))
        self.samples += 1
        if q[0][0] <= self.samples - 1 - self.window:
            q.popleft()
        self._recent.append((stamp_s, arrival_wall_s))

    @property
    def lead_s(self) -> float:
        """NaN before the first sample."""
        return self._max[0][1] if self._max else math.nan

    @property
    def rate(self) -> float:
        """NaN before two samples a wall instant apart."""
        if len(self._recent) < 2:
            return math.nan
        (s0, w0), (s1, w1) = self._recent[0], self._recent[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else math.nan



@dataclass
class TickSchedule:
    """The law's ticks on one clock (a vehicle's ODOMETRY stamps, or the mocap clock), seconds: tick k is for
    t_k = t0_s + k * period_s (no accumulated sum), and which one to serve (module docstring). Pure: it is
    told the newest sample's stamp and arrival and reads no clock. `sample_period_s` is the clock's samples'
    (the telemetry's); from it the tolerance on a stamp, how long a tick waits for its own sample past
    t_k, how old a sample may be to stand in for a missing one, and the extrapolation horizon."""

    t0_s: float
    period_s: float
    sample_period_s: float
    catch_up_s: float = math.nan    # how far behind the newest sample a tick is still served (NaN: horizon_s)
    k: int = 0                      # the next tick to serve
    last_k: int | None = None       # the last one served
    served: int = 0
    skipped: int = 0
    extrapolated: int = 0           # served before their own sample arrived
    caught_up: int = 0              # served after a sample of a later tick's time was in (the ground station late)

    @property
    def tolerance_s(self) -> float:
        """A sample stamped this little before t_k is t_k's."""
        return 0.25 * self.sample_period_s

    @property
    def grace_s(self) -> float:
        """How far past t_k (estimated) the tick waits for its own sample."""
        return 0.5 * self.sample_period_s

    @property
    def horizon_s(self) -> float:
        """The furthest a sample is moved in time (either way)."""
        return 2.0 * self.sample_period_s

    @property
    def behind_s(self) -> float:
        """How far behind the newest sample a tick may be and still be served (`catch_up_s`, else the horizon)."""
        return self.catch_up_s if math.isfinite(self.catch_up_s) else self.horizon_s

    @property
    def stand_in_s(self) -> float:
        """How far before t_k the newest sample may be to serve tick k without its own: one sample missing."""
        return self.sample_period_s + self.tolerance_s

    def target_s(self, k: int | None = None) -> float:
        return self.t0_s + (self.k if k is None else k) * self.period_s

    def due(self, newest_s: float) -> bool:
        """Tick k's own sample (or a newer one) is in."""
        return newest_s >= self.target_s() - self.tolerance_s

    def wake_wall_s(self, newest_s: float, newest_wall_s: float, rate: float) -> float | None:
        """When (wall, the arrival's clock) to stop waiting for tick k's own sample and serve it on the newest
        one: the clock, estimated as the newest stamp plus the wall time since its arrival x `rate` (vehicle s
        per wall s, as measured: a simulator may run slower than its speed factor), reaches t_k + grace. None
        when more than one sample is missing (t_k more than `stand_in_s` past the newest): the tick waits for
        data (and is skipped if the next tick's sample is in by then)."""
        t = self.target_s()
        if t - newest_s > self.stand_in_s:
            return None
        return newest_wall_s + (t + self.grace_s - newest_s) / rate

    def newest_due(self, newest_s: float) -> int:
        """The newest tick whose sample (stamped `newest_s` or earlier) is in."""
        return math.floor((newest_s + self.tolerance_s - self.t0_s) / self.period_s)

    def next_k(self, newest_s: float) -> int:
        """The tick to serve now, the newest sample stamped `newest_s`: tick k, also when samples of later ticks
        are already in (the ground station fell behind) as long as t_k is at most `behind_s` before the newest
        sample; further behind, the newest tick due (the ones between are skipped)."""
        if newest_s - self.target_s() <= self.behind_s + self.tolerance_s:
            return self.k
        return max(self.k, self.newest_due(newest_s))

    def take(self, newest_s: float, extrapolated: bool = False) -> tuple[int, float, float]:
        """Serve `next_k(newest_s)` (the ticks skipped, and a tick served late, counted): (k, t_k, dt_s since
        the last tick served)."""
        k = self.next_k(newest_s)
        self.skipped += k - self.k
        self.caught_up += self.newest_due(newest_s) > k
        dt = self.period_s if self.last_k is None else (k - self.last_k) * self.period_s
        self.last_k, self.k = k, k + 1
        self.served += 1
        self.extrapolated += bool(extrapolated)
        return k, self.target_s(k), dt

    def counts(self) -> dict[str, int]:
        return {"served": self.served, "skipped": self.skipped, "extrapolated": self.extrapolated,
                "caught_up": self.caught_up}


def extrapolate(pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s, horizon_s: float) -> np.ndarray:
    """Samples' positions (3,) or (M, 3) moved by `dt_s` (one per sample, clipped to +- horizon_s) at their
    measured velocities (the same shape); a sample whose velocity or dt is not finite (none measured yet)
    unmoved. Plain floats inside: a tick moves two or three samples, where numpy's per-call cost dominates."""
    pos = np.asarray(pos_m, float)
    rows = pos.reshape(-1, 3).tolist()
    vels = np.asarray(vel_m_s, float).reshape(-1, 3).tolist()
    dts = np.asarray(dt_s, float).reshape(-1).tolist()
    for row, (vx, vy, vz), dt in zip(rows, vels, dts, strict=True):
        dt = min(max(dt, -horizon_s), horizon_s)
        if math.isfinite(dt) and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz):
            row[0] += vx * dt
            row[1] += vy * dt
            row[2] += vz * dt
    return np.array(rows).reshape(pos.shape)
