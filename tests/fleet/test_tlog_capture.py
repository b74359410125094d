"""The ground tlog's relay without flying: plain UDP sockets on loopback play the vehicle and MAVSDK. What the
vehicle sends reaches MAVSDK's port, what MAVSDK answers reaches the vehicle's address, and both directions are
in the tlog, each packet once, read back by pymavlink."""

from __future__ import annotations

import socket

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet.link.capture import TlogCapture

WAIT_S = 10.0     # a deadline for each datagram to arrive, not a pause


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _packet(sysid: int, msg) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return msg.pack(mav)


def _udp(bind=("127.0.0.1", 0)) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(bind)
    s.settimeout(WAIT_S)
    return s


def test_the_relay_carries_both_directions_and_logs_each_packet_once(tmp_path):
    port = _free_port()
    hb = _packet(1, mavlink2.MAVLink_heartbeat_message(2, 12, 0x81, 0, 3, 3))
    ack = _packet(1, mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 245, 190))
    cmd = _packet(245, mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    path = tmp_path / "ground.tlog"
    with TlogCapture(path) as cap:
        url = cap.tap(f"udpin://127.0.0.1:{port}")
        assert url.startswith("udpin://127.0.0.1:") and url != f"udpin://127.0.0.1:{port}"
        assert cap.fell_back == []
        mavsdk = _udp(("127.0.0.1", int(url.rsplit(":", 1)[1])))     # MAVSDK binds the port it was given
        vehicle = _udp()
        try:
            vehicle.sendto(hb + ack, ("127.0.0.1", port))           # two packets in one datagram
            data, relay_inner = mavsdk.recvfrom(65535)
            assert data == hb + ack
            mavsdk.sendto(cmd, relay_inner)                          # MAVSDK answers the address it heard
            data, relay_outer = vehicle.recvfrom(65535)
            assert data == cmd and relay_outer == ("127.0.0.1", port)   # from the port the vehicle sent to
        finally:
            mavsdk.close()
            vehicle.close()
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        got = []
        while (msg := conn.recv_match()) is not None:
            got.append((msg.get_srcSystem(), msg.get_type()))
    finally:
        conn.close()
    assert got == [(1, "HEARTBEAT"), (1, "COMMAND_ACK"), (245, "COMMAND_LONG")]
    assert cap.writer.packets == 3


def test_a_link_that_is_not_listening_udp_is_logged_through_forwarding(tmp_path):
    with TlogCapture(tmp_path / "ground.tlog") as cap:
        assert cap.tap("tcpout://127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
        assert cap.fell_back == ["tcpout://127.0.0.1:5760"]
        assert cap.forward_url.startswith("udpout://127.0.0.1:")


def test_a_port_already_taken_and_a_bad_url_say_what_is_wrong(tmp_path):
    with _udp() as taken, TlogCapture(tmp_path / "ground.tlog") as cap:
        port = taken.getsockname()[1]
        with pytest.raises(LinkError, match=f"cannot open UDP 127.0.0.1:{port}"):
            cap.tap(f"udpin://127.0.0.1:{port}")
        with pytest.raises(ConfigError, match="unknown connection type"):
            cap.tap("carrier-pigeon://loft:1")
    with pytest.raises(LinkError, match="not open"):
        TlogCapture(tmp_path / "x.tlog").tap("udpin://127.0.0.1:14540")
