"""MAVLink telemetry logs (`.tlog`), the format QGroundControl, MAVProxy and pymavlink's `mavutil` read.

A tlog is a plain sequence of MAVLink packets, each prefixed by the time it was received: 8 bytes,
big-endian, microseconds since the UNIX epoch. Nothing else (no header, no index). `TlogWriter`
takes datagrams as they arrive on a UDP socket, splits them into packets by their MAVLink 1 / 2
headers (a datagram may carry several) and writes each with its timestamp, unbuffered, so a reader
(or a crash) sees every packet received so far. This module knows MAVLink framing only; no dialect.
"""

from __future__ import annotations

import struct
import threading
from pathlib import Path

MAVLINK1_STX = 0xFE
MAVLINK2_STX = 0xFD
MAVLINK1_OVERHEAD_B = 8          # STX, len, seq, sysid, compid, msgid, CRC (2)
MAVLINK2_OVERHEAD_B = 12         # STX, len, incompat, compat, seq, sysid, compid, msgid (3), CRC (2)
MAVLINK2_SIGNATURE_B = 13
MAVLINK2_SIGNED = 0x01           # incompat_flags bit: a 13-byte signature follows the CRC


def split_frames(datagram: bytes) -> tuple[list[bytes], int]:
    """The MAVLink packets in `datagram`, in order, and the number of bytes that were not one (garbage
    before a start byte, a truncated last packet). Framing only: checksums are the reader's business."""
    frames: list[bytes] = []
    skipped = 0
    i, n = 0, len(datagram)
    while i < n:
        stx = datagram[i]
        if stx not in (MAVLINK1_STX, MAVLINK2_STX) or i + 1 >= n:
            i += 1
            skipped += 1
            continue
        payload = datagram[i + 1]
        if stx == MAVLINK1_STX:
            size = payload + MAVLINK1_OVERHEAD_B
        else:
            if i + 2 >= n:
                skipped += n - i
                break
            size = payload + MAVLINK2_OVERHEAD_B + (MAVLINK2_SIGNATURE_B if datagram[i + 2] & MAVLINK2_SIGNED else 0)
        if i + size > n:
            skipped += n - i
            break
        frames.append(bytes(datagram[i:i + size]))
        i += size
    return frames, skipped


def tlog_record(frame: bytes, t_unix_s: float) -> bytes:
    """One tlog entry: the 8-byte big-endian UNIX-epoch microseconds, then the packet."""
    return struct.pack(">Q", int(round(t_unix_s * 1e6))) + frame


class TlogWriter:
    """Appends packets to a tlog, unbuffered (each write reaches the file at once). Thread-safe; counts
    the packets written and the bytes that were not MAVLink."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb", buffering=0)
        self._lock = threading.Lock()
        self.packets = 0
        self.skipped_bytes = 0

    def write_datagram(self, datagram: bytes, t_unix_s: float) -> None:
        frames, skipped = split_frames(datagram)
        if not frames and not skipped:
            return
        blob = b"".join(tlog_record(f, t_unix_s) for f in frames)
        with self._lock:
            if blob:
                self._fh.write(blob)
            self.packets += len(frames)
            self.skipped_bytes += skipped

    def close(self) -> None:
        with self._lock:
            self._fh.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
