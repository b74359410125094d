"""A MAVSDK command under a deadline, repeated while the answer was lost, its refusal an error that names it."""

from __future__ import annotations

import asyncio
import logging

from etasmc_sitl.errors import LinkError

log = logging.getLogger(__name__)


class CommandRefused(LinkError):
    """A vehicle answered a command with a refusal (MAVSDK result `result`, e.g. COMMAND_DENIED)."""

    def __init__(self, message: str, result: str) -> None:
        super().__init__(message)
        self.result = result


# MAVSDK results that mean "the answer was lost or the vehicle is busy": worth repeating a command
# that is safe to repeat. TIMEOUT: no ACK (a lossy radio); BUSY: another command in flight.
RETRY_RESULTS = frozenset({"TIMEOUT", "BUSY"})


async def command(call, timeout_s: float, what: str, attempts: int = 3,
                  retry_on: frozenset[str] = RETRY_RESULTS, pause_s: float = 0.0):
    """A MAVSDK command (`call()` makes a fresh awaitable) under a deadline per attempt, repeated (after
    `pause_s` of wall time) while the vehicle's answer is one of `retry_on` (MAVSDK result names; by
    default TIMEOUT, the answer was lost, and BUSY). Every command used here (arm, takeoff, land, hold,
    offboard start/stop, set takeoff altitude, parameter reads) is safe to repeat. A refusal raises
    CommandRefused naming the result."""
    for attempt in range(1, attempts + 1):
        try:
            return await bounded(call(), timeout_s, what)
        except CommandRefused as exc:
            if exc.result not in retry_on or attempt == attempts:
                raise
            log.warning("%s: %s (attempt %d of %d), retrying", what, exc.result, attempt, attempts)
        if pause_s > 0:
            await asyncio.sleep(pause_s)


async def bounded(coro, timeout_s: float, what: str):
    """Await `coro` under a deadline; LinkError naming `what` on timeout, a MAVSDK error re-raised as
    CommandRefused with its result name (TIMEOUT, COMMAND_DENIED ...)."""
    try:
        async with asyncio.timeout(timeout_s):
            return await coro
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.3g} s waiting for {what}") from None
    except LinkError:
        raise
    except Exception as exc:
        if type(exc).__module__.startswith("mavsdk"):
            result = getattr(getattr(exc, "result", None), "name", None) or "UNKNOWN"
            raise CommandRefused(f"{what} failed: {exc}", result) from exc
        raise
