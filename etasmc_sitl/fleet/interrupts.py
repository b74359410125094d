"""SIGINT, SIGTERM and SIGHUP as requests that a flight answers by landing, not as exceptions.

A pilot's Ctrl-C, a `kill` from a supervisor and a closed terminal all mean "stop flying": stop the
law, hold, land every vehicle, wait for touchdown and disarm, write the records. An exception thrown
from wherever the main thread happens to be (Python's KeyboardInterrupt) cannot promise that, so the
signals are caught here and turned into requests: the first asks the flight to stop and land, the
second says "stop waiting for touchdown" (the vehicles were told to land and land on their own).

`Interrupts` owns the handlers (main thread only; a no-op elsewhere, e.g. in a sweep's worker thread);
`Stopper` is one flight's asyncio view of them: two events, and a helper that runs a phase of the
flight until it ends or a stop is requested.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import threading
from collections.abc import Awaitable, Callable
from typing import TypeVar

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.fleet.tasks import first_of

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
T = TypeVar("T")


class StopRequested(EtasmcError):
    """A stop was requested (a signal) while a phase of the flight was running."""

    def __init__(self, signame: str, phase: str, why: str = "") -> None:
        super().__init__(f"interrupted by {signame} during {phase}" + (f": {why}" if why else ""))
        self.signame = signame
        self.phase = phase


class Interrupts:
    """`with Interrupts() as intr:` catches SIGINT, SIGTERM and SIGHUP until the block ends.

    `received` lists the signals in order; `listen(callback)` calls `callback(count)` on every signal
    (from the signal handler: keep it short and thread-safe, e.g. `loop.call_soon_threadsafe`).
    """

    def __init__(self) -> None:
        self.received: list[signal.Signals] = []
        self._listeners: list[Callable[[int], None]] = []
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.received.append(signal.Signals(signum))
        for callback in list(self._listeners):
            callback(len(self.received))

    @property
    def requested(self) -> bool:
        return bool(self.received)

    @property
    def first(self) -> signal.Signals | None:
        return self.received[0] if self.received else None

    @property
    def exit_code(self) -> int | None:
        """128 + the first signal's number (130 SIGINT, 143 SIGTERM, 129 SIGHUP), as shells report it."""
        return 128 + int(self.first) if self.first is not None else None

    @contextlib.contextmanager
    def listen(self, callback: Callable[[int], None]):
        self._listeners.append(callback)
        try:
            yield
        finally:
            self._listeners.remove(callback)


class Stopper:
    """One flight's view of the stop requests, inside its event loop. Without `Interrupts` (a flight
    driven by a test or a sweep) it never fires by signal, but `request()` works the same."""

    def __init__(self, interrupts: Interrupts | None = None) -> None:
        self.first = asyncio.Event()
        self.second = asyncio.Event()
        self.signame = ""
        self.why = ""                 # what the requester said (a ground station's land command gives its reason)
        self._interrupts = interrupts
        self._loop = asyncio.get_running_loop()
        self._listening = None
        if interrupts is not None:
            self._listening = interrupts.listen(self._from_handler)
            self._listening.__enter__()
            for n, s in enumerate(interrupts.received, start=1):
                self._note(n, s.name)

    def close(self) -> None:
        if self._listening is not None:
            self._listening.__exit__(None, None, None)
            self._listening = None

    def _from_handler(self, count: int) -> None:
        name = self._interrupts.received[count - 1].name
        with contextlib.suppress(RuntimeError):          # the loop is closing
            self._loop.call_soon_threadsafe(self._note, count, name)

    def _note(self, count: int, name: str) -> None:
        if count == 1:
            self.signame = name
            log.warning("%s: stopping the flight (the vehicles land; send it again to stop waiting for touchdown)",
                        name)
            self.first.set()
        else:
            self.second.set()

    def request(self, name: str = "stop request", why: str = "") -> None:
        """Ask for a stop without a signal (tests, other supervisors); `why` goes into the StopRequested's text."""
        if not self.first.is_set():
            self.why = why
        self._note(1 if not self.first.is_set() else 2, name)

    async def run(self, aw: Awaitable[T], phase: str | Callable[[], str]) -> T:
        """Run `aw` until it ends; if a stop is requested first, cancel it and raise StopRequested naming
        the phase (a string, or a function giving the phase at the time of the stop)."""
        def name() -> str:
            return phase() if callable(phase) else phase

        if self.first.is_set():
            if asyncio.iscoroutine(aw):
                aw.close()
            raise StopRequested(self.signame, name(), self.why)
        which, value = await first_of(aw, self.first.wait())
        if which == 1:
            raise StopRequested(self.signame, name(), self.why)
        return value
