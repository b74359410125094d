"""The virtual leader UAV0: a trajectory in the paper frame, as a function of mission time."""

from __future__ import annotations

import numpy as np

from etasmc_sitl.fleet.mission import SequenceSpec


class VirtualLeader:
    """Hover at `leader_start` for `form_up_s`, go straight to `leader_end` at `leader_speed_m_s`, hover.

    `state(t)` returns (x0, u0) in the paper frame: position (m) and velocity (m/s), t in seconds of
    mission time (vehicle clock, 0 when the law starts).
    """

    def __init__(self, seq: SequenceSpec) -> None:
        self._a = np.asarray(seq.leader_start, float)
        self._b = np.asarray(seq.leader_end, float)
        self._t_move = seq.form_up_s
        self._move_s = seq.move_s
        self._vel = (self._b - self._a) / self._move_s if self._move_s > 0 else np.zeros(3)
        self.duration_s = seq.law_duration_s

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s = t_s - self._t_move
        if s <= 0:
            return self._a.copy(), np.zeros(3)
        if s >= self._move_s:
            return self._b.copy(), np.zeros(3)
        return self._a + self._vel * s, self._vel.copy()

    def phase(self, t_s: float) -> str:
        s = t_s - self._t_move
        return "form_up" if s <= 0 else ("move" if s < self._move_s else "hover")
