"""Byte-level test bench for the shim: a GCS that encodes real MAVLink 2 frames, feeds them to a
`Px4Shim` driving a `KinematicVehicle`, steps vehicle time in ticks and decodes what comes out."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from etasmc_sitl.shim.ftp import HEADER as FTP_HEADER
from etasmc_sitl.shim.ftp import PAYLOAD_LEN as FTP_PAYLOAD_LEN

from etasmc_sitl.plant.interface import Setpoint
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim import FlightMode, GeoReference, Px4Shim

NAN = math.nan
TICK_S = 0.01
VEL_MASK = 0x09C7       # MAVSDK's velocity + yaw
POS_MASK = 0x09F8       # position + yaw


class RecordingVehicle(KinematicVehicle):
    """The kinematic vehicle, remembering every setpoint it was given."""

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.setpoints: list[Setpoint] = []

    def set_setpoint(self, setpoint: Setpoint) -> None:
        self.setpoints.append(setpoint)
        super().set_setpoint(setpoint)


class Bench:
    def __init__(self, *, sysid: int = 1, spawn_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 world_offset_ned_m=(0.0, 0.0, 0.0), reference: GeoReference = GeoReference(),
                 params: dict[str, float] | None = None, log_dir=None) -> None:
        self.vehicle = RecordingVehicle(spawn_ned_m=spawn_ned_m, yaw_rad=yaw_rad)
        self.shim = Px4Shim(self.vehicle, sysid=sysid, reference=reference, world_offset_ned_m=world_offset_ned_m,
                            params=params, log_dir=log_dir)
        self.gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self._rx = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self._rx.robust_parsing = True
        self.wall_s = 0.0
        self.inbox: list[Any] = []          # decoded messages from the vehicle, oldest first
        self.sysid = sysid

    # ---------------------------------------------------------------- input
    def send(self, msg: Any) -> list[Any]:
        """Feed one frame; returns (and keeps in `inbox`) the messages the shim answered with."""
        self.shim.receive(msg.pack(self.gcs), self.wall_s)
        return self._collect()

    def send_bytes(self, data: bytes) -> list[Any]:
        self.shim.receive(data, self.wall_s)
        return self._collect()

    def frame(self, msg: Any, *, mavlink1: bool = False) -> bytes:
        """One message packed by the GCS, as MAVLink 2 or (where its id allows) MAVLink 1."""
        return msg.pack(self.gcs, force_mavlink1=mavlink1)

    def command(self, command: int, *params: float) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        out = self.send(self.gcs.command_long_encode(self.sysid, 1, command, 0, *p))
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1, f"expected one COMMAND_ACK, got {acks}"
        assert acks[0].command == command
        return acks[0]

    def set_mode(self, mode: FlightMode) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            mode.main, mode.sub).result

    def velocity(self, vn: float, ve: float, vd: float, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                 yaw: float = 0.0) -> list[Any]:
        return self.send(self.gcs.set_position_target_local_ned_encode(
            0, self.sysid, 1, frame, VEL_MASK, 0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, 0))

    def position(self, n: float, e: float, d: float, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                 mask: int = POS_MASK, yaw: float = 0.0) -> list[Any]:
        return self.send(self.gcs.set_position_target_local_ned_encode(
            0, self.sysid, 1, frame, mask, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0))

    def set_param(self, name: str, wire_value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32) -> list[Any]:
        return self.send(self.gcs.param_set_encode(self.sysid, 1, name.encode(), wire_value, ptype))

    # ---------------------------------------------------------------- time
    def run(self, vehicle_s: float, *, wall_per_tick_s: float = TICK_S, every_tick=None) -> list[Any]:
        """Advance `vehicle_s` of vehicle time in ticks; returns the messages sent meanwhile."""
        out: list[Any] = []
        for _ in range(int(round(vehicle_s / TICK_S))):
            if every_tick is not None:
                every_tick()
            self.wall_s += wall_per_tick_s
            self.shim.step(TICK_S, self.wall_s)
            out += self._collect()
        return out

    def run_until(self, predicate, max_vehicle_s: float, what: str) -> Any:
        for _ in range(int(round(max_vehicle_s / TICK_S))):
            self.wall_s += TICK_S
            self.shim.step(TICK_S, self.wall_s)
            for m in self._collect():
                if predicate(m):
                    return m
        raise AssertionError(f"no {what} within {max_vehicle_s} s of vehicle time")

    def _collect(self) -> list[Any]:
        out = []
        for data, _hb in self.shim.drain():
            out += [m for m in (self._rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.inbox += out
        return out

    # ---------------------------------------------------------------- composite
    def arm_and_hover(self, alt_m: float = 0.5) -> None:
        self.set_param("MIS_TAKEOFF_ALT", alt_m)
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == 0
        self.run_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == FlightMode.AUTO_LOITER.custom_mode,
                       10.0, "Hold after takeoff")
        self.run(1.0)


def of_type(msgs: list[Any], name: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == name]


def raw_frame_v2(msg_id: int, payload: bytes, crc_extra: int, *, seq: int = 0, sysid: int = 245,
                 compid: int = 190) -> bytes:
    """A MAVLink 2 frame built by hand (any id, any payload), with a valid checksum for `crc_extra`."""
    header = bytes([len(payload), 0, 0, seq & 0xFF, sysid, compid]) + msg_id.to_bytes(3, "little")
    crc = x25crc(header + payload)
    crc.accumulate(bytes([crc_extra]))
    return b"\xfd" + header + payload + crc.crc.to_bytes(2, "little")


def reassemble_statustexts(msgs: list[Any]) -> list[str]:
    """STATUSTEXT texts as a MAVLink 2 receiver rebuilds them: id 0 is a whole text; chunks of one
    non-zero id join in chunk_seq order, ended by a chunk shorter than 50 characters."""
    texts: list[str] = []
    pending: dict[int, dict[int, str]] = {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            texts.append(m.text)
            continue
        chunks = pending.setdefault(m.id, {})
        chunks[m.chunk_seq] = m.text
        if len(m.text) < 50:
            assert sorted(chunks) == list(range(len(chunks))), f"chunks of text {m.id} missing: {sorted(chunks)}"
            texts.append("".join(chunks[i] for i in range(len(chunks))))
            del pending[m.id]
    assert not pending, f"unterminated chunked texts: {pending}"
    return texts


def parse_ftp_reply(payload: list[int]) -> tuple[int, int, int, int, int, bytes]:
    """(seq_number, session, opcode, size, req_opcode, data[:size]) of one MAVLink FTP payload."""
    raw = bytes(bytearray(int(b) & 0xFF for b in payload[:FTP_PAYLOAD_LEN])).ljust(FTP_PAYLOAD_LEN, b"\0")
    seq, session, opcode, size, req_opcode, _burst, _pad, _offset = FTP_HEADER.unpack_from(raw)
    return seq, session, opcode, size, req_opcode, raw[FTP_HEADER.size:FTP_HEADER.size + min(size, FTP_PAYLOAD_LEN - FTP_HEADER.size)]
