"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, https://mavlink.io/en/services/ftp.html), served as PX4 serves it
(src/modules/mavlink/mavlink_ftp.cpp, `MavlinkFTP`; the packed parameter file mavlink_ftp_param.cpp).

The 251-byte payload: seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8,
padding u8, offset u32, data u8[239] (little-endian). A reply carries seq_number + 1, the request's
session, opcode ACK (128) or NAK (129), req_opcode = the request's opcode; a NAK's data[0] is the error
code (size 1; FAIL_ERRNO adds the errno, size 2).

What the vehicle offers (PX4 SITL's root, with the hardware's /fs/microsd an alias of it):

    /log/YYYY-MM-DD/HH_MM_SS.ulg    the flight logs (`etasmc_sitl.shim.flight_log`), read and write: PX4's
                                    logs directory; files and directories may be created, written, renamed,
                                    truncated and removed there (not the log being written), at most
                                    `MAX_WRITE_BYTES` in all
    /etc/extras/component_general.json   the general component metadata COMPONENT_METADATA points to
    @PARAM/param.pck[?start=&count=&withdefaults=]  every parameter in PX4's packed format (read only,
                                    opened at the moment of OPEN_FILE_RO, as PX4's ParamPckFile)

Opcodes as PX4: TERMINATE_SESSION, RESET_SESSIONS, LIST_DIRECTORY (entries "F<name>\\t<size>", "D<name>",
"S" to skip, NUL-terminated, from the offset-th entry; NAK EOF past the last), OPEN_FILE_RO / _WO,
CREATE_FILE, READ_FILE (NAK EOF at or past the end), BURST_READ_FILE (the data streamed paced by the
link, `BURST_PER_UPDATE` packets per shim update; burst_complete after every `BURST_CHUNK_BYTES`, when
the client asks for the next burst, as PX4 on a full link; NAK EOF at the end), WRITE_FILE, REMOVE_FILE,
CREATE_DIRECTORY, REMOVE_DIRECTORY, RENAME, TRUNCATE_FILE, CALC_FILE_CRC32; anything else NAK
UNKNOWN_COMMAND (so a client falls back at once, e.g. from LIST_DIRECTORY_WITH_TIME). One session, as
PX4 (a second OPEN: NAK NO_SESSIONS_AVAILABLE); a session without activity for `SESSION_IDLE_WALL_S` is
closed. The session's id is the one the OPEN asked with, echoed: PX4 answers 0 whatever was asked and
its clients (QGroundControl, MAVSDK) ask with 0, so for them nothing differs; a client that picks its own
id (ArduPilot's convention: MAVProxy) routes the answers by it and would otherwise never see them. A request sent again because its answer was lost (seq_number + 1 of the last answer) gets that
answer again, for the short answers PX4 keeps (size <= 4). A path that would leave the log directory
(".." or a link out of it) is refused (NAK FAIL), never followed.
"""

from __future__ import annotations

import enum
import errno
import io
import json
import logging
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext

_log = logging.getLogger(__name__)

PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBBI")     # 12 bytes
MAX_DATA = PAYLOAD_LEN - HEADER.size    # 239
BURST_PER_UPDATE = 32
BURST_CHUNK_BYTES = 35_000
SESSION_IDLE_WALL_S = 10.0
MAX_WRITE_BYTES = 64 * 1024 * 1024      # all FTP writes of one vehicle together
GENERAL_METADATA_PATH = "etc/extras/component_general.json"
GENERAL_METADATA = json.dumps({"version": 1, "metadataTypes": []}, separators=(",", ":")).encode()
GENERAL_METADATA_CRC = zlib.crc32(GENERAL_METADATA) & 0xFFFFFFFF
GENERAL_METADATA_URI = "mftp://" + GENERAL_METADATA_PATH
PARAM_PCK = "@PARAM/param.pck"
PCK_MAGIC, PCK_MAGIC_DEFAULTS = 0x671B, 0x671C
PCK_INT32, PCK_FLOAT = 3, 4


class FtpOpcode(enum.IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(enum.IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


class Refused(Exception):
    """An FTP request answered with a NAK: `error` (and, for FAIL_ERRNO, `errno_value`)."""

    def __init__(self, error: FtpError, errno_value: int = 0) -> None:
        super().__init__(error.name)
        self.error = error
        self.errno_value = errno_value


@dataclass(frozen=True, slots=True)
class Request:
    seq: int
    session: int
    opcode: int
    size: int
    offset: int
    data: bytes           # the first `size` bytes of the data field

    @classmethod
    def parse(cls, payload: Sequence[int]) -> "Request":
        raw = bytes(bytearray(int(b) & 0xFF for b in payload[:PAYLOAD_LEN])).ljust(PAYLOAD_LEN, b"\0")
        seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, offset, raw[HEADER.size:HEADER.size + min(size, MAX_DATA)])

    @property
    def path(self) -> str:
        """The data as a path: up to the first NUL (PX4's _data_as_cstring)."""
        return self.data.split(b"\0", 1)[0].decode("utf-8", "replace")


def reply_payload(req: Request, opcode: int, data: bytes = b"", *, offset: int | None = None,
                  burst_complete: bool = False, seq: int | None = None, session: int | None = None) -> list[int]:
    raw = HEADER.pack(((req.seq + 1) if seq is None else seq) & 0xFFFF, req.session if session is None else session,
                      opcode, len(data), req.opcode, int(burst_complete), 0,
                      req.offset if offset is None else offset) + data
    return list(raw.ljust(PAYLOAD_LEN, b"\0"))


def nak_for(request_payload: Sequence[int]) -> list[int] | None:
    """A NAK UNKNOWN_COMMAND answering one request payload, or None when it is itself a reply (ACK/NAK:
    never answered, so that two FTP endpoints cannot ping-pong)."""
    req = Request.parse(request_payload)
    if req.opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        return None
    return reply_payload(req, FtpOpcode.NAK, bytes([FtpError.UNKNOWN_COMMAND]))


# ================================================================== @PARAM/param.pck
def param_pck(entries: Sequence[tuple[str, bool, float, float]], *, with_defaults: bool, total: int,
              block_size: int = MAX_DATA) -> bytes:
    """PX4's packed parameter file (ArduPilot's AP_Filesystem_Param format, as mavlink_ftp_param.h documents
    it): header u16 magic (0x671B, 0x671C with defaults), u16 entries, u16 total; then per parameter (name
    order) u8 type (3 int32, 4 float) | 0x10 when a default follows, u8 common prefix length | (suffix
    length - 1) << 4, the name's suffix, the value (4 bytes) and, with defaults, the default when it
    differs; zero padding keeps a value and its default inside one `block_size` read. `entries`:
    (name, is_int32, value, default)."""
    out = bytearray(struct.pack("<HHH", PCK_MAGIC_DEFAULTS if with_defaults else PCK_MAGIC, len(entries), total))
    prev = ""
    for name, is_int, value, default in entries:
        raw = name.encode("ascii")
        common = 0
        while common < len(raw) and common < len(prev) and raw[common] == ord(prev[common]) and common < 15:
            common += 1
        if common == len(raw):           # the format cannot say an empty suffix
            common -= 1
        suffix = raw[common:]
        pack = (lambda v: struct.pack("<i", int(v))) if is_int else (lambda v: struct.pack("<f", v))
        value_b, default_b = pack(value), pack(default)
        add_default = with_defaults and value_b != default_b
        data = value_b + (default_b if add_default else b"")
        entry = bytes([(PCK_INT32 if is_int else PCK_FLOAT) | (0x10 if add_default else 0),
                       common | ((len(suffix) - 1) << 4)]) + suffix + data
        end_mod = (len(out) + len(entry)) % block_size
        if 0 < end_mod < len(data):
            out += b"\0" * (len(data) - end_mod)
        out += entry
        prev = name
    return bytes(out)


def param_pck_for(shim: ShimContext, query: str) -> bytes:
    """@PARAM/param.pck for this vehicle's parameters now; `query` as PX4 parses it (start, count,
    withdefaults); a bad one is Refused(FAIL)."""
    from etasmc_sitl.plant.params import ParamType

    opts = {"start": 0, "count": 0, "withdefaults": 0}
    for part in filter(None, query.split("&")):
        key, _, value = part.partition("=")
        if key in opts:
            try:
                opts[key] = int(value)
            except ValueError:
                raise Refused(FtpError.FAIL) from None
    table = shim.params
    names = sorted(table.names)
    start, count = opts["start"], opts["count"]
    if not (0 <= start < len(names)) or not (0 <= count < 65535) or opts["withdefaults"] not in (0, 1):
        raise Refused(FtpError.FAIL)
    chosen = names[start:start + count] if count else names[start:]
    entries = [(n, table.spec(n).type is ParamType.INT32, table.get(n), table.spec(n).default) for n in chosen]
    return param_pck(entries, with_defaults=opts["withdefaults"] == 1, total=len(names))


# ================================================================== the server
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

    # ----------------------------------------------------------------- paths
    @staticmethod
    def _split(path: str) -> list[str]:
        p = path.strip().lstrip("/")
        if p.startswith("fs/microsd"):
            p = p[len("fs/microsd"):].lstrip("/")
        parts = [s for s in p.split("/") if s not in ("", ".")]
        if ".." in parts:
            raise Refused(FtpError.FAIL)
        return parts

    def _real(self, shim: ShimContext, parts: list[str]) -> Path:
        """The real path under the log directory that `parts` (starting with "log") names."""
        log = shim.flight_log
        if log is None or not parts or parts[0] != "log":
            raise Refused(FtpError.FILE_NOT_FOUND)
        root = Path(log.directory)
        p = root.joinpath(*parts[1:])
        try:
            resolved, base = p.resolve(), root.resolve()
        except OSError:
            raise Refused(FtpError.FAIL) from None
        if resolved != base and base not in resolved.parents:
            raise Refused(FtpError.FAIL)
        return p

    def _virtual(self, shim: ShimContext, path: str) -> bytes | None:
        if path.startswith(PARAM_PCK) and path[len(PARAM_PCK):len(PARAM_PCK) + 1] in ("", "?"):
            return param_pck_for(shim, path[len(PARAM_PCK) + 1:])
        if "/".join(self._split(path)) == GENERAL_METADATA_PATH:
            return GENERAL_METADATA
        return None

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
            return ack(self._list(shim, req))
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
            p = self._writable(shim, req.path)
            if p.is_dir():
                raise Refused(FtpError.FAIL_ERRNO, errno.EISDIR)
            self._os(p.unlink)
            return ack()
        if op == FtpOpcode.CREATE_DIRECTORY:
            p = self._writable(shim, req.path)
            self._os(p.mkdir)
            return ack()
        if op == FtpOpcode.REMOVE_DIRECTORY:
            p = self._writable(shim, req.path)
            self._os(p.rmdir)
            return ack()
        if op == FtpOpcode.RENAME:
            names = req.data.split(b"\0")
            if len(names) < 2 or not names[1]:
                raise Refused(FtpError.FAIL_ERRNO, errno.EINVAL)
            src = self._writable(shim, names[0].decode("utf-8", "replace"))
            dst = self._writable(shim, names[1].decode("utf-8", "replace"))
            self._os(lambda: src.rename(dst))
            return ack()
        if op == FtpOpcode.TRUNCATE_FILE:
            p = self._writable(shim, req.path)
            if req.offset > MAX_WRITE_BYTES:
                raise Refused(FtpError.FAIL_ERRNO, errno.ENOSPC)
            self._os(lambda: os.truncate(p, req.offset))
            return ack()
        if op == FtpOpcode.CALC_FILE_CRC32:
            data = self._virtual(shim, req.path)
            if data is None:
                p = self._real(shim, self._split(req.path))
                if not p.is_file():
                    raise Refused(FtpError.FILE_NOT_FOUND)
                crc = 0
                with open(p, "rb") as fh:
                    while chunk := fh.read(65536):
                        crc = zlib.crc32(chunk, crc)
            else:
                crc = zlib.crc32(data)
            return ack(struct.pack("<I", crc & 0xFFFFFFFF))
        raise Refused(FtpError.UNKNOWN_COMMAND)

    def _need(self, req: Request, kind: str) -> _Session:
        s = self._session
        if s is None or req.session != s.session_id or s.kind != kind:
            raise Refused(FtpError.INVALID_SESSION)
        return s

    @staticmethod
    def _os(action) -> None:
        try:
            action()
        except FileExistsError:
            raise Refused(FtpError.FILE_EXISTS) from None
        except FileNotFoundError:
            raise Refused(FtpError.FILE_NOT_FOUND) from None
        except OSError as exc:
            raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None

    def _writable(self, shim: ShimContext, path: str) -> Path:
        p = self._real(shim, self._split(path))
        log = shim.flight_log
        current = log.current if log is not None else None
        if p == Path(log.directory) or (current is not None and p.resolve() == Path(current).resolve()):
            raise Refused(FtpError.FILE_PROTECTED)
        return p

    def _list(self, shim: ShimContext, req: Request) -> bytes:
        parts = self._split(req.path)
        if not parts:
            entries = ["Detc"] + (["Dlog"] if shim.flight_log is not None else [])
        elif parts == ["etc"]:
            entries = ["Dextras"]
        elif parts == ["etc", "extras"]:
            entries = [f"Fcomponent_general.json\t{len(GENERAL_METADATA)}"]
        else:
            entries = self._list_real(self._real(shim, parts), empty_if_missing=parts == ["log"])
        if req.offset >= len(entries):
            if req.offset == 0:
                return b""
            raise Refused(FtpError.EOF)
        out = bytearray()
        for e in entries[req.offset:]:
            raw = e.encode("utf-8", "replace")[:MAX_DATA - 2] + b"\0"
            if len(out) + len(raw) > MAX_DATA:
                break
            out += raw
        return bytes(out)

    @staticmethod
    def _list_real(d: Path, *, empty_if_missing: bool) -> list[str]:
        """A real directory's entries, PX4's way (files with their size, links and others skipped)."""
        if empty_if_missing and not d.exists():
            return []                         # no flight logged yet: PX4's log directory, empty
        if not d.is_dir():
            raise Refused(FtpError.FILE_NOT_FOUND)
        entries = []
        try:
            for child in sorted(d.iterdir()):
                if child.is_symlink():
                    entries.append("S")
                elif child.is_dir():
                    entries.append("D" + child.name)
                elif child.is_file():
                    entries.append(f"F{child.name}\t{child.stat().st_size}")
                else:
                    entries.append("S")
        except OSError as exc:
            raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
        return entries

    def _open(self, shim: ShimContext, req: Request) -> int:
        if self._session is not None:
            raise Refused(FtpError.NO_SESSIONS_AVAILABLE)
        path = req.path
        if req.opcode == FtpOpcode.OPEN_FILE_RO:
            data = self._virtual(shim, path)
            if data is not None:
                self._session = _Session(req.session, "read", io.BytesIO(data), len(data), None, shim.wall_s)
                return len(data)
            p = self._real(shim, self._split(path))
            if not p.is_file():
                raise Refused(FtpError.FILE_NOT_FOUND)
            try:
                fh = open(p, "rb")
                size = os.fstat(fh.fileno()).st_size
            except OSError as exc:
                raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
            self._session = _Session(req.session, "read", fh, size, p, shim.wall_s)
            return size
        p = self._writable(shim, path)
        if p.is_dir():
            raise Refused(FtpError.FAIL_ERRNO, errno.EISDIR)
        try:
            fh = open(p, "w+b" if req.opcode == FtpOpcode.CREATE_FILE else ("r+b" if p.exists() else "w+b"))
            size = os.fstat(fh.fileno()).st_size
        except OSError as exc:
            raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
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
