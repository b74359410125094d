"""How a flight went: the phase it was in (`Phase`), how it ended (`Ending`), and its outcome record.

A flight is a sequence of phases (preflight, gate, take-off, offboard, law, landing, done; a decentralized
follower has two more: armable and ready). It ends one way (`Ending`), found by the flight from what stopped it
(an exception of the project, a stop request, a safety rule's verdict) and written in `outcome.json` with the
phase it was in. The reason a person reads is derived in one place (`conclude`) from the ending, what ended it,
what the landing left undone, and which followers a pilot took over or held: never assembled by appending.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum


class Phase(StrEnum):
    START_UP = "start-up"                      # before anything (the decentralized ground station's processes)
    SIMULATOR = "simulator start-up"
    CONNECT = "connect"
    MIDDLEWARE = "middleware"
    MOCAP = "motion capture"
    PREFLIGHT = "preflight"
    GATE = "gate"
    ARMABLE = "armable"                        # a decentralized follower past its gate, waiting for "arm"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"
    READY = "ready"                            # a decentralized follower in OFFBOARD, waiting for "go"
    LAW = "law"
    LANDING = "landing"
    LOG_DOWNLOAD = "log download"
    DONE = "done"


# the phases a vehicle may have been armed in: a flight that ends in one of these lands on the way out
AIRBORNE_PHASES = frozenset({Phase.TAKEOFF, Phase.OFFBOARD, Phase.READY, Phase.LAW, Phase.LANDING})


class Ending(StrEnum):
    NOT_STARTED = "not started"
    COMPLETED = "completed"
    DRY_RUN = "dry run"
    REFUSED = "refused"                        # the set-up is wrong: nothing armed (gate, follower count)
    INTERRUPTED = "interrupted"                # a signal or another stop request
    SAFETY_STOP = "safety stop"                # a safety rule's verdict (safety.Verdict) ended the law phase
    LINK_LOST = "link lost"                    # a vehicle, the motion capture or the middleware fell silent
    SIMULATOR_EXITED = "simulator exited"
    CANCELLED = "cancelled"                    # from outside (the caller's task group)
    ERROR = "error"                            # any other error of the project


@dataclass
class FlightOutcome:
    algorithm: str
    completed: bool
    reason: str
    events: dict[int, int] = field(default_factory=dict)
    setpoint_messages: dict[int, int] = field(default_factory=dict)
    landed: dict[int, bool] = field(default_factory=dict)        # follower -> landed and disarmed at the end
    wall_s: float = 0.0
    sysids: dict[int, int] = field(default_factory=dict)         # follower -> MAVLink system id
    phase: str = ""                       # the phase the flight was in when it ended (a Phase)
    ending: str = Ending.NOT_STARTED      # how it ended (an Ending)
    interrupted: str = ""                 # the signal that stopped it ("" = none)
    refused: bool = False                 # refused before anything armed (the set-up is wrong)
    taken_over: list[int] = field(default_factory=list)          # followers whose pilot took over
    time_to_land_s: float = math.nan      # s of the ground station's clock from the landing's start to every one down
    final: dict[int, dict] = field(default_factory=dict)         # follower -> armed, in_air, mode at the end
    preflight_table: str = ""
    # follower -> its ULog after the flight (link/logs.py): {"sysid", "path" (run-folder relative), "bytes",
    # ...} or {"sysid", "path": None, "reason"}
    logs: dict[int, dict] = field(default_factory=dict)
    tlog: dict = field(default_factory=dict)                     # the ground tlog: {"path", "packets"}
    telemetry_rate_hz: float = math.nan   # ODOMETRY's rate asked of every vehicle (Hz of vehicle time)
    # follower -> the law's ticks: {"served" (the records' ticks, plus the one a geofence or divergence stop
    # ended the flight in), "skipped", "extrapolated" (served before their own sample arrived), "caught_up"
    # (served after a later tick's sample was in: the ground station late)}
    ticks: dict[int, dict] = field(default_factory=dict)
    # a decentralized flight (onboard.py, decentral.py): follower -> states sent to its neighbours in the law
    # phase; -> its middleware counters (messages and payload bytes sent, received, dropped per kind; latency);
    # -> its process ({"pid", "returncode", "signal", "log"})
    broadcasts: dict[int, int] = field(default_factory=dict)
    mesh: dict[int, dict] = field(default_factory=dict)
    processes: dict[int, dict] = field(default_factory=dict)
    clock: str = "realtime"               # the vehicles' time against the wall: "realtime" or "lockstep"

    def as_json(self) -> dict:
        """Plain data for outcome.json: NaN written as null."""
        return _finite(dataclasses.asdict(self))


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


@dataclass
class FlightRun:
    """What a flight has produced so far: its outcome, kept up to date while it flies, so that whoever ran
    it reads a complete outcome whatever ended it (even a cancellation from outside, as when the
    simulator died). `on_change(outcome)` is called at every phase and at the end (`fly` writes outcome.json
    with it: a ground station killed mid-flight still leaves one)."""

    outcome: FlightOutcome
    on_change: Callable[[FlightOutcome], None] | None = None

    def changed(self) -> None:
        if self.on_change is not None:
            self.on_change(self.outcome)


def conclude(outcome: FlightOutcome, ending: Ending, detail: str = "", *, landing_note: str = "",
             held: dict[int, float] | None = None, neighbour_timeout_s: float = math.nan,
             taken_over: dict[int, tuple[int, str]] | None = None) -> None:
    """Set `outcome`'s ending, completed and reason from how the flight ended: `detail` says what ended it (the
    error's or the stop's text; the dry run's summary); `landing_note` what the landing could not confirm;
    `held` the followers (0-based) that held because a neighbour fell silent; `taken_over` follower (0-based) ->
    (sysid, the mode its pilot or a failsafe put it in)."""
    held, taken_over = held or {}, taken_over or {}
    outcome.ending = ending
    outcome.refused = ending == Ending.REFUSED
    ok = ending in (Ending.COMPLETED, Ending.DRY_RUN)
    if ending == Ending.COMPLETED and held and not landing_note:
        reason = (f"followers {sorted(i + 1 for i in held)} held (a neighbour fell silent for more than "
                  f"{neighbour_timeout_s:g} s); every vehicle landed")
    else:
        reason = "completed" if ending == Ending.COMPLETED and not detail else detail or str(ending)
    if landing_note:
        reason += f"; landing: {landing_note}"
    if taken_over:
        reason += "; taken over: " + ", ".join(f"follower {i + 1} (sysid {sysid}, {mode})"
                                               for i, (sysid, mode) in taken_over.items())
    outcome.completed = ok and not landing_note and not held and not taken_over
    outcome.reason = reason
