"""A vehicle's telemetry as the ground station holds it: latest-value holders the law's ticks read without
awaiting (`Latest`), one ODOMETRY sample (`Sample`) and its short history. No MAVSDK here: the pumps that fill
these are `link.vehicles.pump` (MAVSDK) or a test's fake link.

Times: a sample's `time_s` is the vehicle's clock (ODOMETRY's time since boot); `wall_s` is the ground
station's clock at its arrival, the event loop's time (`timebase.now()`): the wall clock in real time, the
vehicles' clock in lockstep (`timebase`).
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from etasmc_sitl import rotations
from etasmc_sitl.fleet.clock import VehicleClock

NO_HEALTH_REPORT = "no health report yet"
HISTORY_SAMPLES = 32          # ODOMETRY samples kept per vehicle (Latest.history): 320 ms at 100 Hz, 640 at 50
STATUS_TEXTS_KEPT = 20


@dataclass(frozen=True)
class Sample:
    """One ODOMETRY sample as the pump took it: its stamp (vehicle clock), position (local NED), velocity (body
    FRD, with the attitude that rotates it) and arrival (the ground station's clock, `timebase.now()`)."""

    time_s: float
    pos_ned_m: np.ndarray
    vel_body_frd_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    wall_s: float

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return body_to_ned(self.q_wxyz, self.vel_body_frd_m_s)


@dataclass
class Latest:
    """Latest values of one vehicle's telemetry (local NED of that vehicle, SI units)."""

    pos_ned_m: np.ndarray | None = None
    vel_body_frd_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    time_s: float | None = None              # vehicle clock (ODOMETRY time since boot)
    pos_time_s: float | None = None          # vehicle clock of the position above (its ODOMETRY stamp)
    wall_s: float = 0.0                      # the ground station's clock at the last position update
    clock_track: VehicleClock = field(default_factory=VehicleClock)   # its clock against the ground station's
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    home_lat_lon_alt: tuple[float, float, float] | None = None
    home_local_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # home in this vehicle's local frame
    health_ok: bool = False
    health_detail: str = NO_HEALTH_REPORT
    battery_percent: float = math.nan        # 0-100, NaN until the first BATTERY_STATUS
    battery_v: float = math.nan
    status_texts: list[str] = field(default_factory=list)   # the vehicle's last STATUSTEXTs (bounded)
    clock: asyncio.Event = field(default_factory=asyncio.Event)   # set on every position update
    history: deque[Sample] = field(default_factory=lambda: deque(maxlen=HISTORY_SAMPLES))   # the newest last

    def add_sample(self, time_s: float, pos_ned_m: np.ndarray, vel_body_frd_m_s: tuple[float, float, float],
                   q_wxyz: tuple[float, float, float, float], arrival_s: float) -> None:
        """One ODOMETRY sample (stamp, local NED position, body FRD velocity, attitude) arrived at `arrival_s` of
        the ground station's clock: the latest values, the clock track, the history; wakes the law's ticks."""
        self.time_s = self.pos_time_s = time_s
        self.pos_ned_m = pos_ned_m
        self.vel_body_frd_m_s = vel_body_frd_m_s
        self.q_wxyz = q_wxyz
        self.wall_s = arrival_s
        self.clock_track.add(time_s, arrival_s)
        self.history.append(Sample(time_s, pos_ned_m, vel_body_frd_m_s, q_wxyz, arrival_s))
        self.clock.set()

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        """Velocity in this vehicle's local NED (rotated from body FRD on demand: the pump stays cheap)."""
        return body_to_ned(self.q_wxyz, self.vel_body_frd_m_s)

    def sample_at(self, t_s: float, tolerance_s: float = 0.0) -> Sample | None:
        """The newest sample of `history` stamped at or before t_s (+ tolerance_s: stamps are whole microseconds),
        else the oldest kept (t_s before the history); None before the first sample."""
        h = self.history
        for n in range(len(h) - 1, -1, -1):
            if h[n].time_s <= t_s + tolerance_s:
                return h[n]
        return h[0] if h else None


def body_to_ned(q_wxyz: tuple[float, float, float, float], v_frd: tuple[float, float, float]) -> np.ndarray:
    """Rotate a body-FRD vector into NED with the attitude quaternion (body -> NED); NaN when the
    quaternion is not a finite, non-zero one (no attitude received yet)."""
    n = math.sqrt(sum(c * c for c in q_wxyz))
    if not math.isfinite(n) or n == 0.0:
        return np.full(3, math.nan)
    return np.array(rotations.body_to_ned(tuple(c / n for c in q_wxyz), v_frd))
