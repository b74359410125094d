"""What the commander answers and says, with no MAVLink in it: a `Reply` to each request (its `Outcome`,
which the MAVLink side turns into MAV_RESULT in COMMAND_ACK) and, in `Commander.events`, in order, a
`Notice` (a line for the operator at a `Severity`, as PX4's mavlink_log: STATUSTEXT) or a `StateReport`
(the mode or arming changed: PX4 sends a heartbeat at once).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.modes import FlightMode


class Severity(enum.Enum):
    """How loud a notice is (PX4's mavlink_log_critical / _warning / _info)."""

    CRITICAL = "critical"
    WARNING = "warning"
    INFO = "info"


class Outcome(enum.Enum):
    """What became of a request (the MAVLink side says MAV_RESULT)."""

    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily rejected"
    DENIED = "denied"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class Reply:
    outcome: Outcome
    text: str | None = None        # said with the answer (a refusal's reason)


@dataclass(frozen=True, slots=True)
class Notice:
    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class StateReport:
    """The mode or the arming state changed: report them now (the state as it was at that moment)."""

    mode: FlightMode
    state: VehicleState


Event = Notice | StateReport
ACCEPTED = Reply(Outcome.ACCEPTED)
