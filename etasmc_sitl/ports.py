"""Free ports on this machine, the one helper: a port that binds now, several distinct ones, a block of them.

A port found free can be taken by another process before it is used (nothing here reserves it); the callers
bind it at once, and a simulator that cannot bind says so.
"""

from __future__ import annotations

import os
import random
import socket
import time
from collections.abc import Iterable

from etasmc_sitl.errors import LinkError

# where `free_block` looks for a base port, in steps: below Linux's ephemeral range (32768-60999), from which the
# kernel hands out the port of every socket bound to port 0 (the lockstep side channels, MAVSDK's and Zenoh's own
# sockets): a block found free there could be taken by one of them before the simulator or the tlog relay binds
# it (a CI run failed so: "ground tlog: cannot open UDP 0.0.0.0:48702")
SEARCH_RANGE = (20000, 32700, 100)
RANGE_ENV = "ETASMC_PORT_RANGE"        # LO-HI: look there instead (processes that must not meet: parallel tests)


def search_range() -> tuple[int, int, int]:
    """SEARCH_RANGE, or the range ETASMC_PORT_RANGE=LO-HI names (a malformed value is a LinkError saying so)."""
    text = os.environ.get(RANGE_ENV, "").strip()
    if not text:
        return SEARCH_RANGE
    try:
        lo, hi = (int(v) for v in text.split("-"))
        if not 1024 <= lo < hi <= 65535 or hi - lo < SEARCH_RANGE[2]:
            raise ValueError
    except ValueError:
        raise LinkError(f"{RANGE_ENV}={text!r}: expected LO-HI, two ports in 1024..65535 at least "
                        f"{SEARCH_RANGE[2]} apart, e.g. 20000-39000") from None
    return lo, hi, SEARCH_RANGE[2]


def _type(kind: str) -> int:
    if kind not in ("udp", "tcp"):
        raise ValueError(f"port kind {kind!r}: accepted udp, tcp")
    return socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM


def is_free(port: int, kind: str = "udp", host: str = "0.0.0.0") -> bool:
    """`port` binds now on `host` (0.0.0.0: on every interface, which is what a MAVSDK `udpin://0.0.0.0:P`
    link needs)."""
    with socket.socket(socket.AF_INET, _type(kind)) as s:
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


def free_ports(n: int, kind: str = "tcp", host: str = "127.0.0.1") -> list[int]:
    """`n` distinct ports the system hands out as free on `host`, all bound at once while they are chosen."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, _type(kind))
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_block(offsets: Iterable[int], *, preferred: int | None = None, kind: str = "udp",
               what: str = "the simulator") -> int:
    """A base port b with b + o free for every o of `offsets`: `preferred` if it is one (LinkError if not), else one
    found in SEARCH_RANGE."""
    offs = sorted(set(offsets))

    def ok(base: int) -> bool:
        return base + offs[-1] <= 65535 and all(is_free(base + o, kind) for o in offs)

    if preferred is not None:
        if ok(preferred):
            return preferred
        raise LinkError(f"{kind.upper()} ports {preferred}+{offs} for {what} are not all free")
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    lo, hi, step = search_range()
    for _ in range(200):
        base = rng.randrange(lo, hi, step)
        if ok(base):
            return base
    raise LinkError(f"no free block of {kind.upper()} ports found for {what}")


def free_pair(kind: str = "udp", what: str = "the simulator's motion-capture server") -> int:
    """A port p with p and p + 1 both free (a NatNet server's command and data ports)."""
    for _ in range(200):
        (port,) = free_ports(1, kind, host="0.0.0.0")
        if port < 65535 and is_free(port, kind) and is_free(port + 1, kind):
            return port
    raise LinkError(f"no two consecutive free {kind.upper()} ports for {what}")
