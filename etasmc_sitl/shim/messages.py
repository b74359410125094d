"""Messages PX4 sends that pymavlink's common dialect (2.4.50) does not define.

PROTOCOL_VERSION (id 300) lives in MAVLink's minimal/standard definitions, which this pymavlink does
not generate. Its wire format: version u16, min_version u16, max_version u16, spec_version_hash u8[8],
library_version_hash u8[8]; CRC_EXTRA 217 (computed from those fields as mavgen does). The class is
not registered in pymavlink's `mavlink_map` (no global side effect): a pymavlink reader sees it as
unknown unless it registers it itself (tests do, with monkeypatch).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300
# PX4 answers MAV_CMD_REQUEST_PROTOCOL_VERSION with MAVLink 2.0 (200), supporting 1.0 to 2.0
PROTOCOL_VERSION = 200
PROTOCOL_MIN_VERSION = 100
PROTOCOL_MAX_VERSION = 200


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """Version and capability of protocol version (MAVLink 2 only)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: Sequence[int], library_version_hash: Sequence[int]) -> None:
        mavlink.MAVLink_message.__init__(self, MAVLINK_MSG_ID_PROTOCOL_VERSION, "PROTOCOL_VERSION")
        self._fieldnames = MAVLink_protocol_version_message.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash,
            *self.library_version_hash), force_mavlink1=force_mavlink1)


def protocol_version_message() -> MAVLink_protocol_version_message:
    """What PX4 reports: MAVLink 2.0, accepting 1.0 to 2.0 (hashes unknown: zeros)."""
    return MAVLink_protocol_version_message(PROTOCOL_VERSION, PROTOCOL_MIN_VERSION, PROTOCOL_MAX_VERSION,
                                            [0] * 8, [0] * 8)
