"""Start `etasmc-sitl sim` as a child process for a SITL flight, on a free block of ports.

The fleet talks to it exactly as to real vehicles (MAVSDK over UDP); this module only runs a command
and reads its machine-readable lines: the ready line (the handshake: every vehicle is up, with its
ports) and the stop record. It imports nothing of the simulator.

`Simulator` is the flight's: an asyncio child (`asyncio.create_subprocess_exec`) whose `watch()` runs as a
task of the flight's TaskGroup and raises `SimulatorExited` into it if the process ends while flying.
`running_sim` is the same process as a synchronous context manager, for a simulator beside a test.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.errors import LinkError
from etasmc_sitl.ports import free_block
from etasmc_sitl.fleet.interrupts import Stopper, StopRequested

READY_DEADLINE_S = 60.0
STOP_DEADLINE_S = 10.0
log = logging.getLogger(__name__)

POLL_S = 0.2
BIND_ATTEMPTS = 3          # blocks of ports tried when the one found free was taken before the simulator bound it


PX4_VEHICLE_OFFSET = 40        # PX4 SITL: instance i listens on 14580 + i, MAVSDK on 14540 + i


def vehicle_offset(n: int) -> int:
    """Where the vehicles' own ports start, from the base port: PX4 SITL's + 40 for up to 40 vehicles, right after
    the API ports for more."""
    return max(PX4_VEHICLE_OFFSET, n)


def gcs_offset(n: int, preferred: bool) -> int:
    """The GCS port's default offset from the base: PX4's + 10 for a base asked for (14550 from 14540) when the API
    ports leave it free, else past the vehicles' ports (+ 90 for up to 40 vehicles)."""
    if preferred and n <= 10:
        return 10
    return vehicle_offset(n) + max(50, n + 10)


def free_port_block(n: int, preferred: int | None = None, gcs_port: int | None = None) -> tuple[int, int]:
    """(base_port, gcs_port) with base..base+n-1 (where MAVSDK listens) and the vehicles' own ports
    (`vehicle_offset`: base+40.. as PX4 SITL, for up to 40 vehicles) free. The GCS port (`gcs_port`, else
    `gcs_offset` from the base) is where the simulator sends the GCS link: it need not be free (a QGroundControl or
    MAVProxy listening there is the watching ground station the port is for)."""
    v = vehicle_offset(n)
    base = free_block([*range(n), *range(v, v + n)], preferred=preferred)
    if gcs_port is not None:
        return base, gcs_port
    return base, base + gcs_offset(n, preferred is not None)


@dataclass
class SimProcess:
    proc: subprocess.Popen
    ready: dict[str, Any]
    log_path: Path
    stopped: dict[str, Any] | None = None

    @property
    def urls(self) -> list[str]:
        return [f"udpin://0.0.0.0:{v['port']}" for v in self.ready["vehicles"]]

    def alive(self) -> bool:
        return self.proc.poll() is None


def read_line(proc: subprocess.Popen, deadline: float, should_stop: Callable[[], bool] = lambda: False) -> str:
    """The simulator's next stdout line, before `deadline` (time.monotonic()); LinkError when it printed none
    in time or exited, StopRequested when `should_stop()` turns true meanwhile."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    try:
        while True:
            if should_stop():
                raise StopRequested("a signal", "simulator start-up")
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"the simulator printed no ready line within {READY_DEADLINE_S:g} s")
            if sel.select(min(left, POLL_S)):
                line = proc.stdout.readline()
                if not line:
                    raise LinkError(f"the simulator exited (code {proc.wait()}) before it was ready")
                return line
    finally:
        sel.close()


def _read_ready(proc: subprocess.Popen, deadline: float, should_stop: Callable[[], bool]) -> dict[str, Any]:
    while True:
        rec = _record(read_line(proc, deadline, should_stop), "ready")
        if rec is not None:
            return rec


def _last_error(log_path: Path) -> str:
    """The simulator's own error line (`etasmc-sitl sim: error: ...`) or the last line of a traceback."""
    try:
        lines = [ln.strip() for ln in log_path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    for ln in reversed(lines):
        if ": error: " in ln:
            return ln
    return lines[-1] if lines else ""


class SimulatorExited(LinkError):
    """The simulator process ended while a flight was using it."""

    def __init__(self, code: int | None, log_path: Path) -> None:
        cause = _last_error(log_path)
        super().__init__(f"the simulator stopped (exit code {code}) mid-flight"
                         + (f": {cause}" if cause and code not in (0, None) else "") + f" (log: {log_path})")
        self.code = code


def sim_command(args: list[str], n_vehicles: int, base: int, gcs: int) -> list[str]:
    ports = ["--base-port", str(base), "--gcs-port", str(gcs)]
    if vehicle_offset(n_vehicles) != PX4_VEHICLE_OFFSET:
        ports += ["--vehicle-port-base", str(base + vehicle_offset(n_vehicles))]
    return [sys.executable, "-m", "etasmc_sitl.cli", "sim", "--vehicles", str(n_vehicles), *ports, *args]


def _record(line: str, event: str) -> dict[str, Any] | None:
    with contextlib.suppress(json.JSONDecodeError):
        rec = json.loads(line)
        if isinstance(rec, dict) and rec.get("event") == event:
            return rec
    return None


class Simulator:
    """`async with Simulator(args, n, log_path) as sim:` a running simulator (ready line read under a
    deadline, racing the stopper's stop request); on the way out SIGINT, its stop record read, then kill
    after STOP_DEADLINE_S. `await sim.watch()` (a task of the flight's TaskGroup) raises SimulatorExited
    if it ends before `close()`."""

    def __init__(self, args: list[str], n_vehicles: int, log_path: Path, *, base_port: int | None = None,
                 gcs_port: int | None = None, stopper: Stopper | None = None) -> None:
        self.args, self.n_vehicles, self.log_path = args, n_vehicles, log_path
        self.base_port, self.gcs_port, self.stopper = base_port, gcs_port, stopper
        self.proc: asyncio.subprocess.Process | None = None
        self.ready: dict[str, Any] = {}
        self.stopped: dict[str, Any] | None = None
        self._closing = False

    @property
    def urls(self) -> list[str]:
        return [f"udpin://0.0.0.0:{v['port']}" for v in self.ready["vehicles"]]

    def alive(self) -> bool:
        return self.proc is not None and self.proc.returncode is None

    async def __aenter__(self) -> "Simulator":
        # a block found free can be taken by another process before the simulator binds it (two flights started
        # at once): the simulator then says it cannot bind, and a new block is tried, unless the ports were asked
        for attempt in range(1, BIND_ATTEMPTS + 1):
            base, gcs = free_port_block(self.n_vehicles, self.base_port, self.gcs_port)
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            with self.log_path.open("w") as err:
                self.proc = await asyncio.create_subprocess_exec(
                    *sim_command(self.args, self.n_vehicles, base, gcs), stdout=asyncio.subprocess.PIPE, stderr=err,
                    start_new_session=True)
            try:
                read = self._read_ready()
                self.ready = await (self.stopper.run(read, "simulator start-up") if self.stopper else read)
                return self
            except LinkError as exc:
                await self.close()
                if self.base_port is not None or attempt == BIND_ATTEMPTS or "cannot bind" not in str(exc):
                    raise
                self._closing = False
                log.info("the simulator could not bind ports %d+: another process took them; a new block", base)
            except BaseException:
                await self.close()
                raise
        raise AssertionError("unreachable")

    async def _read_ready(self) -> dict[str, Any]:
        try:
            async with asyncio.timeout(READY_DEADLINE_S):
                while True:
                    line = await self.proc.stdout.readline()
                    if not line:
                        code = await self.proc.wait()
                        cause = _last_error(self.log_path)
                        raise LinkError(f"the simulator exited (code {code}) before it was ready"
                                        + (f": {cause}" if cause else "") + f" (log: {self.log_path})")
                    rec = _record(line.decode(errors="replace"), "ready")
                    if rec is not None:
                        return rec
        except TimeoutError:
            raise LinkError(f"the simulator printed no ready line within {READY_DEADLINE_S:g} s "
                            f"(log: {self.log_path})") from None

    async def watch(self) -> None:
        code = await self.proc.wait()
        if not self._closing:
            raise SimulatorExited(code, self.log_path)

    async def close(self) -> None:
        """SIGINT (the simulator writes its stop record and exits), then kill after STOP_DEADLINE_S."""
        self._closing = True
        proc = self.proc
        if proc is None:
            return
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
        try:
            async with asyncio.timeout(STOP_DEADLINE_S):
                out = await proc.stdout.read()
                await proc.wait()
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            out = b""
            await proc.wait()
        finally:
            if proc.returncode is None:          # cancelled while waiting: never leave the child behind
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
        for line in out.decode(errors="replace").splitlines():
            rec = _record(line, "stopped")
            if rec is not None:
                self.stopped = rec

    async def __aexit__(self, *exc: object) -> None:
        await asyncio.shield(self.close())


@contextlib.contextmanager
def running_sim(args: list[str], n_vehicles: int, log_path: Path, *, base_port: int | None = None,
                should_stop: Callable[[], bool] = lambda: False) -> Iterator[SimProcess]:
    """Run `etasmc-sitl sim --vehicles N <args>` until the block exits; SIGINT (its stop record), then
    kill, on the way out. The child runs in its own session (a terminal's Ctrl-C reaches only `fly`, which
    lands first and stops the simulator after); `--exit-with-parent` in `args` makes it stop by itself
    if this process dies without stopping it."""
    base, gcs = free_port_block(n_vehicles, base_port)
    cmd = sim_command(args, n_vehicles, base, gcs)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    err = log_path.open("w")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True)
    sim = None
    try:
        try:
            ready = _read_ready(proc, time.monotonic() + READY_DEADLINE_S, should_stop)
        except LinkError as exc:
            if proc.poll() is not None:
                err.flush()
                cause = _last_error(log_path)
                raise LinkError(f"{exc}: {cause} (log: {log_path})" if cause else f"{exc} (log: {log_path})") from None
            raise
        sim = SimProcess(proc, ready, log_path)
        yield sim
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=STOP_DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        except BaseException:            # a second signal while waiting: never leave the child behind
            proc.kill()
            proc.wait()
            raise
        finally:
            err.close()
        if sim is not None:
            for line in (out or "").splitlines():
                rec = _record(line, "stopped")
                if rec is not None:
                    sim.stopped = rec
