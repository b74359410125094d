"""Messages PX4 sends that pymavlink's common dialect (2.4.50) does not define.

CURRENT_MODE (436) and AVAILABLE_MODES (435) are the development dialect's (`pymavlink.dialects.v20.development`,
whose classes pack with any MAVLink object); COMPONENT_METADATA (397) and the deprecated COMPONENT_INFORMATION
(395), which no dialect of this pymavlink has, are defined here as PROTOCOL_VERSION is, with the CRC_EXTRA
mavgen computes (`crc_extra`, checked against PROTOCOL_VERSION's 217 and CURRENT_MODE's 193 in the tests).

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
from pymavlink.dialects.v20 import development as mavlink_dev
from pymavlink.generator.mavcrc import x25crc

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300
MAVLINK_MSG_ID_COMPONENT_INFORMATION = 395
MAVLINK_MSG_ID_COMPONENT_METADATA = 397
MAVLINK_MSG_ID_AVAILABLE_MODES = mavlink_dev.MAVLINK_MSG_ID_AVAILABLE_MODES        # 435
MAVLINK_MSG_ID_CURRENT_MODE = mavlink_dev.MAVLINK_MSG_ID_CURRENT_MODE              # 436
available_modes_message = mavlink_dev.MAVLink_available_modes_message
current_mode_message = mavlink_dev.MAVLink_current_mode_message
URI_LEN = 100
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


def crc_extra(name: str, fields: Sequence[tuple[str, str, int]]) -> int:
    """mavgen's CRC_EXTRA of a message: its name, then each field's type, name and array length in wire order
    (largest type first, extensions excluded)."""
    crc = x25crc((name + " ").encode())
    for ftype, fname, array_len in fields:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if array_len:
            crc.accumulate([array_len])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _uri(text: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) > URI_LEN:
        raise ValueError(f"uri {text!r} is longer than {URI_LEN} bytes")
    return raw.ljust(URI_LEN, b"\0")


class MAVLink_component_metadata_message(mavlink.MAVLink_message):
    """COMPONENT_METADATA: where the component's general metadata file is (an mftp:// URI) and its CRC32."""

    id = MAVLINK_MSG_ID_COMPONENT_METADATA
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    ordered_fieldnames = ["time_boot_ms", "file_crc", "uri"]
    fieldtypes = ["uint32_t", "uint32_t", "char"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIc")
    orders = [0, 1, 2]
    lengths = [1, 1, 1]
    array_lengths = [0, 0, URI_LEN]
    crc_extra = crc_extra("COMPONENT_METADATA", [("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0),
                                                 ("char", "uri", URI_LEN)])
    unpacker = struct.Struct("<II100s")
    instance_field = None
    instance_offset = -1

    def __init__(self, time_boot_ms: int, file_crc: int, uri: str) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.time_boot_ms = time_boot_ms
        self.file_crc = file_crc
        self.uri = uri

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.time_boot_ms, self.file_crc, _uri(self.uri)),
                          force_mavlink1=force_mavlink1)


class MAVLink_component_information_message(mavlink.MAVLink_message):
    """COMPONENT_INFORMATION (deprecated for COMPONENT_METADATA; older ground stations still ask for it)."""

    id = MAVLINK_MSG_ID_COMPONENT_INFORMATION
    msgname = "COMPONENT_INFORMATION"
    fieldnames = ["time_boot_ms", "general_metadata_file_crc", "general_metadata_uri",
                  "peripherals_metadata_file_crc", "peripherals_metadata_uri"]
    ordered_fieldnames = ["time_boot_ms", "general_metadata_file_crc", "peripherals_metadata_file_crc",
                          "general_metadata_uri", "peripherals_metadata_uri"]
    fieldtypes = ["uint32_t", "uint32_t", "char", "uint32_t", "char"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIIcc")
    orders = [0, 1, 3, 2, 4]
    lengths = [1, 1, 1, 1, 1]
    array_lengths = [0, 0, 0, URI_LEN, URI_LEN]
    crc_extra = crc_extra("COMPONENT_INFORMATION", [
        ("uint32_t", "time_boot_ms", 0), ("uint32_t", "general_metadata_file_crc", 0),
        ("uint32_t", "peripherals_metadata_file_crc", 0), ("char", "general_metadata_uri", URI_LEN),
        ("char", "peripherals_metadata_uri", URI_LEN)])
    unpacker = struct.Struct("<III100s100s")
    instance_field = None
    instance_offset = -1

    def __init__(self, time_boot_ms: int, general_metadata_file_crc: int, general_metadata_uri: str,
                 peripherals_metadata_file_crc: int = 0, peripherals_metadata_uri: str = "") -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.time_boot_ms = time_boot_ms
        self.general_metadata_file_crc = general_metadata_file_crc
        self.general_metadata_uri = general_metadata_uri
        self.peripherals_metadata_file_crc = peripherals_metadata_file_crc
        self.peripherals_metadata_uri = peripherals_metadata_uri

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.time_boot_ms, self.general_metadata_file_crc, self.peripherals_metadata_file_crc,
            _uri(self.general_metadata_uri), _uri(self.peripherals_metadata_uri)), force_mavlink1=force_mavlink1)
