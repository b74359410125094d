"""The MAVLink FTP payload (FILE_TRANSFER_PROTOCOL, https://mavlink.io/en/services/ftp.html), as PX4 reads
and writes it (src/modules/mavlink/mavlink_ftp.h): its layout, the opcodes, the error codes.

The 251-byte payload: seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8,
padding u8, offset u32, data u8[239] (little-endian). A reply carries seq_number + 1, the request's
session, opcode ACK (128) or NAK (129), req_opcode = the request's opcode; a NAK's data[0] is the error
code (size 1; FAIL_ERRNO adds the errno, size 2). A request is refused by raising `Refused` with the
error to answer. No state: the server is `etasmc_sitl.shim.ftp`.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Sequence
from dataclasses import dataclass

PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBBI")     # 12 bytes
MAX_DATA = PAYLOAD_LEN - HEADER.size    # 239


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
