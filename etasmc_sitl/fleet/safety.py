"""The flight's failure detector, pure: each safety rule a function of what was observed, returning a verdict.

No clock, no I/O, no asyncio: the ticks (`ticker.py`) and the landing observe, these judge, the flight acts
(`flight.py`: a stop lands everyone, a hold lands one, a takeover leaves the vehicle to its pilot). The rules:

  geofence            a follower outside [safety] geofence_radius_m of the leader's path, above
                      geofence_max_alt_m, or outside geofence_box                              -> GEOFENCE
  divergence          a follower more than max_error_m from its slot for divergence_time_s    -> DIVERGENCE
  saturation          commanded at the speed limit for max_saturation_s                       -> SATURATION
  takeover            a vehicle out of OFFBOARD without our command (its pilot, a failsafe)   -> TAKEN_OVER
  neighbour silence   a neighbour's position older than neighbour_timeout_s                   -> NEIGHBOUR_SILENT
  link loss           no position of its own for vehicle_timeout_s (the vehicle, or its mocap body)
                                                                                              -> LINK_LOST
Each verdict comes with the text a pilot reads (`Judgement.detail`), naming the value and the setting.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.fleet.modes import OFFBOARD


class SafetyStop(EtasmcError):
    """A safety rule's verdict (the geofence, the divergence watchdog, the takeover policy) ended the law phase."""

    def __init__(self, message: str, verdict: "Verdict") -> None:
        super().__init__(message)
        self.verdict = verdict


class Verdict(Enum):
    OK = "ok"
    GEOFENCE = "geofence"
    DIVERGENCE = "divergence"
    SATURATION = "saturation"
    TAKEN_OVER = "taken over"
    NEIGHBOUR_SILENT = "neighbour silent"
    LINK_LOST = "link lost"

    @property
    def stops_the_flight(self) -> bool:
        """The law phase ends and every vehicle lands (a takeover: as the policy says; a silent neighbour: this
        follower holds and lands alone)."""
        return self in (Verdict.GEOFENCE, Verdict.DIVERGENCE, Verdict.SATURATION, Verdict.LINK_LOST)


@dataclass(frozen=True)
class Judgement:
    verdict: Verdict
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.verdict is Verdict.OK


OK = Judgement(Verdict.OK)


def geofence(pos_m: np.ndarray, safety, leader_start_m, leader_end_m) -> Judgement:
    """Follower position (paper frame) against the fences of `safety` (a mission's SafetySpec)."""
    if safety.geofence_radius_m > 0:
        a = np.asarray(leader_start_m, float)[:2]
        b = np.asarray(leader_end_m, float)[:2]
        ab = b - a
        t = float(np.clip(np.dot(pos_m[:2] - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
        d = float(np.linalg.norm(pos_m[:2] - (a + t * ab)))
        if d > safety.geofence_radius_m:
            return Judgement(Verdict.GEOFENCE, f"{d:.1f} m from the leader's path (accepted: [safety] "
                                               f"geofence_radius_m = {safety.geofence_radius_m:g})")
    if safety.geofence_max_alt_m > 0 and pos_m[2] > safety.geofence_max_alt_m:
        return Judgement(Verdict.GEOFENCE, f"{pos_m[2]:.1f} m high (accepted: [safety] geofence_max_alt_m = "
                                           f"{safety.geofence_max_alt_m:g})")
    if safety.geofence_box:
        box = np.asarray(safety.geofence_box, float)
        if np.any(pos_m < box[:, 0]) or np.any(pos_m > box[:, 1]):
            return Judgement(Verdict.GEOFENCE, f"outside [safety] geofence_box = {safety.geofence_box}")
    return OK


@dataclass
class DivergenceWatch:
    """Divergence and saturation of one follower over mission time: how long its error has stayed above
    `max_error_m`, and its command at the speed limit (the state of the two rules; `observe` judges)."""

    max_error_m: float
    divergence_time_s: float
    max_saturation_s: float
    max_speed_m_s: float
    over_error_since_s: float = math.nan
    saturated_since_s: float = math.nan

    @classmethod
    def of(cls, safety) -> "DivergenceWatch":
        return cls(safety.max_error_m, safety.divergence_time_s, safety.max_saturation_s, safety.max_speed_m_s)

    def observe(self, t_m: float, error_m: float, saturated: bool) -> Judgement:
        """The tick at mission time t_m: the follower's distance from its slot and whether its command was cut
        to the speed limit."""
        if error_m > self.max_error_m:
            if not math.isfinite(self.over_error_since_s):
                self.over_error_since_s = t_m
        else:
            self.over_error_since_s = math.nan
        if saturated:
            if not math.isfinite(self.saturated_since_s):
                self.saturated_since_s = t_m
        else:
            self.saturated_since_s = math.nan
        if t_m - self.over_error_since_s >= self.divergence_time_s:
            return Judgement(Verdict.DIVERGENCE,
                             f"has been more than {self.max_error_m:g} m from its slot for {self.divergence_time_s:g} s "
                             f"(now {error_m:.2f} m at mission time {t_m:.2f} s; [safety] max_error_m, "
                             "divergence_time_s)")
        if t_m - self.saturated_since_s >= self.max_saturation_s:
            return Judgement(Verdict.SATURATION,
                             f"has been commanded at the speed limit {self.max_speed_m_s:g} m/s for "
                             f"{self.max_saturation_s:g} s (mission time {t_m:.2f} s; [safety] max_saturation_s)")
        return OK


def takeover(mode: str) -> Judgement:
    """A vehicle in the law phase that PX4 reports out of OFFBOARD was not put there by us (we never command
    another mode before the landing): its pilot, or one of PX4's failsafes, has it."""
    if mode == OFFBOARD:
        return OK
    return Judgement(Verdict.TAKEN_OVER, f"left OFFBOARD for {mode} without our command")


def neighbour_silence(stale_age_s: Mapping[int, float], timeout_s: float) -> Judgement:
    """Neighbours (0-based) whose last position is stale, with its age (vehicle s): silent past `timeout_s`."""
    if stale_age_s and max(stale_age_s.values()) > timeout_s:
        return Judgement(Verdict.NEIGHBOUR_SILENT,
                         f"neighbours {sorted(j + 1 for j in stale_age_s)} silent for more than {timeout_s:.2f} s")
    return OK


def link_loss(age_s: float, timeout_s: float, what: str) -> Judgement:
    """The follower's own position `age_s` old (vehicle s) against [safety] vehicle_timeout_s."""
    if age_s > timeout_s:
        return Judgement(Verdict.LINK_LOST, f"{what} unseen for more than {timeout_s:g} s")
    return OK


def stale(ages_s: Mapping[int, float], limit_s: float) -> dict[int, float]:
    """The entries of `ages_s` (neighbour -> age of its last position, vehicle s) older than `limit_s`."""
    return {j: a for j, a in ages_s.items() if a > limit_s}
