"""OptiTrack NatNet, bitstream 3.1 (Motive 2.x): the packets a NatNet server sends, as bytes, and back.

Pure functions, no sockets (`etasmc_sitl.sim.mocap` owns the sockets). Layouts as libmotioncapture's
`optitrack` backend (the `motioncapture` package, src/optitrack.cpp) parses them for a server that says
NatNet 3.x, which is also what OptiTrack's own sample decoders read for 3.x; every field little-endian,
no padding:

    packet               uint16 message id, uint16 payload bytes, payload
    NAT_SERVERINFO       char name[256] (NUL padded), uint8 app version[4], uint8 NatNet version[4],
                         uint64 high-resolution clock ticks per second, uint16 data port,
                         uint8 is-multicast (1: frames go to the group, 0: to each client only),
                         uint8 multicast group address[4]                          (279 bytes)
    NAT_MODELDEF         int32 n datasets, then per rigid body (no per-dataset byte count in 3.x):
                         int32 type = 1, name\\0, int32 id, int32 parent id (-1: none),
                         float32 offset x, y, z (0: the client adds them to every position),
                         int32 markers = 0
    NAT_FRAMEOFDATA      int32 frame number;
                         int32 marker sets = 0; int32 legacy "other" markers = 0;
                         int32 rigid bodies, then per body (38 bytes):
                             int32 id, float32 x, y, z, float32 qx, qy, qz, qw,
                             float32 mean marker error (m), int16 params (bit 0: tracked in this frame);
                         int32 skeletons = 0; int32 labeled markers = 0; int32 force plates = 0;
                         int32 devices = 0;
                         uint32 timecode, uint32 timecode sub, float64 timestamp (s),
                         uint64 camera mid-exposure, camera data received, transmit (clock ticks),
                         int16 frame params, int32 end of data = 0

4.1 added a byte count after every list count (and an assets list); a 3.x client would misread those,
which is why this server says 3.1. Only rigid bodies are served: the other lists are empty, and the
decoders here refuse a packet whose other lists are not (they exist to read this server's own packets).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Sequence
from dataclasses import dataclass

NATNET_VERSION = (3, 1, 0, 0)
NAME_BYTES = 256
MAX_PACKET_BYTES = 65503             # libmotioncapture's receive buffer (and under UDP's 65507)
MAX_PAYLOAD_BYTES = MAX_PACKET_BYTES - 4
TRACKED = 0x01                       # rigid body params bit 0: tracked in this frame
RIGID_BODY_TYPE = 1                  # NAT_MODELDEF dataset type of a rigid body

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_RIGID_BODY = struct.Struct("<i3f4ffh")
_SERVER_INFO = struct.Struct(f"<{NAME_BYTES}s4B4BQHB4B")
_BODY_DEF = struct.Struct("<ii3fi")
_PREFIX_LISTS = struct.Struct("<ii")        # marker sets, other markers
_MIDDLE_LISTS = struct.Struct("<iiii")      # skeletons, labeled markers, force plates, devices
_SUFFIX = struct.Struct("<IId3Qhi")


class NatMessage(enum.IntEnum):
    """NatNet message ids (NatNetTypes.h)."""

    CONNECT = 0
    SERVERINFO = 1
    REQUEST = 2
    RESPONSE = 3
    REQUEST_MODELDEF = 4
    MODELDEF = 5
    REQUEST_FRAMEOFDATA = 6
    FRAMEOFDATA = 7
    MESSAGESTRING = 8
    DISCONNECT = 9
    KEEPALIVE = 10
    DISCONNECTBYTIMEOUT = 11
    ECHOREQUEST = 12
    ECHORESPONSE = 13
    DISCOVERY = 14
    UNRECOGNIZED_REQUEST = 100


@dataclass(frozen=True, slots=True)
class RigidBodyPose:
    """One rigid body in one frame: room frame, metres; quaternion (x, y, z, w) as NatNet orders it."""

    body_id: int
    position_m: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    tracked: bool
    mean_error_m: float = 0.0


@dataclass(frozen=True, slots=True)
class FrameStamps:
    """A frame's times: `timestamp_s` its time in seconds (NatNet's fTimestamp); the other three in ticks
    of the server's high-resolution clock (its frequency is in NAT_SERVERINFO)."""

    timestamp_s: float
    mid_exposure_ticks: int
    data_received_ticks: int
    transmit_ticks: int


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """NAT_SERVERINFO's content."""

    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_ticks_per_s: int
    data_port: int
    multicast: bool
    multicast_group: str


@dataclass(frozen=True, slots=True)
class Frame:
    """NAT_FRAMEOFDATA's content (rigid bodies only)."""

    frame_number: int
    bodies: tuple[RigidBodyPose, ...]
    stamps: FrameStamps
    params: int = 0


def packet(message: NatMessage | int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"NatNet payload of {len(payload)} bytes: at most {MAX_PAYLOAD_BYTES} fit a packet")
    return _HEADER.pack(int(message), len(payload)) + payload


def parse_header(datagram: bytes, *, trailing_ok: bool = False) -> tuple[int, bytes] | None:
    """(message id, payload) of one datagram, or None when it is not one packet: shorter than a header, or
    its size field claims more than the bytes that follow it, or (unless `trailing_ok`) fewer. OptiTrack's
    Python client (NatNet SDK 4.1) ends every request with one NUL more than its size field counts (a
    NAT_KEEPALIVE is 5 bytes that say 0): a server reads such a request with `trailing_ok`, the declared
    payload only."""
    if len(datagram) < _HEADER.size:
        return None
    message, size = _HEADER.unpack_from(datagram)
    have = len(datagram) - _HEADER.size
    if size > have or (size < have and not trailing_ok):
        return None
    return message, bytes(datagram[_HEADER.size:_HEADER.size + size])


def _name(text: str) -> bytes:
    raw = text.encode("utf-8")
    if len(raw) >= NAME_BYTES or b"\x00" in raw:
        raise ValueError(f"NatNet name {text!r}: at most {NAME_BYTES - 1} UTF-8 bytes, no NUL")
    return raw


def _ipv4(address: str) -> tuple[int, int, int, int]:
    parts = address.split(".")
    if len(parts) != 4 or not all(p.isdigit() and 0 <= int(p) <= 255 for p in parts):
        raise ValueError(f"multicast group {address!r}: expected a dotted IPv4 address")
    return tuple(int(p) for p in parts)        # type: ignore[return-value]


def server_info(app_name: str, app_version: tuple[int, int, int, int], data_port: int, clock_ticks_per_s: int,
                multicast_group: str, *, multicast: bool = True) -> bytes:
    """NAT_SERVERINFO, the answer to NAT_CONNECT: with `multicast` frames go to `multicast_group:data_port`
    (Motive's transmission type Multicast), without it only to each client (Unicast)."""
    payload = _SERVER_INFO.pack(_name(app_name), *app_version, *NATNET_VERSION, clock_ticks_per_s, data_port,
                                1 if multicast else 0, *_ipv4(multicast_group))
    return packet(NatMessage.SERVERINFO, payload)


def model_definitions(bodies: Sequence[tuple[int, str]]) -> bytes:
    """NAT_MODELDEF, the answer to NAT_REQUEST_MODELDEF: one rigid-body description per (id, name)."""
    out = [_I32.pack(len(bodies))]
    for body_id, name in bodies:
        out.append(_I32.pack(RIGID_BODY_TYPE) + _name(name) + b"\x00" + _BODY_DEF.pack(body_id, -1, 0.0, 0.0, 0.0, 0))
    return packet(NatMessage.MODELDEF, b"".join(out))


def frame_of_data(frame_number: int, bodies: Sequence[RigidBodyPose], stamps: FrameStamps) -> bytes:
    """NAT_FRAMEOFDATA: the rigid bodies of one frame and its times."""
    rigid = b"".join(_RIGID_BODY.pack(b.body_id, *b.position_m, *b.quat_xyzw, b.mean_error_m,
                                      TRACKED if b.tracked else 0) for b in bodies)
    payload = b"".join((
        _I32.pack(frame_number),
        _PREFIX_LISTS.pack(0, 0),
        _I32.pack(len(bodies)), rigid,
        _MIDDLE_LISTS.pack(0, 0, 0, 0),
        _SUFFIX.pack(0, 0, stamps.timestamp_s, stamps.mid_exposure_ticks, stamps.data_received_ticks,
                     stamps.transmit_ticks, 0, 0),
    ))
    return packet(NatMessage.FRAMEOFDATA, payload)


def unrecognized_request() -> bytes:
    return packet(NatMessage.UNRECOGNIZED_REQUEST)


# ------------------------------------------------------------------------------------------ decoders
def _expect(message: int, want: NatMessage) -> None:
    if message != want:
        raise ValueError(f"expected NatNet message {want.name} ({int(want)}), got id {message}")


def _split(datagram: bytes, want: NatMessage) -> bytes:
    parsed = parse_header(datagram)
    if parsed is None:
        raise ValueError(f"not one NatNet packet ({len(datagram)} bytes)")
    _expect(parsed[0], want)
    return parsed[1]


def decode_server_info(datagram: bytes) -> ServerInfo:
    p = _split(datagram, NatMessage.SERVERINFO)
    if len(p) != _SERVER_INFO.size:
        raise ValueError(f"NAT_SERVERINFO payload of {len(p)} bytes, expected {_SERVER_INFO.size}")
    f = _SERVER_INFO.unpack(p)
    return ServerInfo(app_name=f[0].split(b"\x00", 1)[0].decode("utf-8"), app_version=tuple(f[1:5]),
                      natnet_version=tuple(f[5:9]), clock_ticks_per_s=f[9], data_port=f[10], multicast=bool(f[11]),
                      multicast_group=".".join(map(str, f[12:16])))


def decode_model_definitions(datagram: bytes) -> list[tuple[int, str]]:
    """(id, name) of every rigid body described (3.x layout, bodies without markers only)."""
    p = _split(datagram, NatMessage.MODELDEF)
    (n,), at = _I32.unpack_from(p), _I32.size
    out = []
    for _ in range(n):
        (kind,) = _I32.unpack_from(p, at)
        if kind != RIGID_BODY_TYPE:
            raise ValueError(f"dataset type {kind}: only rigid bodies ({RIGID_BODY_TYPE}) are decoded")
        end = p.index(b"\x00", at + 4)
        name = p[at + 4:end].decode("utf-8")
        body_id, _parent, _x, _y, _z, markers = _BODY_DEF.unpack_from(p, end + 1)
        if markers:
            raise ValueError(f"rigid body {name!r} lists {markers} markers: only marker-less ones are decoded")
        out.append((body_id, name))
        at = end + 1 + _BODY_DEF.size
    if at != len(p):
        raise ValueError(f"NAT_MODELDEF: {len(p) - at} bytes after the last dataset")
    return out


def decode_frame_of_data(datagram: bytes) -> Frame:
    p = _split(datagram, NatMessage.FRAMEOFDATA)
    (number,) = _I32.unpack_from(p)
    at = _I32.size
    if any(_PREFIX_LISTS.unpack_from(p, at)):
        raise ValueError("NAT_FRAMEOFDATA with markers: only rigid bodies are decoded")
    at += _PREFIX_LISTS.size
    (n,) = _I32.unpack_from(p, at)
    at += _I32.size
    bodies = []
    for _ in range(n):
        f = _RIGID_BODY.unpack_from(p, at)
        at += _RIGID_BODY.size
        bodies.append(RigidBodyPose(body_id=f[0], position_m=tuple(f[1:4]), quat_xyzw=tuple(f[4:8]),
                                    tracked=bool(f[9] & TRACKED), mean_error_m=f[8]))
    if any(_MIDDLE_LISTS.unpack_from(p, at)):
        raise ValueError("NAT_FRAMEOFDATA with skeletons, markers, force plates or devices: not decoded")
    at += _MIDDLE_LISTS.size
    _tc, _tc_sub, t_s, mid, received, transmit, params, eod = _SUFFIX.unpack_from(p, at)
    if at + _SUFFIX.size != len(p) or eod != 0:
        raise ValueError("NAT_FRAMEOFDATA: bad end of data")
    return Frame(frame_number=number, bodies=tuple(bodies), stamps=FrameStamps(t_s, mid, received, transmit),
                 params=params)
