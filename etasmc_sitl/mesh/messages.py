"""What decentralized followers and their ground station say to each other over the middleware, and the keys.

Binary where it is sent at the law's rate, JSON where it is rare:
  state/F    follower F's relative state xt_F = x_F - x0 + delta_F (paper frame, m) at its tick of mission time
             t_s: what its neighbours' consensus term reads (laws.broadcast). Continuous mode: every tick;
             event mode: when its broadcast trigger fires.
  leader     the virtual leader's state x0, u0 at mission time t_s, published by the ground station at the
             law's rate.
  status/F   follower F's process: phase, mission time, flight mode, counters; at `[mesh] status_hz` of wall
             time. Its neighbours take it as F's liveness (in event mode a quiet neighbour is not a lost one).
  command    the ground station's: "go" (every follower ready: start the law), "land" (end the flight).
Every message carries the sender's CLOCK_MONOTONIC in ns (`sent_ns`): on one machine (SITL) the receiver
measures the middleware's latency with it; across machines it is not comparable and not used.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass

ROOT = "etasmc"
STATE = struct.Struct("<HIqd3d")          # follower, seq, sent_ns, t_s, xt (46 bytes)
LEADER = struct.Struct("<Iqd3d3d")        # seq, sent_ns, t_s, x0, u0 (68 bytes)
COMMANDS = ("go", "land")


def keys(run: str) -> dict[str, str]:
    """The key expressions of one flight (`run` keeps simultaneous flights on one network apart)."""
    base = f"{ROOT}/{run}"
    return {"state": f"{base}/state", "leader": f"{base}/leader", "status": f"{base}/status",
            "command": f"{base}/command"}


@dataclass(frozen=True, slots=True)
class State:
    follower: int              # 1-based
    seq: int
    sent_ns: int
    t_s: float                 # mission time of the tick it was taken at
    xt: tuple[float, float, float]

    def pack(self) -> bytes:
        return STATE.pack(self.follower, self.seq, self.sent_ns, self.t_s, *self.xt)

    @classmethod
    def unpack(cls, data: bytes) -> State:
        f, seq, sent, t, *xt = STATE.unpack(data)
        return cls(f, seq, sent, t, tuple(xt))


@dataclass(frozen=True, slots=True)
class Leader:
    seq: int
    sent_ns: int
    t_s: float
    x0: tuple[float, float, float]
    u0: tuple[float, float, float]

    def pack(self) -> bytes:
        return LEADER.pack(self.seq, self.sent_ns, self.t_s, *self.x0, *self.u0)

    @classmethod
    def unpack(cls, data: bytes) -> Leader:
        seq, sent, t, *v = LEADER.unpack(data)
        return cls(seq, sent, t, tuple(v[:3]), tuple(v[3:]))


def pack_json(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def unpack_json(data: bytes) -> dict:
    obj = json.loads(data)
    if not isinstance(obj, dict):
        raise ValueError(f"expected a JSON object, got {type(obj).__name__}")
    return obj


def now_ns() -> int:
    return time.monotonic_ns()
