"""What decentralized followers and their ground station say to each other over the middleware, and the keys.

Binary where it is sent at the law's rate, JSON where it is rare:
  state/F    follower F's relative state xt_F = x_F - x0 + delta_F (paper frame, m) at its tick of mission time
             t_s: what its neighbours' consensus term reads (laws.broadcast). Continuous mode: every tick;
             event mode: when its broadcast trigger fires.
  leader     the virtual leader's state x0, u0 at mission time t_s, published by the ground station at the
             law's rate.
  status/F   follower F's process: phase, mission time, flight mode, armed, in air, counters (binary, 33
             bytes); at `[mesh] status_hz`. Its neighbours take it as F's liveness (in event mode a quiet
             neighbour is not a lost one); the ground station watches the flight with it.
  command    the ground station's: "arm" (every follower passed its pre-arm checks), "go" (every follower
             ready: start the law), "land" (end the flight).
  hello/N    lockstep's start-up only (JSON): process N (ground, f1, ...) and the processes it has heard
             (`bus.Mesh.meet`).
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
STATUS = struct.Struct("<HIqdBBBII")      # follower, seq, sent_ns, t_s, phase, mode, flags, events, broadcasts (33)
COMMANDS = ("arm", "go", "land")
PHASES = ("preflight", "offboard", "gate", "armable", "takeoff", "ready", "law", "landing", "done")
# MAVSDK's FlightMode names, in its order
MODES = ("UNKNOWN", "READY", "TAKEOFF", "HOLD", "MISSION", "RETURN_TO_LAUNCH", "LAND", "OFFBOARD", "FOLLOW_ME",
         "MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "RATTITUDE")
UNKNOWN = 255


def keys(run: str) -> dict[str, str]:
    """The key expressions of one flight (`run` keeps simultaneous flights on one network apart)."""
    base = f"{ROOT}/{run}"
    return {"state": f"{base}/state", "leader": f"{base}/leader", "status": f"{base}/status",
            "command": f"{base}/command", "hello": f"{base}/hello"}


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


@dataclass(frozen=True, slots=True)
class Status:
    follower: int
    seq: int
    sent_ns: int
    t_s: float                 # mission time of the last tick (NaN before the law)
    phase: str
    mode: str
    armed: bool
    in_air: bool
    events: int
    broadcasts: int

    def pack(self) -> bytes:
        flags = int(self.armed) | int(self.in_air) << 1
        return STATUS.pack(self.follower, self.seq, self.sent_ns, self.t_s, _index(PHASES, self.phase),
                           _index(MODES, self.mode), flags, self.events, self.broadcasts)

    @classmethod
    def unpack(cls, data: bytes) -> Status:
        f, seq, sent, t, phase, mode, flags, events, casts = STATUS.unpack(data)
        return cls(f, seq, sent, t, _name(PHASES, phase), _name(MODES, mode), bool(flags & 1), bool(flags & 2),
                   events, casts)

    def as_dict(self) -> dict:
        return {"follower": self.follower, "phase": self.phase, "t_s": self.t_s if self.t_s == self.t_s else None,
                "mode": self.mode, "armed": self.armed, "in_air": self.in_air, "events": self.events,
                "broadcasts": self.broadcasts}


def _index(names: tuple[str, ...], name: str) -> int:
    return names.index(name) if name in names else UNKNOWN


def _name(names: tuple[str, ...], i: int) -> str:
    return names[i] if i < len(names) else "UNKNOWN"


def pack_json(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def unpack_json(data: bytes) -> dict:
    obj = json.loads(data)
    if not isinstance(obj, dict):
        raise ValueError(f"expected a JSON object, got {type(obj).__name__}")
    return obj


def now_ns() -> int:
    return time.monotonic_ns()
