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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from etasmc_sitl.errors import LinkError

READY_DEADLINE_S = 60.0
STOP_DEADLINE_S = 10.0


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


def read_line(proc: subprocess.Popen, deadline: float) -> str:
    """The simulator's next stdout line, before `deadline` (time.monotonic()); LinkError when it printed none
    in time or exited."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"the simulator printed no ready line within {READY_DEADLINE_S:g} s")
            if sel.select(left):
                line = proc.stdout.readline()
                if not line:
                    raise LinkError(f"the simulator exited (code {proc.poll()}) before it was ready")
                return line
    finally:
        sel.close()


def _read_ready(proc: subprocess.Popen, deadline: float) -> dict[str, Any]:
    while True:
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(read_line(proc, deadline))
            if isinstance(rec, dict) and rec.get("event") == "ready":
                return rec


@contextlib.contextmanager
def running_sim(args: list[str], n_vehicles: int, log_path: Path, *, base_port: int | None = None
                ) -> Iterator[SimProcess]:
    """Run `etasmc-sitl sim --vehicles N <args>` until the block exits; SIGINT, then kill, on the way out."""
    base, gcs = free_port_block(n_vehicles, base_port)
    cmd = [sys.executable, "-m", "etasmc_sitl.cli", "sim", "--vehicles", str(n_vehicles),
           "--base-port", str(base), "--gcs-port", str(gcs), *args]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    err = log_path.open("w")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True)
    sim = None
    try:
        sim = SimProcess(proc, _read_ready(proc, time.monotonic() + READY_DEADLINE_S), log_path)
        yield sim
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=STOP_DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        err.close()
        if sim is not None:
            for line in (out or "").splitlines():
                with contextlib.suppress(json.JSONDecodeError):
                    rec = json.loads(line)
                    if isinstance(rec, dict) and rec.get("event") == "stopped":
                        sim.stopped = rec
