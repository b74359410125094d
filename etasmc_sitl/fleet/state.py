"""The mutable record of one flight that its parts share: the phase, what each follower has done, who took over."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from etasmc_sitl.fleet.clock import TickSchedule
from etasmc_sitl.fleet.outcome import Phase

log = logging.getLogger(__name__)

# the phase changes a flight may make (a flight may also end, landing, from any phase); `FlightState.enter`
# refuses any other: the sequence is this table
NEXT_PHASES: dict[Phase, frozenset[Phase]] = {
    Phase.PREFLIGHT: frozenset({Phase.OFFBOARD, Phase.GATE}),          # indoors: OFFBOARD on the ground first
    Phase.OFFBOARD: frozenset({Phase.GATE, Phase.READY, Phase.LAW}),
    Phase.GATE: frozenset({Phase.ARMABLE, Phase.TAKEOFF}),
    Phase.ARMABLE: frozenset({Phase.TAKEOFF}),
    Phase.TAKEOFF: frozenset({Phase.OFFBOARD, Phase.READY, Phase.LAW}),
    Phase.READY: frozenset({Phase.LAW}),
    Phase.LAW: frozenset({Phase.LANDING, Phase.DONE}),
    Phase.LANDING: frozenset({Phase.DONE}),
    Phase.DONE: frozenset(),
}


@dataclass
class FlightState:
    """Follower indices are 0-based."""

    followers: list[int]
    phase: Phase = Phase.PREFLIGHT
    phase_before_landing: Phase | None = None
    armed_any: bool = False                       # from take-off on: land on the way out
    events: dict[int, int] = field(default_factory=dict)
    taken_over: dict[int, str] = field(default_factory=dict)     # follower -> the mode its pilot put it in
    held: set[int] = field(default_factory=set)                  # held: a neighbour fell silent
    schedules: dict[int, TickSchedule] = field(default_factory=dict)
    t0_vehicle: dict[int, float] = field(default_factory=dict)   # the vehicle time its law started at
    yaw_deg: dict[int, float] = field(default_factory=dict)      # the heading each holds in OFFBOARD
    offboard_wall: dict[int, list[float]] = field(default_factory=dict)   # [start, stop] of OFFBOARD (clock)
    history: list[Phase] = field(default_factory=list)           # every phase entered, in order

    def __post_init__(self) -> None:
        self.events = {i: 0 for i in self.followers}
        self.yaw_deg = {i: 0.0 for i in self.followers}
        self.offboard_wall = {i: [] for i in self.followers}
        self.t0_vehicle = {i: 0.0 for i in self.followers}
        self.history = [self.phase]

    def enter(self, phase: Phase) -> None:
        """The sequence moves on to `phase` (NEXT_PHASES says which moves there are)."""
        if phase not in NEXT_PHASES[self.phase]:
            raise RuntimeError(f"the flight cannot go from {self.phase} to {phase}")
        if phase == Phase.LANDING:       # the sequence's own landing (indoors, in OFFBOARD): where it came from
            self.phase_before_landing = self.phase
        self.phase = phase
        self.history.append(phase)

    def landing(self) -> None:
        """Whatever ended the flight: the landing, from any phase (remembered: the outcome says where it ended)."""
        if self.phase != Phase.LANDING:
            self.phase_before_landing, self.phase = self.phase, Phase.LANDING
            self.history.append(Phase.LANDING)

    def take_over(self, i: int, mode: str, sysid: int, policy: str) -> None:
        """Follower i's vehicle left our command for `mode`: it gets no further command."""
        if i in self.taken_over:
            return
        self.taken_over[i] = mode
        log.warning("vehicle %d (follower %d) left OFFBOARD for %s without our command: taken over by its pilot; "
                    "it gets no further command (policy for the others: %s)", sysid, i + 1, mode, policy)

    def ours(self) -> list[int]:
        """The followers we still command."""
        return [i for i in self.followers if i not in self.taken_over]

    def offboard_began(self, i: int, t: float) -> None:
        self.offboard_wall[i] = [t, math.nan]

    def offboard_ended(self, i: int, t: float) -> None:
        span = self.offboard_wall[i]
        if span and math.isnan(span[1]):
            span[1] = t
