"""NatNet 3.1 encoders: hand-checked sizes and bytes, round trips through the decoders, malformed input."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from etasmc_sitl.sim import natnet
from etasmc_sitl.sim.natnet import FrameStamps, NatMessage, RigidBodyPose


def test_server_info_layout_is_what_libmotioncapture_reads():
    pkt = natnet.server_info("sim", (1, 2, 3, 4), 1511, 1_000_000, "239.255.42.99")
    # header 4 + name 256 + app version 4 + NatNet version 4 + clock 8 + data port 2 + multicast 1 + group 4
    assert len(pkt) == 283
    assert pkt[:4] == struct.pack("<HH", 1, 279)
    p = pkt[4:]
    assert p[:4] == b"sim\x00" and p[:256] == b"sim" + bytes(253)
    assert tuple(p[256:260]) == (1, 2, 3, 4)
    assert tuple(p[260:264]) == (3, 1, 0, 0)
    assert struct.unpack_from("<Q", p, 264) == (1_000_000,)
    assert struct.unpack_from("<H", p, 272) == (1511,)
    assert p[274] == 1                                        # is-multicast: frames go to the group
    assert tuple(p[275:279]) == (239, 255, 42, 99)
    info = natnet.decode_server_info(pkt)
    assert info == natnet.ServerInfo("sim", (1, 2, 3, 4), (3, 1, 0, 0), 1_000_000, 1511, True, "239.255.42.99")
    unicast = natnet.server_info("sim", (1, 2, 3, 4), 1511, 1_000_000, "239.255.42.99", multicast=False)
    assert unicast == pkt[:4 + 274] + b"\x00" + pkt[4 + 275:]              # the one byte that differs
    assert natnet.decode_server_info(unicast).multicast is False


def test_model_definitions_hand_checked_and_round_trip():
    pkt = natnet.model_definitions([(1, "uav1"), (12, "uav12")])
    # n 4, then per body: type 4 + name\0 + id 4 + parent 4 + offsets 12 + markers 4 (no byte count in 3.x)
    assert len(pkt) == 4 + 4 + (4 + 5 + 24) + (4 + 6 + 24)
    assert pkt[:4] == struct.pack("<HH", 5, len(pkt) - 4)
    first = pkt[8:8 + 33]
    assert first == struct.pack("<i", 1) + b"uav1\x00" + struct.pack("<ii3fi", 1, -1, 0.0, 0.0, 0.0, 0)
    assert natnet.decode_model_definitions(pkt) == [(1, "uav1"), (12, "uav12")]
    assert natnet.decode_model_definitions(natnet.model_definitions([])) == []


def test_frame_of_data_hand_checked_and_round_trip():
    bodies = [RigidBodyPose(1, (1.0, -2.0, 0.5), (0.0, 0.0, 0.6, 0.8), True),
              RigidBodyPose(3, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False, mean_error_m=0.002)]
    stamps = FrameStamps(timestamp_s=1.25, mid_exposure_ticks=10, data_received_ticks=30, transmit_ticks=31)
    pkt = natnet.frame_of_data(125, bodies, stamps)
    # frame 4, marker sets 4, other markers 4, bodies 4 + 38 each, skeletons/labeled/plates/devices 16,
    # timecode 8, timestamp 8, three uint64 24, frame params 2, end of data 4
    assert len(pkt) == 4 + 4 + 4 + 4 + 4 + 2 * 38 + 16 + 8 + 8 + 24 + 2 + 4
    assert pkt[:4] == struct.pack("<HH", 7, len(pkt) - 4)
    assert pkt[4:20] == struct.pack("<iiii", 125, 0, 0, 2)
    assert pkt[20:58] == struct.pack("<i3f4ffh", 1, 1.0, -2.0, 0.5, 0.0, 0.0, 0.6, 0.8, 0.0, 1)
    assert struct.unpack_from("<h", pkt, 58 + 36) == (0,)                   # second body untracked
    assert pkt[-62:] == struct.pack("<iiiiIId3Qhi", 0, 0, 0, 0, 0, 0, 1.25, 10, 30, 31, 0, 0)
    frame = natnet.decode_frame_of_data(pkt)
    assert frame.frame_number == 125 and frame.stamps == stamps
    assert [b.tracked for b in frame.bodies] == [True, False] and [b.body_id for b in frame.bodies] == [1, 3]
    np.testing.assert_allclose(frame.bodies[0].position_m, (1.0, -2.0, 0.5))
    np.testing.assert_allclose(frame.bodies[0].quat_xyzw, (0.0, 0.0, 0.6, 0.8), rtol=1e-7)
    np.testing.assert_allclose(frame.bodies[1].mean_error_m, 0.002, rtol=1e-6)


def test_parse_header_wants_exactly_one_packet():
    assert natnet.parse_header(struct.pack("<HH", 0, 0)) == (0, b"")
    assert natnet.parse_header(struct.pack("<HH", 4, 2) + b"ab") == (4, b"ab")
    assert natnet.parse_header(b"") is None
    assert natnet.parse_header(b"\x00\x00\x00") is None
    assert natnet.parse_header(struct.pack("<HH", 0, 5) + b"abc") is None         # claims more than it has
    assert natnet.parse_header(struct.pack("<HH", 0, 0) + b"junk") is None        # trailing bytes
    # OptiTrack's Python client (NatNet SDK 4.1) sends a NAT_KEEPALIVE as 5 bytes whose size field says 0, a
    # NAT_CONNECT as 275 bytes that say 271: a server reads the declared payload and ignores the rest
    assert natnet.parse_header(struct.pack("<HH", 10, 0) + b"\x00", trailing_ok=True) == (10, b"")
    assert natnet.parse_header(struct.pack("<HH", 0, 3) + b"abc\x00", trailing_ok=True) == (0, b"abc")
    assert natnet.parse_header(struct.pack("<HH", 0, 5) + b"abc", trailing_ok=True) is None    # still too short
    assert natnet.unrecognized_request() == struct.pack("<HH", NatMessage.UNRECOGNIZED_REQUEST, 0)


def test_bad_names_groups_and_packets_are_refused():
    with pytest.raises(ValueError, match="at most 255 UTF-8 bytes"):
        natnet.model_definitions([(1, "x" * 256)])
    with pytest.raises(ValueError, match="no NUL"):
        natnet.model_definitions([(1, "a\x00b")])
    with pytest.raises(ValueError, match="dotted IPv4"):
        natnet.server_info("sim", (1, 0, 0, 0), 1511, 1_000_000, "239.255.42")
    with pytest.raises(ValueError, match="expected NatNet message FRAMEOFDATA"):
        natnet.decode_frame_of_data(natnet.model_definitions([]))
    with pytest.raises(ValueError, match="not one NatNet packet"):
        natnet.decode_server_info(b"\x01\x00")
    with pytest.raises(ValueError, match="fit a packet"):
        natnet.packet(NatMessage.MODELDEF, bytes(natnet.MAX_PAYLOAD_BYTES + 1))
