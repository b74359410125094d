"""Blocks of UDP ports for SITL tasks: each task holds its own block for its whole scenario.

A block (base..base+N-1 for the ground station, base+10 for heartbeats, base+40..base+40+N-1 for the
simulated vehicles, as `fleet.simproc` uses a given base) is reserved by a file lock per base in
`$TMPDIR/etasmc-sitl-ports/` (an `flock`, released by the kernel when the process ends, so a crashed worker
leaves nothing locked) and a probe that every port of it is free now. Two tasks on one machine therefore never
choose the same block, whatever the timing between the probe and the simulator's bind; a port some other
program takes in between shows as a port error (`is_port_error`), which the task retries on a new block.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import random
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.simproc import free_port_block
from etasmc_sitl.ports import SEARCH_RANGE


def lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "etasmc-sitl-ports"
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def reserve_port_block(n: int, *, candidates: list[int] | None = None) -> Iterator[int]:
    """The base of a block of UDP ports for `n` vehicles, locked and probed free, held until the block exits.
    `candidates`: bases to try in this order (default: random bases of `ports.SEARCH_RANGE`, below the ephemeral
    ports)."""
    if candidates is None:
        rng = random.Random(os.getpid() ^ time.monotonic_ns())
        lo, hi, step = SEARCH_RANGE
        candidates = [rng.randrange(lo, hi, step) for _ in range(200)]
    d = lock_dir()
    for base in candidates:
        fh = open(d / f"{base}.lock", "w")  # noqa: SIM115 - held across the yield, closed in finally
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            fh.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                continue
            raise
        try:
            try:
                free_port_block(n, base)
            except LinkError:
                continue
            fh.write(f"{os.getpid()}\n")
            fh.flush()
            yield base
            return
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
    raise LinkError("no free, unreserved block of UDP ports found for the simulator")


def is_port_error(exc: BaseException, flight_dir: Path) -> bool:
    """A simulator that could not have its ports: the probe found one taken, or the simulator could not bind."""
    text = str(exc)
    if "are not all free" in text or "no free" in text and "ports" in text:
        return True
    if "before it was ready" in text:
        for logf in flight_dir.glob("sim-*.log"):
            with contextlib.suppress(OSError):
                if "cannot bind" in logf.read_text(errors="replace"):
                    return True
    return False
