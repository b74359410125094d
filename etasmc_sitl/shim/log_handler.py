"""MAVLink's log protocol (https://mavlink.io/en/services/log_download.html), served as PX4 serves it
(src/modules/mavlink/mavlink_log_handler.cpp) from the vehicle's `FlightLogger`:

* LOG_REQUEST_LIST (start, end) takes a snapshot of the log directory (every .ulg file, oldest first,
  ids 0..n-1, the file being written while armed included with its size at that moment, as PX4's stat
  does) and answers one LOG_ENTRY per id in start..end (clamped to the logs there are): id, num_logs,
  last_log_num (the last id of the answer), time_utc (the log's start, UTC seconds on the vehicle clock),
  size. With no logs at all: one LOG_ENTRY with id 0, num_logs 0 (MAVLink's rule; PX4 does the same).
* LOG_REQUEST_DATA (id, ofs, count) sends LOG_DATA packets of 90 bytes (ofs, count, data) from `ofs`
  for `count` bytes or up to the size listed, the last one shorter; one packet with count 0 when nothing is
  left in the range (`ofs` at or past the end, as PX4). Without a listing first, or for an id not listed, nothing is sent (PX4's behaviour). A new
  request replaces the one being sent (a ground station re-requesting what it missed).
* LOG_REQUEST_END drops the listing and stops sending; LOG_ERASE deletes every log but the one being
  written (PX4 deletes all; an open file cannot be) and drops the listing.

As PX4's handler, the data go out paced by the link, not in one burst: at most `DATA_PER_UPDATE`
LOG_DATA messages per shim update (the simulator's 10 ms tick of vehicle time), so a ground station's
socket buffer never overflows. A vehicle without a logger answers as one with no logs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.flight_log import LogFile

DATA_LEN = 90                     # LOG_DATA.data
DATA_PER_UPDATE = 64              # LOG_DATA messages per shim update (6.4 kB per tick)
ENTRIES_PER_UPDATE = 64


@dataclass(slots=True)
class _Transfer:
    log_id: int
    log: LogFile
    ofs: int
    remaining: int


class LogServer:
    """One vehicle's side of the log protocol: the listing snapshot and the transfer in progress."""

    def __init__(self) -> None:
        self.listing: list[LogFile] | None = None
        self._entries: list[int] = []          # ids still to be sent as LOG_ENTRY (-1: the 'no logs' one)
        self._last = 0                         # last_log_num of the answer being sent
        self._transfer: _Transfer | None = None
        self._fh: Any = None
        self._fh_path: Any = None
        self.data_sent = 0

    def request_list(self, shim: ShimContext, start: int, end: int) -> None:
        flight_log = shim.flight_log
        self.listing = flight_log.logs() if flight_log is not None else []
        n = len(self.listing)
        if n == 0:
            self._entries = [-1]
        else:
            first, last = min(start, n - 1), min(end, n - 1)
            self._entries = list(range(first, last + 1)) if first <= last else []
        self._last = self._entries[-1] if self._entries else 0
        self._transfer = None

    def request_data(self, log_id: int, ofs: int, count: int) -> None:
        if self.listing is None or not (0 <= log_id < len(self.listing)):
            return
        self._entries = []
        log = self.listing[log_id]
        remaining = max(0, min(count, log.size_bytes - ofs))
        self._transfer = _Transfer(log_id, log, ofs, remaining)

    def end(self) -> None:
        self.listing = None
        self._entries = []
        self._transfer = None
        self._close_file()

    def erase(self, shim: ShimContext) -> None:
        self.end()
        if shim.flight_log is not None:
            shim.flight_log.erase()

    def pump(self, shim: ShimContext) -> None:
        """Send what is due this update: LOG_ENTRY answers, then LOG_DATA, each at most so many."""
        if self._entries:
            batch, self._entries = self._entries[:ENTRIES_PER_UPDATE], self._entries[ENTRIES_PER_UPDATE:]
            for log_id in batch:
                shim.queue(self._entry(log_id))
        t = self._transfer
        if t is None:
            return
        for _ in range(DATA_PER_UPDATE):
            n = min(DATA_LEN, t.remaining)
            chunk = self._read(t.log, t.ofs, n) if n else b""
            shim.queue(mavlink.MAVLink_log_data_message(t.log_id, t.ofs, len(chunk), chunk.ljust(DATA_LEN, b"\0")))
            self.data_sent += 1
            t.ofs += len(chunk)
            t.remaining -= len(chunk)
            if len(chunk) < DATA_LEN or t.remaining == 0:
                self._transfer = None
                return

    def _entry(self, log_id: int) -> Any:
        if log_id < 0 or not self.listing:
            return mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0)
        log = self.listing[log_id]
        return mavlink.MAVLink_log_entry_message(log_id, len(self.listing), self._last,
                                                 log.time_utc_s & 0xFFFFFFFF, log.size_bytes)

    def _read(self, log: LogFile, ofs: int, n: int) -> bytes:
        if self._fh_path != log.path:
            self._close_file()
            try:
                self._fh = open(log.path, "rb")
            except OSError:            # erased or gone: PX4 sends nothing more either
                return b""
            self._fh_path = log.path
        self._fh.seek(ofs)
        return self._fh.read(n)

    def _close_file(self) -> None:
        if self._fh is not None:
            self._fh.close()
        self._fh = self._fh_path = None


def on_log_request_list(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        shim.log_server.request_list(shim, msg.start, msg.end)


def on_log_request_data(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        shim.log_server.request_data(msg.id, msg.ofs, msg.count)


def on_log_request_end(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        shim.log_server.end()


def on_log_erase(shim: ShimContext, msg: Any) -> None:
    if shim.addressed_to_me(msg.target_system, msg.target_component):
        shim.log_server.erase(shim)


LOG_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_LOG_REQUEST_LIST: on_log_request_list,
    mavlink.MAVLINK_MSG_ID_LOG_REQUEST_DATA: on_log_request_data,
    mavlink.MAVLINK_MSG_ID_LOG_REQUEST_END: on_log_request_end,
    mavlink.MAVLINK_MSG_ID_LOG_ERASE: on_log_erase,
}
