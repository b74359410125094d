"""A lockstep participant's middleware at each stop (decentralized flights: each process is a participant).

The simulator counts what every participant published on the middleware (each grant says how many messages of
each key this one has published) and, after every tick, stops each participant the others published something
for and tells it the others' counts as they stood before that tick ("at": "mesh"). At the stop the participant's
mesh (`mesh.bus.Mesh`, stepped) waits until Zenoh has brought it every one of those messages, then releases
each at its publication's vehicle time plus its latency, drawn from the impairment keyed by (sender, number):
ahead of the timers due at the stop when that time has come, else as a timer of the loop (which the next grant
then names). So what a follower hears, and when, is a function of what was published, not of the host.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

log = logging.getLogger(__name__)


class MeshStop:
    """The participant's view of its middleware (`fleet.lockstep.Participant.mesh`)."""

    def __init__(self) -> None:
        self.meshes: list = []
        self.expected: dict[str, int] = {}       # the others' publications by the last stop's tick (the simulator's)

    def watch(self, mesh, vehicle_time: Callable[[], float], to_loop: Callable[[float], float]) -> None:
        """`mesh` flies in this lockstep from now on: its publications count, its receptions wait for the stops."""
        mesh.begin_steps(vehicle_time, to_loop)
        self.meshes.append(mesh)

    def published(self) -> dict[str, int]:
        """Every key this participant published on, with its count so far (each grant carries it)."""
        out: dict[str, int] = {}
        for m in self.meshes:
            out |= m.published
        return out

    def take(self, timeout_s: float, t_s: float) -> int:
        """At a stop: every message the simulator counted in is released to its handlers (`Mesh.take`); the
        number of keys given up after `timeout_s` of wall time (a warning: the run may not repeat exactly)."""
        given_up = 0
        for m in self.meshes:
            lost = m.take(self.expected, timeout_s)
            if lost:
                given_up += 1
                log.warning("lockstep: gave up waiting after %.1f s (wall) for middleware messages %s at vehicle time "
                            "%.3f s: this run may not repeat exactly", timeout_s, lost, t_s)
        return given_up

    def end(self, deliver: bool) -> None:
        """Lockstep is over: with `deliver` (the simulator ended it, the flight goes on in real time) every mesh
        delivers as it receives again; without (this process left, its flight done) nothing more is delivered."""
        for m in self.meshes:
            m.end_steps(deliver)
        self.meshes = []
