"""MAVLink FTP as PX4 serves it (shim/ftp.py), byte by byte: the log directory, @PARAM/param.pck (decoded
by MAVProxy's own decoder), sessions, bursts, writes, and paths that would leave the log directory."""

from __future__ import annotations

import struct
import zlib

import pytest
from MAVProxy.modules.lib.param_ftp import ftp_param_decode
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import Bench, of_type
from shim_bench import parse_ftp_reply as parse

from etasmc_sitl.shim.ftp import BURST_CHUNK_BYTES, GENERAL_METADATA, MAX_DATA, FtpError, FtpOpcode


class Client:
    """A ground station's FTP side on a bench: one request at a time, sequence numbers as MAVSDK keeps them."""

    def __init__(self, b: Bench) -> None:
        self.b, self.seq = b, 100

    def __call__(self, opcode: int, data: bytes = b"", *, offset: int = 0, session: int = 0, size: int | None = None):
        self.seq = (self.seq + 1) & 0xFFFF
        header = struct.pack("<HBBBBBBI", self.seq, session, opcode, len(data) if size is None else size, 0, 0, 0, offset)
        out = of_type(self.b.send(self.b.gcs.file_transfer_protocol_encode(
            0, 1, 1, list((header + data).ljust(251, b"\0")))), "FILE_TRANSFER_PROTOCOL")
        return [parse(m.payload) for m in out]

    def one(self, *args, **kw):
        (reply,) = self(*args, **kw)
        assert reply[0] == (self.seq + 1) & 0xFFFF and reply[4] == args[0]
        return reply

    def read_all(self, path: str) -> bytes:
        seq, session, op, size, req, data = self.one(FtpOpcode.OPEN_FILE_RO, path.encode())
        assert op == FtpOpcode.ACK, (path, data)
        total = struct.unpack("<I", data)[0]
        out = b""
        while True:
            _s, _ss, op, size, _r, data = self.one(FtpOpcode.READ_FILE, offset=len(out), session=session, size=MAX_DATA)
            if op == FtpOpcode.NAK:
                assert data == bytes([FtpError.EOF])
                break
            out += data
        assert self.one(FtpOpcode.TERMINATE_SESSION, session=session)[2] == FtpOpcode.ACK
        assert len(out) == total
        return out


def listing(c: Client, path: str) -> list[str]:
    entries: list[str] = []
    while True:
        _s, _ss, op, _size, _r, data = c.one(FtpOpcode.LIST_DIRECTORY, path.encode(), offset=len(entries))
        if op == FtpOpcode.NAK:
            assert data == bytes([FtpError.EOF])
            return entries
        if not data:
            return entries
        entries += [e.decode() for e in data.split(b"\0") if e]


def flown(tmp_path) -> Bench:
    b = Bench(log_dir=tmp_path / "logs")
    b.arm_and_hover(0.5)
    b.command(mavlink.MAV_CMD_NAV_LAND)
    b.run_until(lambda m: not b.vehicle.state().armed, 30.0, "landed and disarmed")
    return b


def test_root_logs_and_a_log_read_back(tmp_path):
    b = flown(tmp_path)
    c = Client(b)
    assert listing(c, "/") == ["Detc", "Dlog"]
    (day,) = listing(c, "/log")
    assert day.startswith("D")
    (entry,) = listing(c, f"/log/{day[1:]}")
    name, size = entry[1:].split("\t")
    on_disk = tmp_path / "logs" / day[1:] / name
    assert entry[0] == "F" and int(size) == on_disk.stat().st_size
    assert c.read_all(f"/log/{day[1:]}/{name}") == on_disk.read_bytes()
    assert c.read_all(f"/fs/microsd/log/{day[1:]}/{name}") == on_disk.read_bytes()      # the hardware's path too
    # CRC32 as PX4 computes it
    (_s, _ss, op, _size, _r, data) = c.one(FtpOpcode.CALC_FILE_CRC32, f"/log/{day[1:]}/{name}".encode())
    assert struct.unpack("<I", data)[0] == zlib.crc32(on_disk.read_bytes())
    assert c.read_all("/etc/extras/component_general.json") == GENERAL_METADATA


def test_burst_read_streams_the_file_paced_by_updates(tmp_path):
    b = flown(tmp_path)
    c = Client(b)
    (day,) = listing(c, "/log")
    (entry,) = listing(c, f"/log/{day[1:]}")
    path = f"/log/{day[1:]}/{entry[1:].split(chr(9))[0]}"
    _s, session, op, _size, _r, data = c.one(FtpOpcode.OPEN_FILE_RO, path.encode())
    total = struct.unpack("<I", data)[0]
    assert c(FtpOpcode.BURST_READ_FILE, offset=0, session=session, size=MAX_DATA) == []   # the data come with updates
    got, last, bursts = b"", None, 1
    for _ in range(2000):                         # a flight's log is some 200 kB: well under 20 s of updates
        for m in of_type(b.run(0.01), "FILE_TRANSFER_PROTOCOL"):
            seq, _ss, op, size, req, data = parse(m.payload)
            assert req == FtpOpcode.BURST_READ_FILE
            last = (op, data)
            if op == FtpOpcode.ACK:
                got += data
                if m.payload[6]:                  # burst_complete: the client asks for the next burst, as MAVSDK
                    assert c(FtpOpcode.BURST_READ_FILE, offset=len(got), session=session, size=MAX_DATA) == []
                    bursts += 1
        if last and last[0] == FtpOpcode.NAK:
            break
    assert last == (FtpOpcode.NAK, bytes([FtpError.EOF])) and len(got) == total
    assert got == (tmp_path / "logs" / day[1:] / entry[1:].split(chr(9))[0]).read_bytes()
    assert bursts > 1 and total > BURST_CHUNK_BYTES          # a flight's log takes several bursts
    assert c.one(FtpOpcode.TERMINATE_SESSION, session=session)[2] == FtpOpcode.ACK


def test_param_pck_is_px4s_packed_format(tmp_path):
    b = Bench(params={"MIS_TAKEOFF_ALT": 4.5, "COM_OBL_RC_ACT": 4})
    c = Client(b)
    for query, defaults in (("", False), ("?withdefaults=1", True)):
        pck = ftp_param_decode(c.read_all("@PARAM/param.pck" + query))
        values = {n.decode(): v for n, v, _t in pck.params}
        table = b.shim.params
        assert set(values) == set(table.names)
        for name, value in values.items():
            assert value == pytest.approx(table.get(name), rel=1e-6), name
        if defaults:
            got = {n.decode(): v for n, v, _t in pck.defaults} if isinstance(pck.defaults, list) else {
                n.decode(): v for n, v in pck.defaults.items()}
            assert got["MIS_TAKEOFF_ALT"] == pytest.approx(2.5) and got["COM_OBL_RC_ACT"] == 5
    part = c.read_all("@PARAM/param.pck?start=3&count=5")       # a slice: 5 entries of all of them
    assert struct.unpack("<HHH", part[:6]) == (0x671B, 5, len(b.shim.params))
    # a query PX4 refuses
    assert c.one(FtpOpcode.OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=2")[2] == FtpOpcode.NAK


def test_sessions_writes_and_refused_paths(tmp_path):
    b = flown(tmp_path)
    c = Client(b)
    assert c.one(FtpOpcode.CREATE_DIRECTORY, b"/log/mine")[2] == FtpOpcode.ACK
    _s, session, op, _size, _r, data = c.one(FtpOpcode.CREATE_FILE, b"/log/mine/a.txt", session=3)
    assert (op, session) == (FtpOpcode.ACK, 3)
    # one session, as PX4: a second open is refused
    assert c.one(FtpOpcode.OPEN_FILE_RO, b"@PARAM/param.pck")[5] == bytes([FtpError.NO_SESSIONS_AVAILABLE])
    assert c.one(FtpOpcode.WRITE_FILE, b"hello ", session=3)[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.WRITE_FILE, b"world", offset=6, session=3)[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.WRITE_FILE, b"x", session=4)[5] == bytes([FtpError.INVALID_SESSION])
    assert c.one(FtpOpcode.TERMINATE_SESSION, session=3)[2] == FtpOpcode.ACK
    assert (tmp_path / "logs" / "mine" / "a.txt").read_bytes() == b"hello world"
    assert c.one(FtpOpcode.RENAME, b"/log/mine/a.txt\0/log/mine/b.txt")[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.TRUNCATE_FILE, b"/log/mine/b.txt", offset=5)[2] == FtpOpcode.ACK
    assert (tmp_path / "logs" / "mine" / "b.txt").read_bytes() == b"hello"
    assert c.one(FtpOpcode.REMOVE_DIRECTORY, b"/log/mine")[2] == FtpOpcode.NAK          # not empty
    assert c.one(FtpOpcode.REMOVE_FILE, b"/log/mine/b.txt")[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.REMOVE_DIRECTORY, b"/log/mine")[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.REMOVE_FILE, b"/log/nothing")[5] == bytes([FtpError.FILE_NOT_FOUND])
    # nothing leaves the log directory: not by "..", not by a link, not writing outside /log
    outside = tmp_path / "secret.txt"
    outside.write_text("x")
    (tmp_path / "logs" / "link").symlink_to(tmp_path)
    for path in (b"/log/../secret.txt", b"/log/link/secret.txt"):
        for op in (FtpOpcode.OPEN_FILE_RO, FtpOpcode.REMOVE_FILE, FtpOpcode.CREATE_FILE):
            assert c.one(op, path)[2] == FtpOpcode.NAK, (op, path)
    assert c.one(FtpOpcode.CREATE_FILE, b"/etc/x")[2] == FtpOpcode.NAK
    assert outside.read_text() == "x" and "S" in listing(c, "/log")                   # the link is skipped
    # a request sent again because its answer was lost gets that answer again, not a second action (which
    # would be a NAK FILE_EXISTS here)
    first = c.one(FtpOpcode.CREATE_DIRECTORY, b"/log/again")
    c.seq -= 1
    assert c.one(FtpOpcode.CREATE_DIRECTORY, b"/log/again") == first and first[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.CREATE_DIRECTORY, b"/log/again")[5] == bytes([FtpError.FILE_EXISTS])


def test_stick_to_one_answer_per_request_under_hostile_sizes(tmp_path):
    b = flown(tmp_path)
    c = Client(b)
    assert c.one(FtpOpcode.READ_FILE, size=255)[5] == bytes([FtpError.INVALID_DATA_SIZE])
    assert c.one(FtpOpcode.NONE)[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.OPEN_FILE_RO, b"@PARAM/param.pck")[2] == FtpOpcode.ACK
    assert c.one(FtpOpcode.RESET_SESSIONS)[2] == FtpOpcode.ACK          # closes it
    assert c.one(FtpOpcode.READ_FILE, size=10)[5] == bytes([FtpError.INVALID_SESSION])
