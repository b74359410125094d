"""The ground station's telemetry log, `ground-ALG.tlog`: every MAVLink packet the ground station received
and every one it sent, each with its wall-clock time, written as a standard tlog (`runlog.tlog`).

A listening UDP link (`udpin://HOST:PORT`, the SITL default and the usual Wi-Fi bridge) is tapped by a relay
of ours, as a MAVLink router sits between a vehicle and QGroundControl: the relay binds HOST:PORT in MAVSDK's
place, and MAVSDK listens on a loopback port the relay sends to (`tap(url)` returns MAVSDK's URL). Every
datagram is copied to the tlog as it passes, in either direction, so the log holds what the vehicles sent
(telemetry, COMMAND_ACK, PARAM_VALUE, LOG_DATA ...) and what MAVSDK sent them (commands, offboard
setpoints, mocap poses). The vehicles see the relay's socket where they saw MAVSDK's: the same address and
port. MAVSDK's answers go to every vehicle address heard on that port, as MAVSDK's own udpin link does.

Any other link (serial, TCP, `udpout://`) cannot be tapped that way; for it the log falls back to MAVSDK's
forwarding (`forward_url`): MAVSDK 4.1 copies, to a connection added with `ForwardingOption.ON`, what it
receives on another such connection, except a message whose target is the ground station itself (MAVLink's
routing rules: COMMAND_ACK and the other answers stay out), and of its own messages only those without a
target system (its HEARTBEAT, mocap poses). That log lacks the answers and the commands; `fell_back` says
which links it concerns, and the flight logs it.

All sockets are served by one thread of their own with a selector, not by the event loop: at 50 Hz of
ODOMETRY and the rest, three vehicles send about 500 packets per second, which the law's loop should not
have to serve.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
import time
from pathlib import Path

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.links import parse_url
from etasmc_sitl.runlog.tlog import TlogWriter

log = logging.getLogger(__name__)

POLL_S = 0.2                 # how often the thread looks at its stop flag when nothing arrives
RECV_BUFFER_B = 1 << 20      # a burst of the whole fleet's telemetry while the thread waits for the GIL
LOOPBACK = "127.0.0.1"
TAPPED_SCHEMES = ("udpin", "udp")     # MAVSDK's listening UDP links (udp:// is udpin's older name)


class _Tap:
    """One tapped udpin link: `outer` bound where MAVSDK would have listened, `inner` sending to MAVSDK."""

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        self.outer = _udp_socket((host or "0.0.0.0", port), f"{url} (the link the vehicles send to)")
        try:
            self.inner = _udp_socket((LOOPBACK, 0), "the relay's loopback side")
            self.mavsdk_addr = (LOOPBACK, _free_udp_port())
        except LinkError:
            self.outer.close()
            raise
        self.remotes: dict[tuple[str, int], None] = {}     # vehicle addresses heard, in order

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://{self.mavsdk_addr[0]}:{self.mavsdk_addr[1]}"

    def from_vehicle(self, data: bytes, addr: tuple[str, int]) -> None:
        self.remotes.setdefault(addr, None)
        self._send(self.inner, data, self.mavsdk_addr)

    def from_mavsdk(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr != self.mavsdk_addr:        # nobody else should send to the relay's loopback side
            return
        for remote in self.remotes:
            self._send(self.outer, data, remote)

    def _send(self, sock: socket.socket, data: bytes, addr: tuple[str, int]) -> None:
        try:
            sock.sendto(data, addr)
        except OSError as exc:    # a full buffer or an unreachable vehicle: a lost datagram, as on the air
            log.debug("tlog relay %s: sending to %s failed: %s", self.url, addr, exc)

    def close(self) -> None:
        self.outer.close()
        self.inner.close()


def _udp_socket(addr: tuple[str, int], what: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_B)
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise LinkError(f"ground tlog: cannot open UDP {addr[0]}:{addr[1]} for {what}: {exc}") from None
    sock.setblocking(False)
    return sock


def _free_udp_port() -> int:
    """A loopback UDP port free now, for MAVSDK to bind a moment later (it binds it itself)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class TlogCapture:
    """`with TlogCapture(path) as cap:` the ground tlog at `path`. `cap.tap(url)` gives the URL MAVSDK must
    use for the link `url` (a relay for udpin links, the link itself otherwise); `cap.forward_url` is the
    `udpout://` URL to add, with forwarding on, beside every link that was not tapped."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._selector: selectors.BaseSelector | None = None
        self._sink: socket.socket | None = None         # the forwarding fallback's socket
        self._taps: list[_Tap] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.writer: TlogWriter | None = None
        self.fell_back: list[str] = []                   # links logged through MAVSDK's forwarding
        self.datagrams = 0

    @property
    def forward_url(self) -> str:
        if self._sink is None:
            raise LinkError("the tlog capture is not open")
        return f"udpout://{LOOPBACK}:{self._sink.getsockname()[1]}"

    def tap(self, url: str) -> str:
        """The URL to give MAVSDK for the link `url`: for `udpin://HOST:PORT` a relay's loopback port (the
        relay now holds HOST:PORT); for any other link `url` itself (add `forward_url` beside it)."""
        if self._selector is None:
            raise LinkError("the tlog capture is not open")
        u = parse_url(url, check_device=False)
        if u.scheme not in TAPPED_SCHEMES:
            self.fell_back.append(url)
            log.warning("ground tlog: %s is not a listening UDP link; its log comes from MAVSDK's forwarding and "
                        "lacks the answers addressed to the ground station (COMMAND_ACK ...) and its commands", url)
            return url
        t = _Tap(url, u.host, u.port)
        self._taps.append(t)     # epoll: registering while the thread waits in select() is safe
        self._selector.register(t.outer, selectors.EVENT_READ, t.from_vehicle)
        self._selector.register(t.inner, selectors.EVENT_READ, t.from_mavsdk)
        return t.mavsdk_url

    def __enter__(self) -> "TlogCapture":
        self._sink = _udp_socket((LOOPBACK, 0), "MAVSDK's forwarding")
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._sink, selectors.EVENT_READ, None)
        self.writer = TlogWriter(self.path)
        self._thread = threading.Thread(target=self._serve, name="ground-tlog", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        assert self._selector is not None and self.writer is not None
        while not self._stop.is_set():
            for key, _ in self._selector.select(timeout=POLL_S):
                while True:          # drain the socket: one wake-up serves a burst
                    try:
                        data, addr = key.fileobj.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError as exc:      # closed under us: the end
                        if not self._stop.is_set():
                            log.error("ground tlog %s: %s", self.path, exc)
                        return
                    self.datagrams += 1
                    self.writer.write_datagram(data, time.time())
                    if key.data is not None:
                        key.data(data, addr)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * POLL_S + 1.0)
        if self._selector is not None:
            self._selector.close()
        for t in self._taps:
            t.close()
        if self._sink is not None:
            self._sink.close()
        if self.writer is not None:
            self.writer.close()
            log.info("ground tlog %s: %d packets (%d bytes not MAVLink)", self.path, self.writer.packets,
                     self.writer.skipped_bytes)
