"""The simulator's MAVLink transport: one UDP socket per vehicle, PX4 SITL's ports, the link impairment.

Instance i binds `vehicle_port_base + i` (PX4: 14580 + i) and sends everything to `host:base_port + i`, where
MAVSDK listens (`udpin://...:14540+i`) and from where it replies; its heartbeats also go to `host:gcs_port`
(14550); whoever sends it a valid MAVLink datagram becomes one of its peers and gets its full telemetry too
(QGroundControl, mavutil, MAVProxy), until silent for `PEER_TIMEOUT_S`. Outgoing messages of one tick to one peer
share a datagram (PX4 does the same), at most `MAX_DATAGRAM_BYTES` long.

The impairment (loss, latency, jitter; `etasmc_sitl.impairment`) runs on the link's clock (`link_now`): the wall
clock in real time (it is the network's), the vehicles' clock in lockstep, where every draw is keyed by the
datagram's content and its vehicle time (`lockstep.seed_of`), so that a run repeats whatever else MAVSDK sends.

For lockstep (`pacing.Lockstep`) the transport tells which API ports it sent to (`sent_to`), what tracked
operations it got from them (`received`), and holds a participant's setpoints while the simulator stands still
(`hold_setpoints`): only the one the participant declared in its grant reaches the vehicle, so MAVSDK's own
repetition (20 Hz of wall time) of an older setpoint cannot overtake the newer one. In lockstep without
impairment what the vehicles send while the simulator runs is held until it stops (`send_held`), one datagram
per link and stop with the stop's marker at its end: nobody can act on it earlier (a participant's clock stands
until the stop), and it saves the receiving ground station a wake-up per tick and vehicle.
"""

from __future__ import annotations

import random
import selectors
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl import lockstep
from etasmc_sitl.errors import LinkError
from etasmc_sitl.impairment import DelayLine
from etasmc_sitl.sim.config import SimOptions
from etasmc_sitl.sim.world import SimVehicle

MAX_DATAGRAM_BYTES = 1400
PEER_TIMEOUT_S = 30.0
RECV_BYTES = 65535


class Transport:
    def __init__(self, options: SimOptions, selector: selectors.BaseSelector) -> None:
        self.options = options
        self.selector = selector
        self.impaired = options.loss > 0 or options.latency_ms > 0 or options.jitter_ms > 0
        self.inbound = DelayLine()
        self.outbound = DelayLine()
        self.lockstep = False                # lockstep: operations reported, setpoints as declared, keyed draws
        self.sent_to: set[int] = set()       # API ports sent to since the last `take_sent`
        self.answered: set[int] = set()      # ... sent an answer to (lockstep.ANSWERS: not a stream's message)
        self.received: list[tuple] = []     # (sysid, kind, key, 'got' | 'delivered') from API ports (lockstep)
        self.hold_setpoints = False          # lockstep, standing still: a participant's setpoints wait
        self.held: dict[int, list[bytes]] = {}   # sysid -> its setpoint datagrams held, in order
        self.declared: dict[int, list] = {}  # sysid -> the setpoint key its participant declared last
        self.awaiting: dict[int, list] = {}  # sysid -> a declared setpoint not arrived yet (time waits for it)
        self.awaiting_since: float | None = None
        self.dropped_setpoints = 0           # lockstep: MAVSDK's repetitions of a superseded setpoint
        self.outgoing: dict[tuple[int, tuple[str, int]], tuple[SimVehicle, list[bytes]]] = {}   # held until a stop
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    # ------------------------------------------------------------------ sockets
    def bind(self, sv: SimVehicle, port: int) -> None:
        o = self.options
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((o.host, port))
        except OSError as exc:
            sock.close()
            raise LinkError(f"vehicle {sv.instance}: cannot bind UDP {o.host}:{port}: {exc}") from None
        sock.setblocking(False)
        sv.sock = sock
        self.selector.register(sock, selectors.EVENT_READ, sv)

    def close(self, vehicles: list[SimVehicle]) -> None:
        for sv in vehicles:
            if sv.sock is not None:
                sv.sock.close()

    # ------------------------------------------------------------------ in
    def receive(self, sv: SimVehicle, now: float, link_now: float) -> None:
        while True:
            try:
                data, addr = sv.sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # e.g. ICMP port unreachable surfacing as ECONNREFUSED
                continue
            if addr == sv.api_addr and not self._from_participant(sv, data):
                continue
            if self.impaired:
                release = self._release(sv.rx_link, "rx", sv, data, link_now)
                if release is not None:
                    self.inbound.push(release, (sv, data, addr))
            else:
                self.deliver_in(sv, data, addr, now, link_now)

    def _from_participant(self, sv: SimVehicle, data: bytes) -> bool:
        """What came from the API port: its tracked operations noted (lockstep); a setpoint held or dropped as
        the participant declared (`hold_setpoints`, `declared`). False: not to be delivered (now)."""
        if not self.lockstep:
            return True
        frames = lockstep.frame_ids(data)
        ops = self._ops(data, frames)
        if not ops:
            return True
        self.received += [(sv.sysid, kind, key, "got") for kind, key in ops]
        setpoint = next((key for kind, key in ops if kind == "setpoint"), None)
        if setpoint is None:
            return True
        if self.awaiting.get(sv.sysid) == setpoint:
            del self.awaiting[sv.sysid]          # the one its grant waits for: to the vehicle now
            self.declared[sv.sysid] = setpoint
            return True
        if len(frames) > 1:                      # it shares its datagram: delivered as it came
            return True
        if self.hold_setpoints:
            self.held.setdefault(sv.sysid, []).append(data)
            return False
        if sv.sysid in self.declared and setpoint != self.declared[sv.sysid]:
            self.dropped_setpoints += 1
            return False
        return True

    def _ops(self, data: bytes, frames=None) -> list[tuple[str, list]]:
        """The tracked operations in a datagram (lockstep.message_op)."""
        frames = lockstep.frame_ids(data) if frames is None else frames
        out = []
        for off, size, mid in frames:
            if mid not in lockstep.TRACKED:
                continue
            try:
                msgs = self._parser.parse_buffer(data[off:off + size]) or []
            except mavlink.MAVError:
                continue
            out += [op for op in map(lockstep.message_op, msgs) if op is not None]
        return out

    def release_held(self, declared: dict[int, list], awaited: list[int], now: float, link_now: float,
                     vehicles: list[SimVehicle]) -> None:
        """A participant's grant: its declared setpoints are the ones that count. Of those held, the last that
        matches reaches its vehicle now, the others are dropped; one of `awaited` (sent since its last grant) not
        here yet is waited for (`awaiting`: time stands still until it comes)."""
        self.declared.update(declared)
        mine = {sv.sysid: sv for sv in vehicles}
        for sysid in awaited:
            if sysid in mine and sysid in self.declared:
                self.awaiting[sysid] = self.declared[sysid]
        for sysid in sorted(set(self.held) & set(mine)):
            datas = self.held.pop(sysid)
            want = ("setpoint", self.declared.get(sysid))
            match = [d for d in datas if any(lockstep.message_op(m) == want for m in self._parser.parse_buffer(d) or [])]
            self.dropped_setpoints += len(datas) - bool(match)
            if not match:
                continue
            if self.awaiting.get(sysid) == want[1]:
                del self.awaiting[sysid]
            sv, data = mine[sysid], match[-1]
            if self.impaired:
                release = self._release(sv.rx_link, "rx", sv, data, link_now)
                if release is not None:
                    self.inbound.push(release, (sv, data, sv.api_addr))
            else:
                self.deliver_in(sv, data, sv.api_addr, now, link_now)

    def deliver_in(self, sv: SimVehicle, data: bytes, addr: tuple[str, int], now: float, link_now: float) -> None:
        """One datagram to its vehicle at wall time `now`, link time `link_now` (the vehicles' in lockstep): what
        the vehicle answers leaves at once, its impairment drawn on the link's clock."""
        if self.lockstep and addr == sv.api_addr and not self.impaired:
            # handed to the vehicle now: it answers now (a participant waits for the answer, not for time); over an
            # impaired link the answer needs vehicle time (its latency) or never comes: the participant must not
            # wait for it before it lets time run
            self.received += [(sv.sysid, kind, key, "delivered") for kind, key in self._ops(data)
                              if kind in ("command", "param")]
        before = sv.shim.counters.rx_messages
        if sv.tlog is not None:
            sv.tlog.write_datagram(data, time.time())      # wall clock: as a ground station stamps
        sv.shim.receive(data, now)
        if sv.shim.counters.rx_messages > before and addr != sv.api_addr:
            sv.peers[addr] = now
        self.flush(sv, now, link_now)

    def deliver_due(self, now: float, link_now: float) -> None:
        for sv, data, addr in self.inbound.pop_due(link_now):
            self.deliver_in(sv, data, addr, now, link_now)
        for sv, data, addr in self.outbound.pop_due(link_now):
            self.sendto(sv, data, addr)

    def next_release_s(self) -> float | None:
        times = [r for r in (self.inbound.next_release_s(), self.outbound.next_release_s()) if r is not None]
        return min(times) if times else None

    # ------------------------------------------------------------------ out
    def flush(self, sv: SimVehicle, now: float, link_now: float) -> None:
        """Everything the shim has to send, to its API port, its peers, and (heartbeats) the GCS port; `now` is the
        wall clock, `link_now` the link's (the impairment's: the vehicles' time in lockstep, else the wall's)."""
        out = sv.shim.drain()
        if not out:
            return
        if out and sv.tlog is not None:
            sv.tlog.write_datagram(b"".join(b for b, _ in out), time.time())   # one record per message
        every = chunks([b for b, _ in out])
        heartbeats = [b for b, hb in out if hb]
        peers = sv.peers
        if peers:
            for addr, seen in list(peers.items()):
                if now - seen > PEER_TIMEOUT_S:
                    del peers[addr]
        for addr in (sv.api_addr, *peers):
            for chunk in every:
                self._send(sv, chunk, addr, link_now)
        if heartbeats and sv.gcs_addr not in peers and sv.gcs_addr != sv.api_addr:
            for chunk in chunks(heartbeats):
                self._send(sv, chunk, sv.gcs_addr, link_now)

    def _send(self, sv: SimVehicle, data: bytes, addr: tuple[str, int], link_now: float) -> None:
        if self.impaired:
            release = self._release(sv.tx_link, "tx", sv, data, link_now)
            if release is not None:
                self.outbound.push(release, (sv, data, addr))
            return
        if self.lockstep:
            self.outgoing.setdefault((sv.instance, addr), (sv, []))[1].append(data)
            self._note_sent(sv, data, addr)
            return
        self.sendto(sv, data, addr)

    def send_held(self, sv: SimVehicle | None = None, marker: bytes = b"") -> None:
        """Send what lockstep held (`sv`'s only, with `marker` at the end of its API link's datagram; or all)."""
        for key in [k for k, (v, _) in self.outgoing.items() if sv is None or v is sv]:
            v, parts = self.outgoing.pop(key)
            if marker and key[1] == v.api_addr:
                parts.append(marker)
                marker = b""
            for chunk in chunks(parts):
                self._sendto(v, chunk, key[1])
        if marker:
            self._sendto(sv, marker, sv.api_addr)

    def _sendto(self, sv: SimVehicle, data: bytes, addr: tuple[str, int]) -> bool:
        try:
            sv.sock.sendto(data, addr)
        except OSError:
            sv.send_errors += 1
            return False
        return True

    def sendto(self, sv: SimVehicle, data: bytes, addr: tuple[str, int]) -> None:
        if self._sendto(sv, data, addr):
            self._note_sent(sv, data, addr)

    def _note_sent(self, sv: SimVehicle, data: bytes, addr: tuple[str, int]) -> None:
        if addr == sv.api_addr:
            self.sent_to.add(addr[1])
            if self.lockstep and addr[1] not in self.answered and any(
                    mid in lockstep.ANSWERS for _, _, mid in lockstep.frame_ids(data)):
                self.answered.add(addr[1])

    def take_sent(self) -> tuple[set[int], set[int]]:
        """(API ports sent anything, API ports sent an answer) since the last call."""
        out, ans = self.sent_to, self.answered
        self.sent_to, self.answered = set(), set()
        return out, ans

    def _release(self, link, direction: str, sv: SimVehicle, data: bytes, link_now: float) -> float | None:
        """The impairment's release time of one datagram; in lockstep its draws keyed by what it is and when."""
        if self.lockstep:
            link._rng = random.Random(lockstep.seed_of(self.options.seed, direction, sv.instance,
                                                       round(link_now * 1e6), lockstep.content_key(data)))
        return link.release_time(link_now)


def marker_datagram(sysid: int, t_s: float, seq: int) -> bytes:
    """The end-of-step marker a participant waits for on this vehicle's link (lockstep.MARKER_NAME)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink_named_value_int_message(int(round(t_s * 1000)) & 0xFFFFFFFF,
                                                   lockstep.MARKER_NAME.encode(), int(seq)).pack(mav)


def chunks(messages: list[bytes]) -> list[bytes]:
    """Pack whole messages into datagrams of at most MAX_DATAGRAM_BYTES."""
    out: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for m in messages:
        if cur and size + len(m) > MAX_DATAGRAM_BYTES:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(m)
        size += len(m)
    if cur:
        out.append(b"".join(cur))
    return out
