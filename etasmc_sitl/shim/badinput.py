"""Bookkeeping of hostile or malformed input: bounded counters and one rate-limited log line per kind.

A vehicle on an open UDP port receives whatever anyone sends. Nothing of it may cost a traceback, an
unbounded table or a log line per packet: each `BadInput` kind is logged at WARNING the first time it
occurs, then at most once per `LOG_INTERVAL_WALL_S` of wall-clock time with the number of occurrences
since the last line. `BoundedCounts` keeps per-name counters with a fixed number of names.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

from etasmc_sitl.errors import ConfigError

_log = logging.getLogger(__name__)

LOG_INTERVAL_WALL_S = 10.0
OTHER = "other"


class BadInput(enum.Enum):
    """Kinds of bad input, each with its own log rate limit (a fixed set: the table cannot grow)."""

    UNDECODABLE = "undecodable bytes (bad start, length, CRC, or a message id outside the dialect)"
    COMMAND_PARAM = "command refused: malformed parameter"
    SETPOINT = "offboard setpoint refused: a used field is not finite"
    PARAM_VALUE = "PARAM_SET refused"
    UNKNOWN_PARAM = "parameter request or set for an unknown name"
    VISION = "external vision sample refused: a field not finite, or an unsupported frame / estimator type"
    EV_NOT_FUSED = "external vision sample not fused (as PX4 would not fuse it)"
    MISSION = "mission protocol message refused (PX4's mission manager would refuse it)"
    FTP = "MAVLink FTP request refused"
    HANDLER_ERROR = "internal error while handling a message (a bug: please report)"


@dataclass(slots=True)
class _KindState:
    total: int = 0
    since_line: int = 0
    last_line_wall_s: float = -math.inf


class BadInputLog:
    """Counts every bad input by kind; logs the first one at once, then one line per interval per kind."""

    def __init__(self, owner: str, logger: logging.Logger | None = None,
                 interval_wall_s: float = LOG_INTERVAL_WALL_S) -> None:
        self.owner = owner
        self.logger = logger or _log
        self.interval_wall_s = float(interval_wall_s)
        self._kinds = {kind: _KindState() for kind in BadInput}

    def report(self, kind: BadInput, wall_s: float, detail: str) -> bool:
        """Count one occurrence; returns True when this call wrote a log line (use it to rate-limit
        anything else said about it, e.g. a STATUSTEXT)."""
        s = self._kinds[kind]
        s.total += 1
        s.since_line += 1
        if s.total > 1 and wall_s - s.last_line_wall_s < self.interval_wall_s:
            return False
        if s.total == 1:
            self.logger.warning("%s: %s: %s", self.owner, kind.value, detail)
        else:
            self.logger.warning("%s: %s: %d in the last %.0f s, latest: %s", self.owner, kind.value,
                                s.since_line, min(wall_s - s.last_line_wall_s, 1e9), detail)
        s.since_line = 0
        s.last_line_wall_s = wall_s
        return True

    @property
    def counts(self) -> dict[str, int]:
        """Totals by kind name (JSON-ready), only the kinds that occurred."""
        return {k.name.lower(): s.total for k, s in self._kinds.items() if s.total}


class BoundedCounts(dict):
    """A dict name -> count holding at most `max_names` names; later names count under `OTHER`."""

    def __init__(self, max_names: int = 32) -> None:
        super().__init__()
        if max_names < 1:
            raise ConfigError(f"max_names must be a whole number >= 1, got {max_names!r}")
        self.max_names = int(max_names)

    def add(self, name: str) -> None:
        if name not in self and len(self) >= self.max_names:
            name = OTHER
        self[name] = self.get(name, 0) + 1
