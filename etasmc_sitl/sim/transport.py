"""The simulator's MAVLink transport: one UDP socket per vehicle, PX4 SITL's ports, the link impairment.

Instance i binds `vehicle_port_base + i` (PX4: 14580 + i) and sends everything to `host:base_port + i`, where
MAVSDK listens (`udpin://...:14540+i`) and from where it replies; its heartbeats also go to `host:gcs_port`
(14550); whoever sends it a valid MAVLink datagram becomes one of its peers and gets its full telemetry too
(QGroundControl, mavutil, MAVProxy), until silent for `PEER_TIMEOUT_S`. Outgoing messages of one tick to one peer
share a datagram (PX4 does the same), at most `MAX_DATAGRAM_BYTES` long.

The impairment (loss, latency, jitter; `etasmc_sitl.impairment`) runs on the link's clock (`link_now`): the wall
clock in real time (it is the network's), the vehicles' clock in lockstep, where every draw is keyed by the
content, the vehicle time and how often that content was drawn then (`_draw`, `lockstep.seed_of`), so that a run
repeats whatever else MAVSDK sends: each outgoing message is drawn on its own (`_send_keyed`), and MAVSDK's 20 Hz
setpoint repetition is modelled in vehicle time (`offer_due`: its own, on the wall clock, is dropped). A
command's answer is reported when it leaves ("answered") or is lost ("lost"), so the participant knows whether
to wait for its MAVSDK call or for MAVSDK's retry (docs/sim.md, "Latency and loss in lockstep").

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
SETPOINT_REPEAT_S = 0.05     # lockstep over an impaired link: MAVSDK's offboard setpoint repetition (20 Hz), in
                             # vehicle time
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
        # lockstep over an impaired link: each participant's setpoint repeated in vehicle time ([vehicle, datagram,
        # next offer's vehicle time] by sysid), the draws' occurrence counts and the streams' release floors
        self.offers: dict[int, list] = {}
        self._occurrences: dict[tuple, int] = {}
        self._occurrences_t_us = 0
        self._floors: dict[tuple, float] = {}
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
            if self.lockstep and self.impaired and addr == sv.api_addr:
                self._from_participant_impaired(sv, data, link_now)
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
        if sv.sysid in self.declared:
            # MAVSDK's own repetition (its 20 Hz runs on the wall clock; in lockstep the participant repeats its
            # setpoint itself): dropped, the newest one too. Delivered, it would reach the vehicle at a vehicle time
            # the wall clock chose, and a vehicle on external vision maps each setpoint it receives through its
            # newest vision fit (a repetition so changed a mocap flight's plant in the ninth digit)
            self.dropped_setpoints += 1
            return False
        return True

    def _from_participant_impaired(self, sv: SimVehicle, data: bytes, link_now: float) -> None:
        """Lockstep over an impaired link, what came from the API port. A setpoint the participant declared (or
        sent before it declared any) is MAVSDK's new setpoint: from now on the simulator offers it to the link
        every SETPOINT_REPEAT_S of vehicle time, as MAVSDK's 20 Hz repetition would (`offer_due`), each offer
        drawn on its own; MAVSDK's own repetitions (wall time) and superseded setpoints are dropped. Anything else
        is drawn now: a command or parameter lost is not reported (the participant waits, standing still, for
        MAVSDK's retry, which is drawn anew), one that passes is reported got and reaches the vehicle after its
        delay."""
        frames = lockstep.frame_ids(data)
        ops = self._ops(data, frames)
        setpoint = next((key for kind, key in ops if kind == "setpoint"), None)
        if setpoint is not None and len(frames) == 1:
            self.received.append((sv.sysid, "setpoint", setpoint, "got"))
            if self.awaiting.get(sv.sysid) == setpoint:
                del self.awaiting[sv.sysid]         # the one its grant waits for
                self._offer(sv, data, link_now)
            elif self.hold_setpoints:
                self.held.setdefault(sv.sysid, []).append(data)
            elif sv.sysid not in self.declared:     # before its first grant declared any
                self._offer(sv, data, link_now)
            else:
                self.dropped_setpoints += 1
            return
        release = self._release(sv.rx_link, "rx", sv, data, link_now)
        if release is None:
            return
        self.received += [(sv.sysid, kind, key, "got") for kind, key in ops]
        self.inbound.push(release, (sv, data, sv.api_addr))

    def _offer(self, sv: SimVehicle, data: bytes, link_now: float) -> None:
        """`data` (a setpoint) is the one MAVSDK repeats from now on (`offer_due`); its first offer is now."""
        self.offers[sv.sysid] = [sv, data, link_now]
        self.offer_due(link_now)

    def offer_due(self, link_now: float) -> None:
        """Lockstep over an impaired link: every setpoint offer due by `link_now` is drawn (keyed by its vehicle
        time) and, if it passes, queued for its vehicle."""
        for entry in self.offers.values():
            sv, data, due = entry
            while due <= link_now + 1e-9:
                release = self._release(sv.rx_link, "rx", sv, data, due)
                if release is not None:
                    self.inbound.push(release, (sv, data, sv.api_addr))
                due = round(due + SETPOINT_REPEAT_S, 9)
            entry[2] = due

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
            fresh = self.awaiting.get(sysid) == want[1]
            if fresh:
                del self.awaiting[sysid]
            sv, data = mine[sysid], match[-1]
            if self.impaired:
                if fresh or sysid not in self.offers:
                    self._offer(sv, data, link_now)    # MAVSDK's new setpoint, repeated in vehicle time
                else:
                    self.dropped_setpoints += 1        # a repetition: the offers repeat it
            elif fresh:
                self.deliver_in(sv, data, sv.api_addr, now, link_now)
            else:
                self.dropped_setpoints += 1            # MAVSDK's repetition, held while standing still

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
        if self.lockstep:
            self.offer_due(link_now)
        for sv, data, addr in self.inbound.pop_due(link_now):
            self.deliver_in(sv, data, addr, now, link_now)
        groups: dict[tuple[int, tuple[str, int]], tuple[SimVehicle, list[bytes]]] = {}
        for item in self.outbound.pop_due(link_now):
            sv, data, addr = item[:3]
            if len(item) == 3:
                self.sendto(sv, data, addr)
                continue
            groups.setdefault((sv.instance, addr), (sv, []))[1].append(data)   # released messages (lockstep)
            if item[3] is not None:
                self.received.append((sv.sysid, *item[3], "answered"))
        for (_, addr), (sv, msgs) in groups.items():
            for chunk in chunks(msgs):
                self.sendto(sv, chunk, addr)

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
        if self.impaired and self.lockstep:
            self._send_keyed(sv, data, addr, link_now)
            return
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

    def _send_keyed(self, sv: SimVehicle, data: bytes, addr: tuple[str, int], link_now: float) -> None:
        """Lockstep over an impaired link: each message drawn on its own, keyed by its content and vehicle time
        (what else the tick sent, e.g. an answer to one of MAVSDK's wall-clock requests, does not change its
        draw), never released before the last message of its kind to that address (no reordering within a
        stream). An answer to the participant's command or parameter that is lost is reported ("lost": it waits
        for MAVSDK's retry) and stops the simulator at this tick as a sent answer would."""
        role = "api" if addr == sv.api_addr else "gcs" if addr == sv.gcs_addr else "peer"
        for off, size, mid in lockstep.frame_ids(data):
            msg = data[off:off + size]
            release = self._draw(sv.tx_link, "tx", sv, lockstep.content_key(msg), link_now,
                                 None if mid in lockstep.ANSWERS or mid == 0 else (role, mid))
            answer = self._answer_op(msg) if role == "api" and mid in lockstep.ANSWER_OPS else None
            if release is None:
                if answer is not None:
                    self.received.append((sv.sysid, *answer, "lost"))
                if role == "api" and mid in lockstep.ANSWERS:
                    self.answered.add(addr[1])
                continue
            self.outbound.push(release, (sv, msg, addr, answer))

    def _answer_op(self, msg: bytes) -> tuple[str, list] | None:
        """(kind, key) of the operation a COMMAND_ACK or PARAM_VALUE answers (the ack's key is its command id)."""
        try:
            (m,) = self._parser.parse_buffer(msg) or [None]
        except (mavlink.MAVError, ValueError):
            return None
        if m is None:
            return None
        if m.get_msgId() == lockstep.COMMAND_ACK:
            return "command", [int(m.command)]
        pid = m.param_id
        return "param", lockstep.op_key("param", pid.decode(errors="replace") if isinstance(pid, bytes) else pid)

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
            frames = lockstep.frame_ids(data)
            # only the setpoint offers are a stream (in order); a command or an answer of MAVSDK's own (its wall
            # clock) must not hold back one of the participant's
            mid = frames[0][2] if frames else -1
            return self._draw(link, direction, sv, lockstep.content_key(data), link_now,
                              "setpoint" if mid == lockstep.SET_POSITION_TARGET_LOCAL_NED else None)
        return link.release_time(link_now)

    def _draw(self, link, direction: str, sv: SimVehicle, content: bytes, link_now: float, stream) -> float | None:
        """Lockstep: one draw of `link`'s impairment (loss, then latency + jitter) from a seed of the simulator's
        seed, the direction, the vehicle, the vehicle time, the content and how many times that content was drawn
        at that time before (a retry of a lost command is drawn anew); never released before the last release
        of its `stream` (the same kind of message to the same address; None: not a stream, e.g. an answer or a
        heartbeat, which the wall clock may time), so a stream is never reordered."""
        t_us = round(link_now * 1e6)
        if t_us > self._occurrences_t_us + 1_000_000:
            self._occurrences = {k: n for k, n in self._occurrences.items() if k[2] >= t_us - 1_000_000}
            self._occurrences_t_us = t_us
        key = (direction, sv.instance, t_us, content)
        n = self._occurrences.get(key, 0)
        self._occurrences[key] = n + 1
        rng = random.Random(lockstep.seed_of(self.options.seed, direction, sv.instance, t_us, content, n))
        if link.loss > 0.0 and rng.random() < link.loss:
            link.dropped += 1
            return None
        link.passed += 1
        delay = link.latency_s + (rng.uniform(-link.jitter_s, link.jitter_s) if link.jitter_s > 0.0 else 0.0)
        release = link_now + max(delay, 0.0)
        if stream is None:
            return release
        floor_key = (direction, sv.instance, stream)
        release = max(release, self._floors.get(floor_key, 0.0))
        self._floors[floor_key] = release
        return release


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
