"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, https://mavlink.io/en/services/ftp.html), refused at once.

This vehicle has no file system to offer. Ignoring FTP requests would make a ground station wait for
its own time-out (MAVProxy's parameter download over FTP waits about 12 s, then falls back to the
PARAM protocol); answering each with a NAK makes it fall back at once.

The 251-byte payload: seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8,
padding u8, offset u32, data u8[239] (little-endian). A reply carries seq_number + 1, the request's
session, opcode ACK (128) or NAK (129), req_opcode = the request's opcode; a NAK's data[0] is the error
code (size 1).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.context import ShimContext

PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBBI")     # 12 bytes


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


# Requests that name a file or directory that is not there; everything else is a command we lack.
_NOT_FOUND = {FtpOpcode.OPEN_FILE_RO, FtpOpcode.LIST_DIRECTORY}


def nak_for(request_payload: Sequence[int]) -> list[int] | None:
    """The NAK payload answering one request payload, or None when it is itself a reply (ACK/NAK:
    never answered, so that two FTP endpoints cannot ping-pong)."""
    raw = bytes(bytearray(int(b) & 0xFF for b in request_payload[:PAYLOAD_LEN])).ljust(PAYLOAD_LEN, b"\0")
    seq, session, opcode, _size, _req, _burst, _pad, offset = HEADER.unpack_from(raw)
    if opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        return None
    error = FtpError.FILE_NOT_FOUND if opcode in _NOT_FOUND else FtpError.UNKNOWN_COMMAND
    reply = HEADER.pack((seq + 1) & 0xFFFF, session, FtpOpcode.NAK, 1, opcode, 0, 0, offset) + bytes([error])
    return list(reply.ljust(PAYLOAD_LEN, b"\0"))


def on_file_transfer_protocol(shim: ShimContext, msg: Any) -> None:
    """Every FTP request addressed to us gets a NAK at once; replies are nobody's request here."""
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    reply = nak_for(msg.payload)
    if reply is None:
        shim.counters.rx_ignored += 1
        return
    shim.queue(mavlink.MAVLink_file_transfer_protocol_message(msg.target_network, msg.get_srcSystem(),
                                                              msg.get_srcComponent(), reply))
