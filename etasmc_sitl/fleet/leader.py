"""The virtual leader UAV0: a trajectory in the paper frame, as a function of mission time."""

from __future__ import annotations

import numpy as np

from etasmc_sitl.fleet.mission import SequenceSpec


class VirtualLeader:
    """Hover at `leader_start` for `form_up_s`, go straight to `leader_end` at `leader_speed_m_s` (speed
    ramped at `leader_accel_m_s2` both ways: a trapezoidal profile), hover.

    `state(t)` returns (x0, u0) in the paper frame: position (m) and velocity (m/s), t in seconds of
    mission time (vehicle clock, 0 when the law starts).
    """

    def __init__(self, seq: SequenceSpec) -> None:
        self._a = np.asarray(seq.leader_start, float)
        self._b = np.asarray(seq.leader_end, float)
        self._t_move = seq.form_up_s
        self._move_s = seq.move_s
        dist = seq.move_distance_m
        self._dir = (self._b - self._a) / dist if dist > 0 else np.zeros(3)
        self._acc = seq.leader_accel_m_s2
        self._vmax = min(seq.leader_speed_m_s, float(np.sqrt(dist * self._acc)))   # triangular when short
        self._ramp_s = self._vmax / self._acc
        self._dist = dist
        self.duration_s = seq.law_duration_s

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s = t_s - self._t_move
        if s <= 0:
            return self._a.copy(), np.zeros(3)
        if s >= self._move_s:
            return self._b.copy(), np.zeros(3)
        a, vmax, ramp, T = self._acc, self._vmax, self._ramp_s, self._move_s
        if s < ramp:                          # speeding up
            d, v = 0.5 * a * s * s, a * s
        elif s <= T - ramp:                   # cruising
            d, v = 0.5 * a * ramp * ramp + vmax * (s - ramp), vmax
        else:                                 # slowing down
            r = T - s
            d, v = self._dist - 0.5 * a * r * r, a * r
        return self._a + self._dir * d, self._dir * v

    def phase(self, t_s: float) -> str:
        s = t_s - self._t_move
        return "form_up" if s <= 0 else ("move" if s < self._move_s else "hover")
