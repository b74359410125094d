"""tlog framing and writing, checked against pymavlink's own encoder and reader."""

from __future__ import annotations

import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as mav2

from etasmc_sitl.runlog.tlog import TlogWriter, split_frames


def _hb(mod, sysid=1):
    m = mod.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return m.heartbeat_encode(2, 12, 0, 0, 4).pack(m)


def _odometry(sysid=1):
    m = mav2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = m.odometry_encode(123, 1, 12, 1.0, 2.0, -3.0, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0, 0, 0,
                            [float("nan")] * 21, [float("nan")] * 21)
    return msg.pack(m)


def test_split_frames_by_their_headers():
    v1, v2, odo = _hb(mav1), _hb(mav2), _odometry()
    assert len(v1) == 9 + 8 and v2[0] == 0xFD
    frames, skipped = split_frames(v1 + v2 + odo)
    assert frames == [v1, v2, odo] and skipped == 0
    frames, skipped = split_frames(b"\x00\x01" + v2 + odo[:10])      # garbage before, a truncated packet after
    assert frames == [v2] and skipped == 2 + 10
    assert split_frames(b"") == ([], 0)


def test_a_written_tlog_reads_back_in_mavutil(tmp_path):
    path = tmp_path / "g.tlog"
    with TlogWriter(path) as w:
        w.write_datagram(_hb(mav2, 1) + _odometry(1), 1_700_000_000.25)
        w.write_datagram(_hb(mav2, 2), 1_700_000_000.5)
        assert w.packets == 3
    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == 1_700_000_000_250_000      # big-endian UNIX microseconds
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    try:
        while (msg := conn.recv_match()) is not None:
            got.append((msg.get_srcSystem(), msg.get_type(), msg._timestamp))
    finally:
        conn.close()
    assert [(s, t) for s, t, _ in got] == [(1, "HEARTBEAT"), (1, "ODOMETRY"), (2, "HEARTBEAT")]
    assert [ts for *_, ts in got] == pytest.approx([1_700_000_000.25, 1_700_000_000.25, 1_700_000_000.5])
