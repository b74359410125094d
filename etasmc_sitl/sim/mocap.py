"""The simulator's motion-capture system: an OptiTrack Motive stand-in speaking NatNet 3.1 (`natnet`).

One rigid body per vehicle, named `uav{sysid}` with id = sysid, posed in the room frame (z up; placed in
the paper frame by `MocapOptions.origin_m` / `yaw_deg`, frames.MocapFrame) with the body axes FLU. A
client (libmotioncapture's `optitrack` backend, `motioncapture.connect("optitrack", {"hostname": ...,
"port_command": ..., "interface_ip": ...})`; OptiTrack's NatNet SDK client; the `natnet` package) sends
NAT_CONNECT to the command port and gets NAT_SERVERINFO (NatNet 3.1, whether the server multicasts, the
group and data port, a 1 MHz clock), sends NAT_REQUEST_MODELDEF and gets NAT_MODELDEF; NAT_KEEPALIVE and
NAT_DISCONNECT get no answer (a client in unicast mode sends a keep-alive after every datagram it receives:
an answer would start an endless exchange); any other well-formed request gets NAT_UNRECOGNIZED_REQUEST, a
malformed datagram nothing (it is counted). Bytes past a request's declared size are ignored (OptiTrack's
Python client sends one).

Where frames go (`MocapOptions.transmission`). Motive's transmission type is a server setting, Multicast or
Unicast, that NAT_SERVERINFO reports in its is-multicast byte; a client is set to the same mode, and its
NAT_CONNECT does not say which it is in (OptiTrack's PacketClient and Python client, NatNet SDK 4.1, send
their name, zero versions and the connection options subscribedDataOnly and BitstreamVersion). On the
wire a unicast client differs in one way: it sends NAT_KEEPALIVE to the command port, and reads frames on
the socket it sends from (it states no data port). So:
- multicast: frames to the group (IP_MULTICAST_IF = the interface, loopback on, TTL 1), whether anyone
  listens or not, as Motive's; NAT_SERVERINFO says multicast.
- unicast: NAT_SERVERINFO says unicast; every client is served from its NAT_CONNECT, at the address that
  request came from, from the command socket; nothing to the group.
- both (the default): NAT_SERVERINFO says multicast, frames go to the group, and a client that connected
  and then sends NAT_KEEPALIVE is served as in unicast as well, from its first keep-alive.
A unicast client is dropped (no frames; to be served again it sends NAT_CONNECT) when no NAT_KEEPALIVE
came from it for `UNICAST_SILENCE_S` (10 s of wall time) since the last one, or since its NAT_CONNECT: it
gets NAT_DISCONNECTBYTIMEOUT; on NAT_DISCONNECT it is dropped at once. That is Motive's behaviour as users
of Motive 3.1 report it (libmotioncapture forks that talk to Motive in unicast): frames to the NAT_CONNECT's
source address, the session ended after about 10 s without a keep-alive, a repeated NAT_CONNECT not
counting as one. OptiTrack's clients send a keep-alive after every datagram they receive and at least
every 2 s (their command socket's receive timeout).

Time. Frame k (k = 1, 2, ...) is exposed at vehicle time k / rate_hz: the cameras run on the simulator's
clock, so with --speed S there are rate_hz frames per vehicle second (S * rate_hz per wall second). The
simulator ticks every tick_s; a tick at vehicle time t exposes every frame due in (t - tick_s, t], each
from that tick's truth, the position taken back to the exposure time along the true velocity (exact when
the exposure falls on the tick, as at 100 Hz with the default 10 ms tick), the attitude the tick's. A frame
leaves on the first tick at or after exposure + latency (so a latency is rounded up to the tick).

Stamps, and how a consumer computes the latency:
- `timestamp` (float64 s): the exposure's vehicle time (the vehicles' time since boot, as in the truth CSV
  and in MAVLink's time_boot_ms), exactly k / rate_hz.
- clock ticks per second = 1_000_000: the three uint64 stamps are microseconds of the simulator process's
  `time.monotonic()` (CLOCK_MONOTONIC on Linux, one clock for every process of the machine):
  camera mid-exposure = the wall time of the exposure (interpolated between the ticks around it; before the
  first tick, that tick's), camera data received =
  transmit = the wall time of the `sendto`. A consumer on the same machine gets the whole latency in wall
  seconds as `time.monotonic() - mid_exposure / 1e6` on arrival (times the speed factor for vehicle
  seconds), the server's part as (transmit - mid_exposure) / 1e6; libmotioncapture's "Camera" latency is
  that part and its "Motive" latency 0.

Impairments (vehicle time, seeded by the simulator's --seed): Gaussian noise of std `noise_m` on each
room-frame coordinate; scheduled dropouts (body untracked in frames exposed in [start, start + duration));
a per-frame, per-body probability `dropout_rate` of being untracked. An untracked body stays in the frame
with params bit 0 clear, position 0 and the identity attitude (libmotioncapture leaves it out of
`rigidBodies`). A body whose truth is not finite (a diverged plant) is untracked too.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etasmc_sitl.errors import LinkError
from etasmc_sitl.frames import frd_ned_to_flu_paper, ned_to_paper
from etasmc_sitl.lockstep import f32
from etasmc_sitl.sim import natnet
from etasmc_sitl.sim.config import MOCAP_BODY_PREFIX, MocapOptions, Transmission
from etasmc_sitl.sim.natnet import FrameStamps, NatMessage, RigidBodyPose

_log = logging.getLogger(__name__)

APP_NAME = "etasmc-sitl mocap"
APP_VERSION = (1, 0, 0, 0)
CLOCK_TICKS_PER_S = 1_000_000         # the uint64 stamps are microseconds of time.monotonic()
RECV_BYTES = 65535
EPS_S = 1e-9
MAX_CLIENTS_KEPT = 256                # clients known at once; a NAT_CONNECT beyond gets its answer, no frames
UNICAST_SILENCE_S = 10.0              # wall s without NAT_KEEPALIVE from a unicast client: it is dropped
_IDENTITY_XYZW = (0.0, 0.0, 0.0, 1.0)


def body_name(sysid: int) -> str:
    return f"{MOCAP_BODY_PREFIX}{sysid}"


@dataclass(frozen=True, slots=True)
class BodyTruth:
    """One vehicle's true state at a tick: world NED position and velocity, attitude FRD body -> NED."""

    sysid: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    landed: bool = True                  # on the ground (the plant's land detector)


@dataclass(frozen=True, slots=True)
class ExposedFrame:
    """A frame the cameras took, waiting to leave: its number, vehicle times, wall time of the exposure."""

    frame_number: int
    exposure_s: float
    send_at_s: float
    mid_exposure_wall_s: float
    bodies: tuple[RigidBodyPose, ...]


@dataclass(slots=True)
class MocapCounters:
    frames_exposed: int = 0
    frames_sent: int = 0
    untracked_scheduled: int = 0      # body-frames untracked by a --mocap-dropout window
    untracked_random: int = 0         # body-frames untracked by --mocap-dropout-rate
    untracked_invalid: int = 0        # body-frames whose truth was not finite
    bad_datagrams: int = 0            # command datagrams that were not one NatNet packet
    send_errors: int = 0
    requests: dict[str, int] = field(default_factory=dict)   # command requests by message name
    clients: int = 0                  # clients registered (NAT_CONNECT from an address not known at the time)
    unicast_clients: int = 0          # of them, served by unicast
    unicast_dropped: int = 0          # unicast clients dropped after UNICAST_SILENCE_S without a keep-alive
    unicast_datagrams: int = 0        # frames sent to a unicast client (one per client per frame)
    multicast_datagrams: int = 0      # frames sent to the group
    keepalives_unknown: int = 0       # NAT_KEEPALIVE from an address with no NAT_CONNECT (ignored)


class MocapCamera:
    """The pure part: which frames are exposed when, what they see, and when they leave. No sockets, no
    clock of its own: `advance(t_s, wall_s, truth)` is called once per simulator tick."""

    def __init__(self, options: MocapOptions, sysids: Sequence[int], *, seed: int) -> None:
        self.options = options
        self.sysids = tuple(int(s) for s in sysids)
        self.frame = options.frame
        self.counters = MocapCounters()
        noise_seq, drop_seq = np.random.SeedSequence([seed & 0xFFFFFFFF, 0x4D4F4341]).spawn(2)   # "MOCA"
        self._noise_rng = np.random.default_rng(noise_seq)
        self._drop_rng = np.random.default_rng(drop_seq)
        self._airborne_since: dict[int, float] = {}    # sysid -> exposure time it was first seen off the ground
        self._latency_s = options.latency_ms / 1000.0
        self._next_frame = 1
        self._queue: collections.deque[ExposedFrame] = collections.deque()
        self._last_t_s = 0.0
        self._last_wall_s: float | None = None

    def exposure_time_s(self, frame_number: int) -> float:
        return frame_number / self.options.rate_hz

    def advance(self, t_s: float, wall_s: float, truth: Callable[[], Sequence[BodyTruth]]) -> list[ExposedFrame]:
        """Expose every frame due by vehicle time `t_s` (truth read once, only if one is due); return the
        frames whose sending time has come, oldest first."""
        t_prev, wall_prev = self._last_t_s, self._last_wall_s
        if wall_prev is None:
            wall_prev = wall_s
        states: Sequence[BodyTruth] | None = None
        while self.exposure_time_s(self._next_frame) <= t_s + EPS_S:
            t_e = self.exposure_time_s(self._next_frame)
            if states is None:
                states = truth()
            span = t_s - t_prev
            alpha = 1.0 if span <= 0.0 else min(1.0, max(0.0, (t_e - t_prev) / span))
            self._queue.append(ExposedFrame(
                frame_number=self._next_frame, exposure_s=t_e, send_at_s=t_e + self._latency_s,
                mid_exposure_wall_s=wall_prev + alpha * (wall_s - wall_prev),
                bodies=self._expose(t_e, t_s, states)))
            self.counters.frames_exposed += 1
            self._next_frame += 1
        self._last_t_s, self._last_wall_s = t_s, wall_s
        return self.release(t_s)

    def release(self, t_s: float) -> list[ExposedFrame]:
        """The exposed frames whose sending time has come by vehicle time `t_s` (between ticks too), oldest
        first."""
        due = []
        while self._queue and self._queue[0].send_at_s <= t_s + EPS_S:
            due.append(self._queue.popleft())
        return due

    def next_send_s(self) -> float | None:
        """The vehicle time the oldest waiting frame is due to leave, None when none waits."""
        return self._queue[0].send_at_s if self._queue else None

    def _expose(self, t_e: float, t_s: float, states: Sequence[BodyTruth]) -> tuple[RigidBodyPose, ...]:
        o, c = self.options, self.counters
        n = len(states)
        pos_ned = np.array([s.pos_ned_m for s in states], float).reshape(n, 3)
        vel_ned = np.array([s.vel_ned_m_s for s in states], float).reshape(n, 3)
        back_s = t_e - t_s                       # <= 0: the exposure was before the tick
        if back_s != 0.0:
            pos_ned = pos_ned + vel_ned * back_s
        room = self.frame.from_paper(ned_to_paper(pos_ned))
        if o.noise_m > 0.0:
            room = room + self._noise_rng.normal(0.0, o.noise_m, room.shape)
        lost = self._drop_rng.random(n) < o.dropout_rate if o.dropout_rate > 0.0 else np.zeros(n, bool)
        out = []
        for i, s in enumerate(states):
            tracked = True
            if not s.landed and s.sysid not in self._airborne_since:
                self._airborne_since[s.sysid] = t_e
            airborne = self._airborne_since.get(s.sysid)
            if any(d.sysid == s.sysid and d.covers(t_e, airborne) for d in o.dropouts):
                c.untracked_scheduled += 1
                tracked = False
            elif lost[i]:
                c.untracked_random += 1
                tracked = False
            elif not (np.all(np.isfinite(room[i])) and all(map(math.isfinite, s.quat_wxyz))):
                c.untracked_invalid += 1
                tracked = False
            if tracked:
                w, x, y, z = self.frame.quat_from_paper(frd_ned_to_flu_paper(s.quat_wxyz))
                if w < 0.0:                          # one of the two signs of each rotation: w >= 0
                    w, x, y, z = -w, -x, -y, -z
                px, py, pz = (float(v) for v in room[i])
                out.append(RigidBodyPose(s.sysid, (px, py, pz), (x, y, z, w), True))
            else:
                out.append(RigidBodyPose(s.sysid, (0.0, 0.0, 0.0), _IDENTITY_XYZW, False))
        return tuple(out)


@dataclass(slots=True)
class MocapClient:
    """A client the server knows: where its datagrams come from (where unicast frames go), when its
    NAT_CONNECT or its latest NAT_KEEPALIVE came (wall s), and whether frames are unicast to it."""

    addr: tuple[str, int]
    alive_wall_s: float
    unicast: bool = False


class MocapServer:
    """`with MocapServer(options, sysids, seed=...) as server:` the NatNet server; sockets open in `open()`.

    The simulator registers `command_socket` with its selector, calls `receive(wall_s)` when it is readable
    and `tick(t_s, wall_s, truth)` every tick."""

    def __init__(self, options: MocapOptions, sysids: Sequence[int], *, seed: int,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.options = options
        self.clock = clock
        self.camera = MocapCamera(options, sysids, seed=seed)
        self.command_socket: socket.socket | None = None
        self._data_socket: socket.socket | None = None
        self._data_addr = (options.group, options.data_port_resolved)
        self.transmission = Transmission(options.transmission)
        self._server_info = natnet.server_info(APP_NAME, APP_VERSION, options.data_port_resolved,
                                               CLOCK_TICKS_PER_S, options.group,
                                               multicast=self.transmission is not Transmission.UNICAST)
        self._model_defs = natnet.model_definitions([(s, body_name(s)) for s in self.camera.sysids])
        self.clients: dict[tuple[str, int], MocapClient] = {}     # by address
        self._table_full_logged = False
        self.newest: ExposedFrame | None = None                     # the last frame sent

    @property
    def counters(self) -> MocapCounters:
        return self.camera.counters

    def __enter__(self) -> "MocapServer":
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        o = self.options
        cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.command_socket = cmd
        try:
            cmd.bind((o.interface, o.port))
        except OSError as exc:
            raise LinkError(f"mocap: cannot bind the NatNet command port {o.interface}:{o.port}: {exc}") from None
        cmd.setblocking(False)
        data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._data_socket = data
        try:
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(o.interface))
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            data.bind((o.interface, 0))
        except OSError as exc:
            raise LinkError(f"mocap: cannot send multicast to {o.group} from {o.interface}: {exc}") from None
        data.setblocking(False)

    def close(self) -> None:
        for s in (self.command_socket, self._data_socket):
            if s is not None:
                s.close()
        self.command_socket = self._data_socket = None

    # ------------------------------------------------------------------ commands
    def receive(self, wall_s: float) -> None:
        """Answer every datagram waiting on the command port."""
        sock = self.command_socket
        if sock is None:
            return
        while True:
            try:
                data, addr = sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # e.g. ICMP port unreachable from an earlier reply
                continue
            reply = self.answer(data, addr, wall_s)
            if reply is not None:
                try:
                    sock.sendto(reply, addr)
                except OSError:
                    self.counters.send_errors += 1

    def answer(self, datagram: bytes, addr: tuple[str, int], wall_s: float) -> bytes | None:
        """The reply to one command datagram from `addr` at wall time `wall_s` (None: no reply, to a
        keep-alive or a disconnect, or malformed, counted in `bad_datagrams`)."""
        c = self.counters
        parsed = natnet.parse_header(datagram, trailing_ok=True)
        if parsed is None:
            c.bad_datagrams += 1
            return None
        message, _payload = parsed
        try:
            name = NatMessage(message).name
        except ValueError:
            name = f"id {message}"
        c.requests[name] = c.requests.get(name, 0) + 1
        client = self.clients.get(addr)
        if message == NatMessage.CONNECT:
            if client is None:
                self._register(addr, wall_s)
            return self._server_info
        if message == NatMessage.KEEPALIVE:
            if client is None:
                c.keepalives_unknown += 1
                _log.debug("mocap: NAT_KEEPALIVE from %s:%d, which has not connected: ignored", *addr)
            else:
                client.alive_wall_s = wall_s
                if self.transmission is Transmission.BOTH and not client.unicast:
                    self._serve_unicast(client, "it sends NAT_KEEPALIVE")
            return None
        if message == NatMessage.DISCONNECT:
            if client is not None:
                self._forget(client, "it sent NAT_DISCONNECT")
            return None
        if message == NatMessage.REQUEST_MODELDEF:
            return self._model_defs
        return natnet.unrecognized_request()

    def _register(self, addr: tuple[str, int], wall_s: float) -> None:
        if len(self.clients) >= MAX_CLIENTS_KEPT:
            if not self._table_full_logged:
                _log.warning("mocap: %d NatNet clients known already: %s:%d and later ones get no unicast frames",
                             MAX_CLIENTS_KEPT, *addr)
                self._table_full_logged = True
            return
        client = MocapClient(addr, wall_s)
        self.clients[addr] = client
        self.counters.clients += 1
        _log.info("mocap: NatNet client %s:%d connected", *addr)
        if self.transmission is Transmission.UNICAST:
            self._serve_unicast(client, "the server is in unicast")

    def _serve_unicast(self, client: MocapClient, why: str) -> None:
        client.unicast = True
        self.counters.unicast_clients += 1
        _log.info("mocap: NatNet client %s:%d served by unicast (%s)", *client.addr, why)

    def _forget(self, client: MocapClient, why: str) -> None:
        del self.clients[client.addr]
        if client.unicast:
            _log.info("mocap: NatNet client %s:%d no longer served: %s", *client.addr, why)
        else:
            _log.debug("mocap: NatNet client %s:%d forgotten: %s", *client.addr, why)

    def expire(self, wall_s: float) -> list[tuple[str, int]]:
        """Forget every client with no NAT_CONNECT or NAT_KEEPALIVE for UNICAST_SILENCE_S by wall time
        `wall_s`; the addresses of the unicast ones among them (to be told NAT_DISCONNECTBYTIMEOUT)."""
        dropped = []
        for client in [cl for cl in self.clients.values() if wall_s - cl.alive_wall_s > UNICAST_SILENCE_S]:
            if client.unicast:
                self.counters.unicast_dropped += 1
                dropped.append(client.addr)
            self._forget(client, f"no keep-alive for {wall_s - client.alive_wall_s:.1f} s "
                                 f"(limit {UNICAST_SILENCE_S} s)")
        return dropped

    def destinations(self) -> list[tuple[str, int]]:
        """Where a frame goes now: the group (unless in unicast), then every unicast client, oldest first
        (`expire` first forgets the silent ones)."""
        out = [] if self.transmission is Transmission.UNICAST else [self._data_addr]
        return out + [cl.addr for cl in self.clients.values() if cl.unicast]

    # ------------------------------------------------------------------ frames
    def tick(self, t_s: float, wall_s: float, truth: Callable[[], Sequence[BodyTruth]]) -> None:
        """One simulator tick at vehicle time `t_s`: expose what is due and send what has waited long enough."""
        for f in self.camera.advance(t_s, wall_s, truth):
            self._send(f)

    def send_due(self, t_s: float) -> None:
        """Between ticks: send the frames due by vehicle time `t_s` (a latency shorter than a tick is kept)."""
        for f in self.camera.release(t_s):
            self._send(f)

    def next_send_s(self) -> float | None:
        return self.camera.next_send_s()

    def _send(self, f: ExposedFrame) -> None:
        data, cmd = self._data_socket, self.command_socket
        if data is None or cmd is None:
            return
        now = self.clock()
        transmit = int(now * CLOCK_TICKS_PER_S)
        mid = int(f.mid_exposure_wall_s * CLOCK_TICKS_PER_S)
        stamps = FrameStamps(timestamp_s=f.exposure_s, mid_exposure_ticks=mid, data_received_ticks=transmit,
                             transmit_ticks=transmit)
        pkt = natnet.frame_of_data(f.frame_number, f.bodies, stamps)
        c = self.counters
        for addr in self.expire(now):
            try:
                cmd.sendto(natnet.packet(NatMessage.DISCONNECTBYTIMEOUT), addr)
            except OSError:
                c.send_errors += 1
        sent = False
        for addr in self.destinations():
            group = addr == self._data_addr
            try:      # the group from the data socket; a unicast client from the socket its requests reach
                (data if group else cmd).sendto(pkt, addr)
            except OSError:
                c.send_errors += 1
                continue
            sent = True
            if group:
                c.multicast_datagrams += 1
            else:
                c.unicast_datagrams += 1
        if sent:
            c.frames_sent += 1
            self.newest = f

    def newest_digest(self) -> dict[str, Any] | None:
        """The newest frame sent, as a client sees it (lockstep: `etasmc_sitl.lockstep`, "at"): its number and
        each tracked body's room-frame position as the wire's float32, by body name; None before the first."""
        f = self.newest
        if f is None:
            return None
        return {"frame": f.frame_number,
                "bodies": {body_name(b.body_id): [f32(v) for v in b.position_m] for b in f.bodies if b.tracked}}

    # ------------------------------------------------------------------ records
    def ready_record(self) -> dict[str, Any]:
        o = self.options
        return {
            "command_port": o.port, "data_port": o.data_port_resolved, "group": o.group, "interface": o.interface,
            "natnet_version": ".".join(map(str, natnet.NATNET_VERSION)), "clock_ticks_per_s": CLOCK_TICKS_PER_S,
            "rate_hz": o.rate_hz, "noise_m": o.noise_m, "latency_ms": o.latency_ms, "dropout_rate": o.dropout_rate,
            "dropouts": [{"body": d.body, "start_s": d.start_s, "duration_s": d.duration_s,
                          "after_takeoff": d.after_takeoff} for d in o.dropouts],
            "origin_m": list(o.origin_m), "yaw_deg": o.yaw_deg,
            "transmission": self.transmission.value, "unicast_silence_s": UNICAST_SILENCE_S,
            "bodies": [{"name": body_name(s), "id": s} for s in self.camera.sysids],
        }

    def stopped_record(self) -> dict[str, Any]:
        c = self.counters
        return {
            "frames_exposed": c.frames_exposed, "frames_sent": c.frames_sent,
            "untracked_scheduled": c.untracked_scheduled, "untracked_random": c.untracked_random,
            "untracked_invalid": c.untracked_invalid, "bad_datagrams": c.bad_datagrams,
            "send_errors": c.send_errors, "requests": dict(sorted(c.requests.items())), "clients": c.clients,
            "unicast_clients": c.unicast_clients, "unicast_dropped": c.unicast_dropped,
            "unicast_datagrams": c.unicast_datagrams, "multicast_datagrams": c.multicast_datagrams,
            "keepalives_unknown": c.keepalives_unknown,
        }
