"""MAVLink telemetry logs (.tlog) as MAVProxy and QGroundControl write them: every MAVLink packet
prefixed by its 8-byte big-endian timestamp, microseconds since the UNIX epoch, nothing else (no
header), so `pymavlink.mavutil.mavlink_connection("x.tlog")`, MAVExplorer and QGroundControl's log
replay read it.

One packet per record: a datagram carrying several MAVLink frames is split at the frames (a reader
takes the 8 bytes after each frame as the next timestamp). `split_frames` finds them by their own
length fields (MAVLink 1 0xFE, MAVLink 2 0xFD with the signature when its flag is set); bytes that are
no frame start, or a frame cut short, are skipped (they reached the vehicle as garbage and are counted
there, not logged). A frame with a bad CRC is logged as it came: the reader's parser rejects it as
the vehicle's did. Each record is written and flushed at once: an interrupted run leaves a readable file.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterable
from pathlib import Path

STX_V1, STX_V2 = 0xFE, 0xFD
SIGNED = 0x01                     # MAVLink 2 incompat_flags: a 13-byte signature follows the CRC
_STAMP = struct.Struct(">Q")


def split_frames(datagram: bytes) -> list[bytes]:
    """The whole MAVLink 1 / 2 frames in a datagram, in order."""
    out: list[bytes] = []
    i, n = 0, len(datagram)
    while i < n:
        stx = datagram[i]
        if stx == STX_V2 and i + 3 <= n:
            size = 12 + datagram[i + 1] + (13 if datagram[i + 2] & SIGNED else 0)
        elif stx == STX_V1 and i + 2 <= n:
            size = 8 + datagram[i + 1]
        else:
            i += 1
            continue
        if i + size > n:
            break
        out.append(datagram[i:i + size])
        i += size
    return out


class TlogWriter:
    """One .tlog file, opened (truncated) in the constructor's caller's `with`; `utc_s` gives the time
    stamped on each record (default: the wall clock, as a ground station stamps what it hears)."""

    def __init__(self, path: str | os.PathLike[str], utc_s: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self._utc_s = utc_s
        self._fh = open(self.path, "wb")
        self.records = 0

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write_frames(self, frames: Iterable[bytes]) -> None:
        """Every frame with one timestamp (now), then flushed."""
        stamp = _STAMP.pack(int(self._utc_s() * 1e6))
        buf = bytearray()
        for frame in frames:
            buf += stamp
            buf += frame
            self.records += 1
        if buf:
            self._fh.write(buf)
            self._fh.flush()

    def write_datagram(self, datagram: bytes) -> None:
        self.write_frames(split_frames(datagram))

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
