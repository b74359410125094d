"""A lockstep participant's motion capture at each stop: the simulator's newest frame against its client's.

The simulator names the newest NatNet frame it sent by each stop (`etasmc_sitl.lockstep`, "at": its tracked
bodies' room-frame positions as float32); the ground station's client (`fleet.link.mocap.MocapSource`) reports
the bodies of each frame it read and holds it. A stop's news is all in once the client's newest frame has every
body the flight keeps where the simulator's has it (and untracked where it is left out): frames are not counted,
since a client library may skip frames of a burst (libmotioncapture does). The held frame then goes to the
event loop (`take`) behind MAVSDK's callbacks of the stop and ahead of the timers due at it: a forwarding task
or a law tick of that time reads that frame and the stop's telemetry, whatever the threads' timing and however
many other stops there were (an answer to one of MAVSDK's own wall-clock requests makes one).
"""

from __future__ import annotations

import threading


class MocapStop:
    """The participant's view of its mocap client (`fleet.lockstep.Participant.mocap`); its condition variable
    (the participant's, shared with the markers) is notified from the client's reader thread."""

    def __init__(self) -> None:
        self.expected: dict | None = None       # the newest frame sent by the last stop ({"frame", "bodies"})
        self.seen: dict | None = None           # body -> room position of the newest frame our client read
        self.source = None                      # the client (None: no motion capture, nothing to wait for)
        self._cv: threading.Condition | None = None

    def watch(self, source, cv: threading.Condition) -> None:
        self.source, self._cv = source, cv
        source.watch(self.frame)

    def frame(self, positions: dict[str, tuple[float, float, float] | None]) -> None:
        """The client handed the event loop a frame with the bodies it keeps at these room-frame positions
        (None: not in the frame, untracked); from its reader thread."""
        seen = {name: None if p is None else tuple(map(float, p)) for name, p in positions.items()}
        with self._cv:
            self.seen = seen
            self._cv.notify_all()

    def is_in(self) -> bool:
        """Our client's newest frame is the simulator's newest of the stop, in every body we keep (the caller
        holds the condition variable)."""
        want, seen = self.expected, self.seen
        if self.source is None or want is None:
            return True
        if seen is None:
            return False
        bodies = want.get("bodies") or {}
        return all((None if bodies.get(name) is None else tuple(bodies[name])) == p for name, p in seen.items())

    def take(self) -> bool:
        """At a stop, once its news is in: the held frame goes to the event loop (True: there was one)."""
        return self.source is not None and self.source.take_held()

    def unwatch(self) -> None:
        """Lockstep is over: the client's frames flow as they come again."""
        if self.source is not None:
            self.source.unwatch()
            self.source = None
