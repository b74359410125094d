"""Start `etasmc-sitl sim` as a child process for a SITL flight, on a free block of ports.

The fleet talks to it exactly as to real vehicles (MAVSDK over UDP); this module only runs a command
and reads its machine-readable ready line. It imports nothing of the simulator.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.interrupts import StopRequested

READY_DEADLINE_S = 60.0
STOP_DEADLINE_S = 10.0
POLL_S = 0.2


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
            return True
        except OSError:
            return False


def free_port_block(n: int, preferred: int | None = None) -> tuple[int, int]:
    """(base_port, gcs_port) with base..base+n-1, base+40..base+40+n-1 and gcs all free."""
    def ok(base: int, gcs: int) -> bool:
        ports = [*range(base, base + n), *range(base + 40, base + 40 + n), gcs]
        return all(_udp_free(p) for p in ports)

    if preferred is not None:
        if ok(preferred, preferred + 10):
            return preferred, preferred + 10
        raise LinkError(f"UDP ports {preferred}..{preferred + n - 1} (+40, +10) are not all free")
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(200):
        base = rng.randrange(20000, 59000, 100)
        if ok(base, base + 90):
            return base, base + 90
    raise LinkError("no free block of UDP ports found for the simulator")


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
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(read_line(proc, deadline, should_stop))
            if isinstance(rec, dict) and rec.get("event") == "ready":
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


@contextlib.contextmanager
def running_sim(args: list[str], n_vehicles: int, log_path: Path, *, base_port: int | None = None,
                should_stop: Callable[[], bool] = lambda: False) -> Iterator[SimProcess]:
    """Run `etasmc-sitl sim --vehicles N <args>` until the block exits; SIGINT (its stop record), then
    kill, on the way out. The child runs in its own session (a terminal's Ctrl-C reaches only `fly`, which
    lands first and stops the simulator after); `--exit-with-parent` in `args` makes it stop by itself
    if this process dies without stopping it."""
    base, gcs = free_port_block(n_vehicles, base_port)
    cmd = [sys.executable, "-m", "etasmc_sitl.cli", "sim", "--vehicles", str(n_vehicles),
           "--base-port", str(base), "--gcs-port", str(gcs), *args]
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
                with contextlib.suppress(json.JSONDecodeError):
                    rec = json.loads(line)
                    if isinstance(rec, dict) and rec.get("event") == "stopped":
                        sim.stopped = rec
