"""The ground station's telemetry log: what MAVSDK receives, forwarded to a UDP socket of ours, written
as a standard tlog (`runlog.tlog`).

MAVSDK 4.1 forwards, between the connections added with `ForwardingOption.ON`, every message it
receives on one of them; it does not forward the messages it sends itself, except that a message
without a target system (its own HEARTBEAT, a mocap VISION_POSITION_ESTIMATE / ODOMETRY) goes out on
every connection, ours included. So the vehicle link and `udpout://127.0.0.1:PORT` are both added
with forwarding on: the tlog then holds everything the vehicles sent (one packet per datagram,
measured) and MAVSDK's untargeted messages, but not its commands or offboard setpoints (those have a
target system and go only to the link that has seen it).

The socket is read by a thread of its own, not by the event loop: at 50 Hz of ODOMETRY and the rest,
three vehicles send about 500 packets per second, which the law's loop should not have to serve.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from pathlib import Path

from etasmc_sitl.errors import LinkError
from etasmc_sitl.runlog.tlog import TlogWriter

log = logging.getLogger(__name__)

POLL_S = 0.2          # how often the reader thread looks at its stop flag when nothing arrives


class TlogCapture:
    """`with TlogCapture(path) as cap:` a loopback UDP socket whose datagrams are written to `path`
    (tlog) with their arrival time; `cap.url` is the `udpout://` URL to give MAVSDK."""

    def __init__(self, path: Path, host: str = "127.0.0.1") -> None:
        self.path = Path(path)
        self.host = host
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.writer: TlogWriter | None = None
        self.datagrams = 0

    @property
    def port(self) -> int:
        if self._sock is None:
            raise LinkError("the tlog capture is not open")
        return self._sock.getsockname()[1]

    @property
    def url(self) -> str:
        return f"udpout://{self.host}:{self.port}"

    def __enter__(self) -> "TlogCapture":
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((self.host, 0))
        except OSError as exc:
            sock.close()
            raise LinkError(f"tlog capture: cannot open a UDP socket on {self.host}: {exc}") from None
        sock.settimeout(POLL_S)
        self._sock = sock
        self.writer = TlogWriter(self.path)
        self._thread = threading.Thread(target=self._read, name="tlog-capture", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        assert self._sock is not None and self.writer is not None
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65535)
            except TimeoutError:
                continue
            except OSError as exc:      # closed under us: the end
                if not self._stop.is_set():
                    log.error("tlog capture %s: %s", self.path, exc)
                return
            self.datagrams += 1
            self.writer.write_datagram(data, time.time())

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * POLL_S + 1.0)
        if self._sock is not None:
            self._sock.close()
        if self.writer is not None:
            self.writer.close()
            log.info("ground tlog %s: %d packets (%d bytes not MAVLink)", self.path, self.writer.packets,
                     self.writer.skipped_bytes)
