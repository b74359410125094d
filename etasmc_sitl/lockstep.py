"""The lockstep side channel between the simulator and the programs that fly its vehicles (its participants).

In lockstep the vehicles' time advances only when every participant has acted on what it was sent: PX4 SITL's
lockstep, with the ground station (or each decentralized follower) as a participant, because the law runs
there. The MAVLink traffic itself is unchanged (MAVSDK <-> MAVLink <-> the shim, on the usual UDP ports); this
channel only says when time may move. It is UDP on loopback, one JSON object per datagram:

participant -> simulator
  {"op": "join", "name": N, "ports": [P, ...]}    I fly the vehicles whose MAVLink I receive on these ports (the
                                                    simulator's API ports); do not advance until my first grant
  {"op": "grant", "name": N, "until_s": T, "data": D, "setpoints": {sysid: key}}
                                                  I have acted on everything you sent me; run on up to vehicle
                                                    time T (null: as far as you like); stop earlier when you send
                                                    me an answer (ANSWERS), or with D true anything at all; the
                                                    setpoints are the ones I sent last (only these count)
  {"op": "leave", "name": N, "published": {...}}  I am done: do not wait for me any more
  A grant and a leave may carry "published": {key: count}, the middleware messages (Zenoh) this participant has
  published so far per key after the flight's base ("state/1", "status/1", "leader", "command"): a
  decentralized flight's processes are each a participant, and what one publishes the others must take in
  vehicle time (below).

simulator -> participant
  {"op": "at", "t_s": T, "seq": K, "stop": S, "markers": {sysid: K}, "received": [[sysid, kind, key, stage], ...]}
      vehicle time is T (the simulator stands still until your next grant): S true when it has run on your last
      grant (or answers your join), false for an update while it stood still. What it sent you since its last
      "at" ends, on each vehicle's MAVLink link, with a NAMED_VALUE_INT named MARKER_NAME whose value is K: when
      MAVSDK has handed you that marker, everything before it is in your telemetry (MAVSDK delivers a link's
      messages in order). `received` lists what the simulator got from you since (see `op_key`), so you know
      a command or setpoint you handed to MAVSDK has reached its vehicle at T. With motion capture, once a
      frame was sent, "mocap": {"frame": K, "bodies": {name: [x, y, z]}}: the newest NatNet frame sent, its
      tracked bodies' room-frame positions as float32 (as the wire carries them). A participant reading the
      stream holds what it needs at T once its client's newest frame has these bodies at these positions
      (a client library may skip older frames in a burst, as libmotioncapture's does, so frames are not
      counted; two frames alike in every body are the same sample).
      With middleware counts (a decentralized flight), "mesh": {key: count}: what the other participants had
      published by the start of the tick that ended at T. After every tick the simulator stops each participant
      whose others' counts changed since it was last told, so a message published at vehicle time t is taken
      at the end of the tick after t at the earliest: the receiver waits until Zenoh has brought it every
      message counted, then releases each at its publication's vehicle time plus its latency (keyed draws by
      sender and number; `mesh.bus.Mesh.take`).
  {"op": "alive", "t_s": T}
      every ALIVE_WALL_S of wall time, running or standing still: a participant that hears nothing from the
      simulator for SIM_SILENT_WALL_S takes it for dead (or stuck) and flies on in real time
  {"op": "end", "t_s": T, "reason": R}
      lockstep is over at vehicle time T (a participant fell silent or left): the simulator runs in real time
      from now on and waits for nobody. Sent to every participant when it happens, and again in answer to any
      later grant (a participant that was stalled hears it when it wakes).

Rules the simulator keeps: it stops at the participant's grant, and at the end of any tick in which it sent the
participant an answer (or anything, if the grant asked for data); received datagrams are handed to the vehicles at the vehicle time they arrive (plus the
link's impairment in vehicle time); while it stands still it keeps answering. A participant silent for
`silence_s` of wall time while the simulator waits for it makes the simulator leave lockstep and run in real
time from then on (PX4's failsafes then act on a dead ground station as they would on a real vehicle).
"""

from __future__ import annotations

import json
import math
import struct
from typing import Any

MARKER_NAME = "LOCKSTEP"           # NAMED_VALUE_INT.name of the end-of-step marker
DEFAULT_SILENCE_S = 5.0            # wall: a participant silent this long while waited for is left behind
JOIN_WAIT_S = 60.0                 # wall: how long the simulator waits for its participants to join at first
ALIVE_WALL_S = 0.5                 # wall: the simulator says it is alive this often
SIM_SILENT_WALL_S = 5.0            # wall: a simulator silent this long is taken for dead by its participants
MAX_DATAGRAM = 65000

# the messages a participant's operations put on the wire, by MAVLink message id: what `op_key` reports
COMMAND_INT, COMMAND_LONG = 75, 76
COMMAND_ACK = 77
PARAM_REQUEST_READ, PARAM_SET = 20, 23
SET_POSITION_TARGET_LOCAL_NED = 84
SET_ATTITUDE_TARGET = 82
VISION_POSITION_ESTIMATE = 102
ODOMETRY = 331
SET_MODE = 11
# what a vehicle sends in answer to a request (not a stream's periodic message): a participant that granted time
# without asking for data is still woken by one of these, so a command's answer is never held back to its timeout
ANSWERS = frozenset({
    77,                                   # COMMAND_ACK
    22,                                   # PARAM_VALUE
    39, 40, 44, 46, 47, 51, 73,           # MISSION_ITEM, _REQUEST, _COUNT, _ITEM_REACHED, _ACK, _REQUEST_INT, _ITEM_INT
    110,                                  # FILE_TRANSFER_PROTOCOL
    111,                                  # TIMESYNC
    118, 120,                             # LOG_ENTRY, LOG_DATA
    148, 300,                             # AUTOPILOT_VERSION, PROTOCOL_VERSION
    253,                                  # STATUSTEXT (a refusal's reason)
})
ANSWER_OPS = frozenset({77, 22})  # COMMAND_ACK, PARAM_VALUE: the answers an operation of a participant's waits for
TRACKED = {COMMAND_INT, COMMAND_LONG, PARAM_REQUEST_READ, PARAM_SET, SET_POSITION_TARGET_LOCAL_NED,
           SET_ATTITUDE_TARGET, VISION_POSITION_ESTIMATE, ODOMETRY, SET_MODE}


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


def decode(data: bytes) -> dict[str, Any] | None:
    """A side-channel message, or None for anything that is not one (it is ignored)."""
    try:
        msg = json.loads(data.decode())
    except (UnicodeDecodeError, ValueError):
        return None
    return msg if isinstance(msg, dict) and isinstance(msg.get("op"), str) else None


def f32(x: float) -> float:
    """`x` as a MAVLink float field carries it (float32), so both ends key the same number."""
    return struct.unpack("<f", struct.pack("<f", float(x)))[0] if math.isfinite(x) else 0.0


KEYED_BY_PARAM1 = {511, 512}       # SET_MESSAGE_INTERVAL, REQUEST_MESSAGE: the message id tells them apart


def op_key(kind: str, *values) -> list:
    """The key of one operation, the same from the participant's call and from the message the simulator got:
    "command" (command id; with its param1 for SET_MESSAGE_INTERVAL and REQUEST_MESSAGE), "param" (name),
    "setpoint" (north, east, down velocity m/s: not the yaw, which MAVSDK converts to radians in float32 its own
    way), "vision" (north, east, down m). Floats as float32, as the wire carries them."""
    if kind == "command":
        cmd = int(values[0])
        return [cmd, f32(values[1])] if cmd in KEYED_BY_PARAM1 and len(values) > 1 else [cmd]
    if kind == "param":
        return [str(values[0])]
    return [f32(v) for v in values[:3]]


def message_op(msg) -> tuple[str, list] | None:
    """What a participant's message (pymavlink's) reports as: (kind, key), or None for one it does not track."""
    mid = msg.get_msgId()
    if mid in (COMMAND_LONG, COMMAND_INT):
        return "command", op_key("command", msg.command, msg.param1)
    if mid in (PARAM_SET, PARAM_REQUEST_READ):
        pid = msg.param_id
        return "param", op_key("param", pid.decode(errors="replace") if isinstance(pid, bytes) else pid)
    if mid == SET_POSITION_TARGET_LOCAL_NED:
        return "setpoint", op_key("setpoint", msg.vx, msg.vy, msg.vz)
    if mid == SET_MODE:
        return "command", op_key("command", 176)
    if mid == VISION_POSITION_ESTIMATE:
        return "vision", op_key("vision", msg.x, msg.y, msg.z)
    if mid == ODOMETRY:
        return "vision", op_key("vision", msg.x, msg.y, msg.z)
    return None


def frame_ids(data: bytes) -> list[tuple[int, int, int]]:
    """Every MAVLink frame in a datagram, MAVLink 2 or 1: (offset, length, message id); a datagram that does not
    parse as MAVLink frames gives what parsed before the first bad byte. (MAVSDK speaks MAVLink 1 on some of its
    links: with 25 instances in one process, measured, the link of the 20th sent every message as MAVLink 1.)"""
    out, i, n = [], 0, len(data)
    while i + 8 <= n:
        stx, length = data[i], data[i + 1]
        if stx == 0xFD and i + 12 <= n:
            size = 12 + length + (13 if data[i + 2] & 0x01 else 0)
            mid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif stx == 0xFE:
            size, mid = 8 + length, data[i + 5]
        else:
            break
        if i + size > n:
            break
        out.append((i, size, mid))
        i += size
    return out


# the leading payload bytes of messages whose first field is a clock that runs on the sender's wall time (MAVSDK
# stamps its offboard setpoints with its own time since start; SYSTEM_TIME carries the UNIX time; PING and TIMESYNC
# their senders' clocks): left out of a message's content key, or a setpoint's draw would change from run to run
WALL_CLOCK_PREFIX_B = {2: 8,             # SYSTEM_TIME.time_unix_usec
                       4: 8,             # PING.time_usec
                       84: 4,            # SET_POSITION_TARGET_LOCAL_NED.time_boot_ms
                       82: 4,            # SET_ATTITUDE_TARGET.time_boot_ms
                       111: 16}          # TIMESYNC.tc1, ts1


def content_key(data: bytes) -> bytes:
    """A datagram's content without the MAVLink sequence numbers (which depend on everything sent before) and
    without the wall-clock stamps of WALL_CLOCK_PREFIX_B: the key of its impairment draw in lockstep, the same in
    every run that sends the same messages at the same vehicle times."""
    frames = frame_ids(data)
    if not frames:
        return data
    parts = []
    for o, _, mid in frames:
        if data[o] == 0xFD:      # sysid, compid, msgid (3 bytes); payload
            header, payload = data[o + 5:o + 10], data[o + 10:o + 10 + data[o + 1]]
        else:                    # MAVLink 1: sysid, compid, msgid (1 byte); payload
            header, payload = data[o + 3:o + 6], data[o + 6:o + 6 + data[o + 1]]
        parts.append(header + payload[WALL_CLOCK_PREFIX_B.get(mid, 0):])
    return b"".join(parts)


def seed_of(*parts) -> int:
    """A 64-bit seed from the parts (a stable hash: the same in every process and run)."""
    import hashlib

    h = hashlib.blake2b(digest_size=8)
    for p in parts:
        h.update(p if isinstance(p, bytes) else repr(p).encode())
        h.update(b"\x00")
    return struct.unpack("<Q", h.digest())[0]
