"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, https://mavlink.io/en/services/ftp.html), served as PX4 serves it
(src/modules/mavlink/mavlink_ftp.cpp, `MavlinkFTP`): the session and the opcodes.

The payload's layout, opcodes and error codes are `etasmc_sitl.shim.ftp_payload`'s; what the vehicle
offers (the log directory, the component metadata, @PARAM/param.pck) is `etasmc_sitl.shim.ftp_files`'s.

Opcodes as PX4: TERMINATE_SESSION, RESET_SESSIONS, LIST_DIRECTORY, OPEN_FILE_RO / _WO, CREATE_FILE,
READ_FILE (NAK EOF at or past the end), BURST_READ_FILE (the data streamed paced by the link,
`BURST_PER_UPDATE` packets per shim update; burst_complete after every `BURST_CHUNK_BYTES`, when the
client asks for the next burst, as PX4 on a full link; NAK EOF at the end), WRITE_FILE, REMOVE_FILE,
CREATE_DIRECTORY, REMOVE_DIRECTORY, RENAME, TRUNCATE_FILE, CALC_FILE_CRC32; anything else NAK
UNKNOWN_COMMAND (so a client falls back at once, e.g. from LIST_DIRECTORY_WITH_TIME). The writes of one
vehicle together are at most `MAX_WRITE_BYTES`. One session, as PX4 (a second OPEN: NAK
NO_SESSIONS_AVAILABLE); a session without activity for `SESSION_IDLE_WALL_S` is closed. The session's id
is the one the OPEN asked with, echoed: PX4 answers 0 whatever was asked and its clients (QGroundControl,
MAVSDK) ask with 0, so for them nothing differs; a client that picks its own id (ArduPilot's convention:
MAVProxy) routes the answers by it and would otherwise never see them. A request sent again because its
answer was lost (seq_number + 1 of the last answer) gets that answer again, for the short answers PX4
keeps (size <= 4).
"""

from __future__ import annotations

import errno
import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim import ftp_files
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.ftp_files import GENERAL_METADATA, GENERAL_METADATA_CRC, GENERAL_METADATA_URI
from etasmc_sitl.shim.ftp_payload import (HEADER, MAX_DATA, PAYLOAD_LEN, FtpError, FtpOpcode, Refused, Request,
                                          reply_payload)

# the names other modules take from here (defined in the FTP payload and files modules)
__all__ = ["GENERAL_METADATA", "GENERAL_METADATA_CRC", "GENERAL_METADATA_URI", "HEADER", "MAX_DATA", "PAYLOAD_LEN",
           "FtpError", "FtpOpcode", "FtpServer", "Request", "on_file_transfer_protocol"]

_log = logging.getLogger(__name__)

BURST_PER_UPDATE = 32
BURST_CHUNK_BYTES = 35_000
SESSION_IDLE_WALL_S = 10.0
MAX_WRITE_BYTES = 64 * 1024 * 1024      # all FTP writes of one vehicle together


@dataclass(slots=True)
class _Session:
    session_id: int             # the id the OPEN asked with (PX4's clients: 0), answered and then required
    kind: str                   # "read" | "write"
    fh: Any                     # an open file, or a BytesIO of a virtual file
    size: int
    path: Path | None           # the real file, None for a virtual one
    last_wall_s: float


@dataclass(slots=True)
class _Burst:
    request: Request
    target: tuple[int, int, int]        # network, system, component
    offset: int
    seq: int
    sent_in_chunk: int = 0


class FtpServer:
    """One vehicle's MAVLink FTP: its one session, the burst being streamed, the last short answer."""

    def __init__(self) -> None:
        self._session: _Session | None = None
        self._burst: _Burst | None = None
        self._last_reply: tuple[int, list[int]] | None = None     # (its seq_number, payload)
        self.written_bytes = 0

    # ----------------------------------------------------------------- requests
    def handle(self, shim: ShimContext, req: Request, target: tuple[int, int, int]) -> list[int]:
        """The answer's payload to one request (the burst's data follow in `pump`)."""
        last = self._last_reply
        if last is not None and (req.seq + 1) & 0xFFFF == last[0]:
            return last[1]                                   # our answer was lost: the same again
        self._last_reply = None
        try:
            if req.size > MAX_DATA:
                raise Refused(FtpError.INVALID_DATA_SIZE)
            payload = self._work(shim, req, target)
        except Refused as nak:
            data = bytes([nak.error]) + (bytes([nak.errno_value & 0xFF]) if nak.error is FtpError.FAIL_ERRNO else b"")
            payload = reply_payload(req, FtpOpcode.NAK, data)
            if nak.error not in (FtpError.EOF, FtpError.FILE_NOT_FOUND, FtpError.UNKNOWN_COMMAND):
                shim.refuse(BadInput.FTP, f"FTP opcode {req.opcode} {req.path[:60]!r}: {nak.error.name}")
        if payload and payload[4] <= 4:              # PX4 keeps the short answers only
            self._last_reply = ((req.seq + 1) & 0xFFFF, payload)
        return payload

    def _work(self, shim: ShimContext, req: Request, target: tuple[int, int, int]) -> list[int]:
        op = req.opcode
        ack = lambda data=b"": reply_payload(req, FtpOpcode.ACK, data)    # noqa: E731
        if op == FtpOpcode.NONE:
            return ack()
        if op == FtpOpcode.TERMINATE_SESSION:
            if self._session is None or req.session != self._session.session_id:
                raise Refused(FtpError.INVALID_SESSION)
            self.close()
            return ack()
        if op == FtpOpcode.RESET_SESSIONS:
            self.close()
            return ack()
        if op == FtpOpcode.LIST_DIRECTORY:
            return ack(ftp_files.list_directory(shim, req.path, req.offset))
        if op in (FtpOpcode.OPEN_FILE_RO, FtpOpcode.OPEN_FILE_WO, FtpOpcode.CREATE_FILE):
            size = self._open(shim, req)
            return ack(struct.pack("<I", size))
        if op == FtpOpcode.READ_FILE:
            s = self._need(req, "read")
            if req.offset >= s.size:
                raise Refused(FtpError.EOF)
            s.fh.seek(req.offset)
            return ack(s.fh.read(MAX_DATA))
        if op == FtpOpcode.BURST_READ_FILE:
            s = self._need(req, "read")
            if req.offset >= s.size:
                raise Refused(FtpError.EOF)
            self._burst = _Burst(req, target, req.offset, (req.seq + 1) & 0xFFFF)
            return []
        if op == FtpOpcode.WRITE_FILE:
            s = self._need(req, "write")
            if req.offset + req.size > MAX_WRITE_BYTES or self.written_bytes + req.size > MAX_WRITE_BYTES:
                raise Refused(FtpError.FAIL_ERRNO, errno.ENOSPC)
            s.fh.seek(req.offset)
            s.fh.write(req.data)
            s.fh.flush()
            self.written_bytes += req.size
            return ack(struct.pack("<I", req.size))
        if op == FtpOpcode.REMOVE_FILE:
            p = ftp_files.writable(shim, req.path)
            if p.is_dir():
                raise Refused(FtpError.FAIL_ERRNO, errno.EISDIR)
            ftp_files.os_call(p.unlink)
            return ack()
        if op == FtpOpcode.CREATE_DIRECTORY:
            p = ftp_files.writable(shim, req.path)
            ftp_files.os_call(p.mkdir)
            return ack()
        if op == FtpOpcode.REMOVE_DIRECTORY:
            p = ftp_files.writable(shim, req.path)
            ftp_files.os_call(p.rmdir)
            return ack()
        if op == FtpOpcode.RENAME:
            names = req.data.split(b"\0")
            if len(names) < 2 or not names[1]:
                raise Refused(FtpError.FAIL_ERRNO, errno.EINVAL)
            src = ftp_files.writable(shim, names[0].decode("utf-8", "replace"))
            dst = ftp_files.writable(shim, names[1].decode("utf-8", "replace"))
            ftp_files.os_call(lambda: src.rename(dst))
            return ack()
        if op == FtpOpcode.TRUNCATE_FILE:
            p = ftp_files.writable(shim, req.path)
            if req.offset > MAX_WRITE_BYTES:
                raise Refused(FtpError.FAIL_ERRNO, errno.ENOSPC)
            ftp_files.os_call(lambda: os.truncate(p, req.offset))
            return ack()
        if op == FtpOpcode.CALC_FILE_CRC32:
            return ack(struct.pack("<I", ftp_files.crc32(shim, req.path)))
        raise Refused(FtpError.UNKNOWN_COMMAND)

    def _need(self, req: Request, kind: str) -> _Session:
        s = self._session
        if s is None or req.session != s.session_id or s.kind != kind:
            raise Refused(FtpError.INVALID_SESSION)
        return s

    def _open(self, shim: ShimContext, req: Request) -> int:
        if self._session is not None:
            raise Refused(FtpError.NO_SESSIONS_AVAILABLE)
        if req.opcode == FtpOpcode.OPEN_FILE_RO:
            fh, size, p = ftp_files.open_read(shim, req.path)
            self._session = _Session(req.session, "read", fh, size, p, shim.wall_s)
            return size
        fh, size, p = ftp_files.open_write(shim, req.path, create=req.opcode == FtpOpcode.CREATE_FILE)
        self._session = _Session(req.session, "write", fh, size, p, shim.wall_s)
        return size

    # ----------------------------------------------------------------- each update
    def pump(self, shim: ShimContext) -> None:
        """Stream the burst in progress; close an idle session."""
        s = self._session
        if s is None:
            self._burst = None
            return
        b = self._burst
        if b is None:
            if shim.wall_s - s.last_wall_s > SESSION_IDLE_WALL_S:
                _log.info("sysid %d: FTP session closed without activity", shim.sysid)
                self.close()
            return
        s.last_wall_s = shim.wall_s
        network, system, component = b.target
        for _ in range(BURST_PER_UPDATE):
            if b.offset >= s.size:
                payload = reply_payload(b.request, FtpOpcode.NAK, bytes([FtpError.EOF]), offset=b.offset, seq=b.seq)
                self._burst = None
            else:
                s.fh.seek(b.offset)
                data = s.fh.read(MAX_DATA)
                b.sent_in_chunk += len(data)
                complete = b.sent_in_chunk >= BURST_CHUNK_BYTES
                payload = reply_payload(b.request, FtpOpcode.ACK, data, offset=b.offset, burst_complete=complete,
                                        seq=b.seq)
                b.offset += len(data)
                if complete or not data:
                    self._burst = None
            b.seq = (b.seq + 1) & 0xFFFF
            shim.queue(mavlink.MAVLink_file_transfer_protocol_message(network, system, component, payload))
            if self._burst is None:
                return

    def close(self) -> None:
        if self._session is not None:
            try:
                self._session.fh.close()
            except OSError:
                pass
        self._session = None
        self._burst = None


def on_file_transfer_protocol(shim: ShimContext, msg: Any) -> None:
    """Every FTP request addressed to us (or broadcast) gets one answer at once; replies are nobody's
    request here."""
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    req = Request.parse(msg.payload)
    if req.opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        shim.counters.rx_ignored += 1
        return
    target = (msg.target_network, msg.get_srcSystem(), msg.get_srcComponent())
    payload = shim.ftp.handle(shim, req, target)
    if payload:
        shim.queue(mavlink.MAVLink_file_transfer_protocol_message(*target, payload))
