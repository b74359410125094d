"""The simulator's NatNet motion-capture server: the cameras' schedule, poses and impairments (pure, fake
clocks), the command port's answers, who gets frames by multicast and by unicast, the flags, the simulator
in-process against a raw multicast listener, and end to end: the simulator process read by outside NatNet
clients, unmodified: `motioncapture` (libmotioncapture, multicast), OptiTrack's own Python client
(`natnetsdk`, NatNet SDK 4.1: unicast; its multicast socket cannot receive on Linux) and the `natnet`
package (both modes).

The motioncapture client runs in a child process of the test: its `connect` and `waitForNextFrame` block
without a timeout and hold the GIL, so in the test process a lost frame would hang the test beyond any
deadline. So does the SDK client: its shutdown() cannot stop its data thread on Linux (closing a socket does
not wake a thread blocked in recvfrom on it), so its process is ended instead."""

from __future__ import annotations

import contextlib
import json
import math
import random
import select
import selectors
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO

import numpy as np
import pytest
from sim_harness import free_port_block, running_sim

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import MocapFrame
from etasmc_sitl.ports import free_pair as free_udp_pair
from etasmc_sitl.sim import natnet
from etasmc_sitl.sim.config import Dropout, MocapOptions, SimOptions, parse_dropout
from etasmc_sitl.sim.mocap import BodyTruth, MocapCamera, MocapServer
from etasmc_sitl.sim.natnet import NatMessage
from etasmc_sitl.sim.server import Simulator

GROUP = "239.255.42.99"
IDENTITY = (1.0, 0.0, 0.0, 0.0)
DEADLINE_S = 20.0


def free_mocap_port() -> int:
    """A command port p with p and p + 1 (the data port) free."""
    return free_udp_pair()


def _ticks(camera: MocapCamera, truth: Callable[[float], list[BodyTruth]], t_end_s: float, dt_s: float = 0.01,
           wall: Callable[[float], float] = lambda t: 1000.0 + t):
    """Run the camera as the simulator does (a tick every dt_s); yield (tick time, frames sent at it)."""
    n = 0
    while (n + 1) * dt_s <= t_end_s + 1e-9:
        n += 1
        t = n * dt_s
        yield t, camera.advance(t, wall(t), lambda: truth(t))


def _still(*positions_ned: tuple[float, float, float], quat=IDENTITY) -> Callable[[float], list[BodyTruth]]:
    return lambda t: [BodyTruth(i + 1, p, (0.0, 0.0, 0.0), quat) for i, p in enumerate(positions_ned)]


def _same_rotation(q, want, atol=1e-6) -> bool:
    q, want = np.asarray(q, float), np.asarray(want, float)
    return bool(np.allclose(q, want, atol=atol) or np.allclose(q, -want, atol=atol))


# ----------------------------------------------------------------------------------- the cameras, pure
def test_frames_are_exposed_on_the_vehicle_clock_and_leave_after_the_latency():
    cam = MocapCamera(MocapOptions(port=30000, rate_hz=120.0, latency_ms=25.0), [1], seed=0)
    sent = []
    for t, frames in _ticks(cam, _still((0.0, 0.0, 0.0)), 2.0, wall=lambda t: 1000.0 + 2.0 * t):
        for f in frames:                       # first tick at or after exposure + latency
            assert t >= f.exposure_s + 0.025 - 1e-9 and t - 0.01 < f.exposure_s + 0.025 - 1e-9
            # the exposure's wall time, interpolated between ticks (here wall = 1000 + 2 t: speed 0.5); before
            # the first tick there is nothing to interpolate from: that tick's wall time
            want = 1000.0 + 2.0 * max(f.exposure_s, 0.01)
            assert f.mid_exposure_wall_s == pytest.approx(want, abs=1e-9)
            sent.append(f)
    assert cam.counters.frames_exposed == 240                        # 120 per vehicle second
    assert [f.frame_number for f in sent] == list(range(1, len(sent) + 1))
    assert all(f.exposure_s == f.frame_number / 120.0 for f in sent)
    assert len(sent) == math.floor((2.0 - 0.025) * 120.0 + 1e-9)    # the rest still waits out its latency


def test_poses_in_the_room_frame_hand_checked():
    # truth NED (4, 3, -2) = paper (3, 4, 2); heading north (identity FRD/NED) = FLU yawed 90 deg in the
    # paper frame; the room frame at paper (1, 1, 0) turned 90 deg: paper (3, 4) -> room (3, -2), attitude 0
    opts = MocapOptions(port=30000, origin_m=(1.0, 1.0, 0.0), yaw_deg=90.0)
    cam = MocapCamera(opts, [1, 2], seed=0)
    yaw_east = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))   # FRD heading east
    truth = lambda t: [BodyTruth(1, (4.0, 3.0, -2.0), (0.0, 0.0, 0.0), IDENTITY),     # noqa: E731
                       BodyTruth(2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw_east)]
    (_, frames), = list(_ticks(cam, truth, 0.01))
    b1, b2 = frames[0].bodies
    assert b1.tracked and b1.body_id == 1 and b2.body_id == 2
    np.testing.assert_allclose(b1.position_m, (3.0, -2.0, 2.0), atol=1e-12)
    x, y, z, w = b1.quat_xyzw
    assert _same_rotation((w, x, y, z), IDENTITY)
    np.testing.assert_allclose(b2.position_m, MocapFrame((1.0, 1.0, 0.0), 90.0).from_paper((0.0, 0.0, 0.0)))
    x, y, z, w = b2.quat_xyzw                 # heading east: paper yaw 0, room yaw -90 deg
    assert _same_rotation((w, x, y, z), (math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4)))
    assert w >= 0.0


def test_a_moving_body_is_posed_at_its_exposure_time_between_ticks():
    cam = MocapCamera(MocapOptions(port=30000, rate_hz=120.0), [1], seed=0)
    moving = lambda t: [BodyTruth(1, (1.5 * t, 0.0, -1.0), (1.5, 0.0, 0.0), IDENTITY)]   # noqa: E731 north
    n = 0
    for _, frames in _ticks(cam, moving, 1.0):
        for f in frames:
            x, y, z = f.bodies[0].position_m            # paper = room: y north
            assert (x, z) == (0.0, 1.0) and y == pytest.approx(1.5 * f.exposure_s, abs=1e-12)
            n += 1
    assert n == 120


def test_noise_is_gaussian_with_the_std_asked_and_seeded():
    def positions(seed: int) -> np.ndarray:
        cam = MocapCamera(MocapOptions(port=30000, noise_m=0.01), [1, 2], seed=seed)
        out = [b.position_m for _, fr in _ticks(cam, _still((0.0, 0.0, 0.0), (5.0, -3.0, -1.0)), 10.0)
               for f in fr for b in f.bodies]
        return np.array(out).reshape(-1, 2, 3)

    a = positions(7)
    assert a.shape == (1000, 2, 3)
    err = a - np.array([(0.0, 0.0, 0.0), (-3.0, 5.0, 1.0)])
    assert 0.009 < err.std() < 0.011 and abs(err.mean()) < 0.001
    np.testing.assert_array_equal(a, positions(7))
    assert not np.array_equal(a, positions(8))


def test_scheduled_and_random_dropouts():
    opts = MocapOptions(port=30000, dropouts=(Dropout(2, 0.5, 0.25),))
    cam = MocapCamera(opts, [1, 2], seed=0)
    for _, frames in _ticks(cam, _still((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0):
        for f in frames:
            b1, b2 = f.bodies
            assert b1.tracked
            assert b2.tracked == (not 0.5 <= f.exposure_s < 0.75)
            if not b2.tracked:
                assert b2.position_m == (0.0, 0.0, 0.0) and b2.quat_xyzw == (0.0, 0.0, 0.0, 1.0)
    assert cam.counters.untracked_scheduled == 25 and cam.counters.untracked_random == 0

    cam = MocapCamera(MocapOptions(port=30000, dropout_rate=0.2), [1, 2, 3], seed=0)
    lost = sum(not b.tracked for _, fr in _ticks(cam, _still(*[(0.0, 0.0, 0.0)] * 3), 20.0) for f in fr
               for b in f.bodies)
    assert lost == cam.counters.untracked_random and 0.17 < lost / 6000 < 0.23


def test_a_dropout_after_take_off_counts_from_leaving_the_ground():
    cam = MocapCamera(MocapOptions(port=30000, dropouts=(parse_dropout("uav1:takeoff+0.205:0.1"),)), [1], seed=0)
    # on the ground until t = 0.5 s, then flying: untracked in [0.705, 0.805)
    truth = lambda t: [BodyTruth(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), IDENTITY, landed=t < 0.5)]   # noqa: E731
    seen = [(f.exposure_s, f.bodies[0].tracked) for _, fr in _ticks(cam, truth, 1.0) for f in fr]
    lost = [t for t, tracked in seen if not tracked]
    assert len(lost) == 10 == cam.counters.untracked_scheduled       # 0.1 s at 100 Hz
    assert (min(lost), max(lost)) == pytest.approx((0.71, 0.80))      # exposures on a 10 ms grid
    d = parse_dropout("2:TAKEOFF+5:30")
    assert (d.sysid, d.start_s, d.duration_s, d.after_takeoff) == (2, 5.0, 30.0, True)
    assert not d.covers(100.0, None) and d.covers(10.0, 4.0) and not d.covers(3.0, 0.0)


def test_a_body_without_a_finite_truth_is_untracked():
    cam = MocapCamera(MocapOptions(port=30000), [1, 2], seed=0)
    bad = lambda t: [BodyTruth(1, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), IDENTITY),    # noqa: E731
                     BodyTruth(2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), IDENTITY)]
    (_, frames), = list(_ticks(cam, bad, 0.01))
    assert [b.tracked for b in frames[0].bodies] == [False, True] and cam.counters.untracked_invalid == 1


# ------------------------------------------------------------------------------------ the command port
def test_command_answers_and_malformed_datagrams_counted():
    server = MocapServer(MocapOptions(port=30000, data_port=30005, group="239.1.2.3"), [1, 2, 3], seed=0)
    addr = ("127.0.0.1", 5555)
    info = natnet.decode_server_info(server.answer(natnet.packet(NatMessage.CONNECT), addr, 0.0))
    assert (info.natnet_version, info.data_port, info.multicast, info.multicast_group, info.clock_ticks_per_s) \
        == ((3, 1, 0, 0), 30005, True, "239.1.2.3", 1_000_000)
    defs = server.answer(natnet.packet(NatMessage.REQUEST_MODELDEF), addr, 0.0)
    assert natnet.decode_model_definitions(defs) == [(1, "uav1"), (2, "uav2"), (3, "uav3")]
    # as OptiTrack's Python client sends it: one NUL more than the size field says
    assert server.answer(struct.pack("<HH", NatMessage.REQUEST_MODELDEF, 0) + b"\x00", addr, 0.0) == defs
    for other in (NatMessage.REQUEST, 999):
        assert server.answer(natnet.packet(other, b"x"), addr, 0.0) == natnet.unrecognized_request()
    # no answer to a keep-alive: a unicast client sends one after every datagram it receives
    assert server.answer(natnet.packet(NatMessage.KEEPALIVE), addr, 0.0) is None
    for junk in (b"", b"\x00", b"\x00\x00\x00", b"\x00\x00\x09\x00abc"):
        assert server.answer(junk, addr, 0.0) is None
    assert server.counters.bad_datagrams == 4
    assert server.counters.requests == {"CONNECT": 1, "REQUEST_MODELDEF": 2, "KEEPALIVE": 1, "REQUEST": 1,
                                        "id 999": 1}
    assert server.stopped_record()["clients"] == 1


def _connect(server: MocapServer, addr, wall_s: float, *, keepalive: bool = False) -> natnet.ServerInfo:
    info = natnet.decode_server_info(server.answer(natnet.packet(NatMessage.CONNECT), addr, wall_s))
    if keepalive:
        assert server.answer(struct.pack("<HH", NatMessage.KEEPALIVE, 0) + b"\x00", addr, wall_s) is None
    return info


def test_both_multicasts_and_unicasts_to_the_clients_that_send_keepalives():
    server = MocapServer(MocapOptions(port=30000, group="239.1.2.3"), [1], seed=0)
    group, mc, uc, stranger = ("239.1.2.3", 30001), ("127.0.0.1", 5001), ("127.0.0.1", 5002), ("127.0.0.1", 5003)
    assert server.destinations() == [group]                       # nobody connected: the group all the same
    assert _connect(server, mc, 0.0).multicast                    # libmotioncapture: connects, never keeps alive
    assert _connect(server, uc, 0.0, keepalive=True).multicast    # a unicast client: connects, then keeps alive
    assert server.answer(natnet.packet(NatMessage.KEEPALIVE), stranger, 0.0) is None   # never connected
    assert server.expire(0.0) == [] and server.destinations() == [group, uc]
    for t in (2.0, 4.0, 6.0, 8.0):                                # a keep-alive every 2 s keeps it served
        server.answer(natnet.packet(NatMessage.KEEPALIVE), uc, t)
        assert server.expire(t + 1.99) == [] and server.destinations() == [group, uc]
    server.answer(natnet.packet(NatMessage.CONNECT), uc, 17.0)    # not a keep-alive (Motive's rule)
    server.answer(natnet.packet(NatMessage.REQUEST_MODELDEF), uc, 17.5)
    assert server.expire(8.0 + 10.0) == [] and server.destinations() == [group, uc]   # exactly the limit
    assert server.expire(8.0 + 10.01) == [uc]                     # it is told NAT_DISCONNECTBYTIMEOUT
    assert server.destinations() == [group] and server.clients == {}   # the multicast client is forgotten too
    server.answer(natnet.packet(NatMessage.KEEPALIVE), uc, 18.5)  # keep-alives after that: it must reconnect
    assert server.destinations() == [group]
    _connect(server, uc, 19.0, keepalive=True)
    assert server.destinations() == [group, uc]
    assert server.answer(natnet.packet(NatMessage.DISCONNECT), uc, 20.0) is None
    assert server.destinations() == [group] and server.expire(100.0) == []
    rec = server.stopped_record()
    assert (rec["clients"], rec["unicast_clients"], rec["unicast_dropped"], rec["keepalives_unknown"]) == (3, 2, 1, 2)


def test_multicast_and_unicast_are_motives_two_transmission_types():
    group, a, b = ("239.255.42.99", 30001), ("127.0.0.1", 5001), ("127.0.0.1", 5002)
    multicast = MocapServer(MocapOptions(port=30000, transmission="multicast"), [1], seed=0)
    assert _connect(multicast, a, 0.0, keepalive=True).multicast
    assert multicast.destinations() == [group] and multicast.stopped_record()["unicast_clients"] == 0
    unicast = MocapServer(MocapOptions(port=30000, transmission="unicast"), [1], seed=0)
    assert unicast.destinations() == []
    assert not _connect(unicast, a, 0.0).multicast                 # served from its connect, no keep-alive yet
    assert unicast.destinations() == [a]
    _connect(unicast, b, 1.0, keepalive=True)
    assert unicast.destinations() == [a, b]
    assert unicast.expire(10.5) == [a] and unicast.destinations() == [b]   # a never kept alive, b at 1.0
    assert unicast.ready_record()["transmission"] == "unicast"
    rec = unicast.stopped_record()
    assert (rec["clients"], rec["unicast_clients"], rec["unicast_dropped"]) == (2, 2, 1)


def test_unicast_frames_leave_from_the_command_port_until_the_keepalives_stop():
    port = free_mocap_port()
    clock = [100.0]
    server = MocapServer(MocapOptions(port=port, group=GROUP), [1, 2], seed=0, clock=lambda: clock[0])
    rx = _listener(port + 1)
    clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    truth = _still((1.0, 2.0, -3.0), (0.0, 0.0, 0.0))
    try:
        for c in clients:
            c.bind(("127.0.0.1", 0))
            c.settimeout(DEADLINE_S)
        with server:
            for i, c in enumerate(clients):                       # the second one only connects (multicast)
                c.sendto(natnet.packet(NatMessage.CONNECT), ("127.0.0.1", port))
                if i == 0:
                    c.sendto(natnet.packet(NatMessage.KEEPALIVE), ("127.0.0.1", port))
            deadline = time.monotonic() + DEADLINE_S
            while len(server.clients) < 2 or not server.clients[clients[0].getsockname()].unicast:
                assert time.monotonic() < deadline, "timed out waiting for the server to read the requests"
                select.select([server.command_socket], [], [], 0.5)
                server.receive(clock[0])
            assert [natnet.decode_server_info(c.recv(65535)).multicast for c in clients] == [True, True]
            server.tick(0.01, clock[0], lambda: truth(0.01))      # frame 1 leaves
            data, src = clients[0].recvfrom(65535)
            rx.settimeout(DEADLINE_S)
            group_copy = rx.recv(65535)
            assert src == ("127.0.0.1", port) and data == group_copy   # one frame by both paths, on loopback
            frame = natnet.decode_frame_of_data(data)
            assert frame.frame_number == 1
            np.testing.assert_allclose(frame.bodies[0].position_m, (2.0, 1.0, 3.0))
            clients[1].setblocking(False)
            with pytest.raises(BlockingIOError):                  # the multicast client got no unicast copy
                clients[1].recv(65535)
            clock[0] += 10.01                                     # no keep-alive for longer than the limit
            server.tick(0.02, clock[0], lambda: truth(0.02))
            assert natnet.parse_header(clients[0].recv(65535)) == (NatMessage.DISCONNECTBYTIMEOUT, b"")
            assert natnet.decode_frame_of_data(rx.recv(65535)).frame_number == 2
            clients[0].setblocking(False)
            with pytest.raises(BlockingIOError):                  # frame 2 went to the group only
                clients[0].recv(65535)
        rec = server.stopped_record()
        assert (rec["frames_sent"], rec["multicast_datagrams"], rec["unicast_datagrams"]) == (2, 2, 1)
        assert (rec["unicast_clients"], rec["unicast_dropped"]) == (1, 1)
    finally:
        rx.close()
        for c in clients:
            c.close()


# ------------------------------------------------------------------------------------------- the flags
@pytest.mark.parametrize("argv, message", [
    (["--mocap-noise-m", "0.1"], "--mocap-noise-m needs --mocap-port"),
    (["--mocap-dropout", "uav1:1:1"], "--mocap-dropout needs --mocap-port"),
    (["--mocap-port", "80"], "--mocap-port = 80: expected an integer in [1024, 65535]"),
    (["--mocap-port", "30000", "--mocap-data-port", "30000"], "--mocap-data-port = 30000: must differ"),
    (["--mocap-port", "30000", "--mocap-rate-hz", "0"], "--mocap-rate-hz = 0.0: expected a number in [1.0, 1000.0]"),
    (["--mocap-port", "30000", "--mocap-rate-hz", "2000"], "expected a number in [1.0, 1000.0]"),
    (["--mocap-port", "30000", "--mocap-noise-m", "-1"], "--mocap-noise-m = -1.0: expected a number in [0.0, 10.0]"),
    (["--mocap-port", "30000", "--mocap-latency-ms", "nan"], "--mocap-latency-ms = nan: expected a number in"),
    (["--mocap-port", "30000", "--mocap-dropout-rate", "1"], "--mocap-dropout-rate = 1.0: expected a number in"),
    (["--mocap-port", "30000", "--mocap-group", "10.0.0.1"], "expected an IPv4 multicast address"),
    (["--mocap-port", "30000", "--mocap-interface", "localhost"], "--mocap-interface = 'localhost': expected a dotted"),
    (["--mocap-port", "30000", "--mocap-dropout", "uav2:1"], "expected BODY:START_S:DURATION_S"),
    (["--mocap-port", "30000", "--mocap-dropout", "uav1:1:0"], "DURATION_S > 0"),
    (["--mocap-port", "30000", "--mocap-dropout", "cf1:1:1"], "with BODY uavN or N"),
    (["--mocap-port", "30000", "--mocap-dropout", "uav3:1:1"], "no such body with 1 vehicle(s); accepted uav1..uav1"),
    (["--mocap-port", "30000", "--mocap-origin", "1,2"], "--mocap-origin = '1,2': expected X,Y,Z"),
    (["--mocap-port", "30000", "--mocap-yaw-deg", "inf"], "--mocap-yaw-deg = inf: expected a finite number"),
    (["--mocap-port", "30000", "--mocap-transmission", "broadcast"],
     "--mocap-transmission = 'broadcast': accepted values are 'both', 'multicast', 'unicast'"),
    (["--mocap-transmission", "unicast"], "--mocap-transmission needs --mocap-port"),
    (["--mocap-port", "14540"], "--mocap-port 14540 collides with a vehicle port"),
    (["--mocap-port", "14579"], "--mocap-data-port 14580 collides with a vehicle port"),
    (["--param", "MPC_XY_VEL_MAX"], "--param = 'MPC_XY_VEL_MAX': expected NAME=VALUE"),
    (["--param", "MPC_XY_VEL_MAX=fast"], "expected NAME=VALUE, a PX4 parameter name and a number"),
    (["--param", "MPC_XY_VEL_MAX=1", "--param", "MPC_XY_VEL_MAX=2"], "every parameter once"),
])
def test_bad_mocap_and_param_flags_exit_2_with_a_clear_message(argv, message, capsys):
    assert main(["sim", "--aircraft", "kinematic", *argv]) == 2
    assert message in capsys.readouterr().err


def test_unknown_param_name_is_refused_before_anything_runs(capsys):
    base, gcs = free_port_block(1)
    argv = ["sim", "--aircraft", "kinematic", "--base-port", str(base), "--gcs-port", str(gcs), "--param", "NOPE=1"]
    assert main(argv) == 2
    assert "unknown parameter 'NOPE'; known: " in capsys.readouterr().err


def test_parse_dropout_accepts_body_names_and_sysids():
    assert parse_dropout("uav2:3.0:1.5") == Dropout(2, 3.0, 1.5) == parse_dropout(" 2:3:1.5 ")
    assert parse_dropout("UAV12:0:0.01").body == "uav12"
    with pytest.raises(ConfigError, match="expected BODY:START_S:DURATION_S"):
        parse_dropout("uav2:-1:1")
    assert Dropout(1, 2.0, 1.0).covers(2.0) and not Dropout(1, 2.0, 1.0).covers(3.0)


def test_params_reach_every_vehicle_and_the_ready_record():
    base, gcs = free_port_block(2)
    o = SimOptions(vehicles=2, aircraft="kinematic", base_port=base, gcs_port=gcs,
                   params=(("MPC_XY_VEL_MAX", 5.0), ("COM_OF_LOSS_T", 2.0)))
    with Simulator(o) as sim:
        assert [sv.shim.params.get("MPC_XY_VEL_MAX") for sv in sim.vehicles] == [5.0, 5.0]
        assert [sv.shim.params.get("COM_OF_LOSS_T") for sv in sim.vehicles] == [2.0, 2.0]
        ready = sim.ready_record()
        assert ready["params"] == {"MPC_XY_VEL_MAX": 5.0, "COM_OF_LOSS_T": 2.0} and ready["mocap"] is None


# ------------------------------------------------------------------------------- the simulator in-process
def _listener(data_port: int, group: str = GROUP, interface: str = "127.0.0.1") -> socket.socket:
    """A raw NatNet data socket, joined as libmotioncapture joins (SO_REUSEADDR, the group on the interface)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    s.bind(("", data_port))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton(interface))
    return s


def _drain(s: socket.socket) -> list[natnet.Frame]:
    s.setblocking(False)
    out = []
    while True:
        try:
            out.append(natnet.decode_frame_of_data(s.recv(65535)))
        except BlockingIOError:
            return out


@pytest.mark.parametrize("latency_ms, sent", [(0.0, 100), (30.0, 97)])
def test_simulator_sends_rate_frames_per_vehicle_second_to_the_group(latency_ms, sent):
    base, gcs = free_port_block(3)
    port = free_mocap_port()
    mocap = MocapOptions(port=port, latency_ms=latency_ms, origin_m=(2.0, 0.0, 0.0))
    o = SimOptions(vehicles=3, aircraft="kinematic", base_port=base, gcs_port=gcs, speed=math.inf, duration_s=1.0,
                   mocap=mocap)
    rx = _listener(port + 1)
    try:
        with Simulator(o) as sim:
            ready = sim.ready_record()["mocap"]
            sim.run()
            stopped = sim.stopped_record()["mocap"]
        frames = _drain(rx)
    finally:
        rx.close()
    assert ready["bodies"] == [{"name": "uav1", "id": 1}, {"name": "uav2", "id": 2}, {"name": "uav3", "id": 3}]
    assert (ready["command_port"], ready["data_port"], ready["rate_hz"]) == (port, port + 1, 100.0)
    assert stopped["frames_exposed"] == 100 and stopped["frames_sent"] == sent == len(frames)
    assert [f.frame_number for f in frames] == list(range(1, sent + 1))
    assert all(f.stamps.timestamp_s == f.frame_number / 100.0 for f in frames)
    assert all(f.stamps.transmit_ticks >= f.stamps.mid_exposure_ticks for f in frames)
    for f in frames:                  # default spawn: a row along paper x, 2 m apart; room origin at x = 2
        assert [b.body_id for b in f.bodies] == [1, 2, 3] and all(b.tracked for b in f.bodies)
        np.testing.assert_allclose([b.position_m for b in f.bodies], [(-2.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                                      (2.0, 0.0, 0.0)], atol=1e-6)


# ------------------------------------------------------------------------- end to end, motioncapture
CLIENT = r"""
import json, sys
import motioncapture
mc = motioncapture.connect("optitrack", {"hostname": "127.0.0.1", "port_command": sys.argv[1],
                                         "interface_ip": "127.0.0.1"})
print(json.dumps({"connected": True}), flush=True)
while True:
    mc.waitForNextFrame()
    print(json.dumps({name: [*map(float, b.position), b.rotation.w, b.rotation.x, b.rotation.y, b.rotation.z]
                      for name, b in mc.rigidBodies.items()}), flush=True)
"""


class Client:
    """A NatNet client in a child process that prints one JSON line per record (per frame, for the
    motioncapture client: name -> x y z w qx qy qz)."""

    def __init__(self, proc: subprocess.Popen, stderr: IO[str]) -> None:
        self.proc = proc
        self.stderr = stderr
        self.sel = selectors.DefaultSelector()
        self.sel.register(proc.stdout, selectors.EVENT_READ)

    def lines(self, timeout_s: float, what: str) -> Iterator[dict]:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            if self.sel.select(min(left, 0.5)):
                line = self.proc.stdout.readline()
                if not line:
                    self.stderr.seek(0)
                    raise AssertionError(f"the client exited ({self.proc.wait()}) while waiting for {what}: "
                                         f"{self.stderr.read()}")
                yield json.loads(line)

    def wait_for(self, predicate, timeout_s: float, what: str) -> dict:
        for rec in self.lines(timeout_s, what):
            if predicate(rec):
                return rec
        raise AssertionError("unreachable")


@contextmanager
def child_client(script: str, *args: str) -> Iterator[Client]:
    """`script` run by this Python with `args`, killed on the way out (its threads end with it)."""
    with tempfile.TemporaryFile("w+") as stderr:
        proc = subprocess.Popen([sys.executable, "-c", script, *args], stdout=subprocess.PIPE, stderr=stderr,
                                text=True)
        try:
            yield Client(proc, stderr)
        finally:
            proc.kill()
            proc.wait()
            proc.stdout.close()


def motioncapture_client(port: int) -> contextlib.AbstractContextManager[Client]:
    return child_client(CLIENT, str(port))


def test_motioncapture_client_reads_the_bodies_and_sees_a_dropout(tmp_path):
    spawn = tmp_path / "spawn.toml"
    spawn.write_text("[[vehicle]]\nx_m = 0.0\ny_m = 0.0\n\n[[vehicle]]\nx_m = 3.0\ny_m = 1.0\nheading_deg = 90\n\n"
                     "[[vehicle]]\nx_m = -2.0\ny_m = 4.0\nz_m = 0.5\nheading_deg = 180\n")
    port = free_mocap_port()
    noise_m = 0.002
    # uav2 is lost for 1 s every 2 s of vehicle time: whenever the client is up, a loss is near
    windows = [(2.0 * k, 1.0) for k in range(1, 30)]
    dropouts = [a for start, dur in windows for a in ("--mocap-dropout", f"uav2:{start}:{dur}")]
    room = MocapFrame((1.0, 2.0, 0.0), 30.0)
    args = ["--spawn", str(spawn), "--mocap-port", str(port), "--mocap-origin", "1,2,0", "--mocap-yaw-deg", "30",
            "--mocap-noise-m", str(noise_m), "--seed", "3", *dropouts]
    want_pos = {f"uav{i + 1}": room.from_paper(p) for i, p in enumerate([(0, 0, 0), (3, 1, 0), (-2, 4, 0.5)])}
    half = lambda deg: (math.cos(math.radians(deg) / 2), 0.0, 0.0, math.sin(math.radians(deg) / 2))  # noqa: E731
    # FLU in the paper frame: heading 0 (north) = yaw 90 deg, 90 = 0, 180 = -90; the room's yaw taken off
    want_q = {"uav1": half(90 - 30), "uav2": half(0 - 30), "uav3": half(-90 - 30)}
    rx = _listener(port + 1)
    try:
        with running_sim(3, *args) as sim:
            assert sim.ready["mocap"]["natnet_version"] == "3.1.0.0"
            with motioncapture_client(port) as client:
                client.wait_for(lambda r: r.get("connected"), DEADLINE_S, "the client to connect")
                every = client.wait_for(lambda r: set(r) == {"uav1", "uav2", "uav3"}, DEADLINE_S,
                                        "a frame with all three bodies")
                for name, v in every.items():
                    np.testing.assert_allclose(v[:3], want_pos[name], atol=6 * noise_m, err_msg=name)
                    assert _same_rotation(v[3:], want_q[name], atol=1e-5), (name, v[3:])
                client.wait_for(lambda r: set(r) == {"uav1", "uav3"}, DEADLINE_S, "uav2 to drop out")
                client.wait_for(lambda r: "uav2" in r, 5.0, "uav2 to come back")
            frames = _drain(rx)
        stopped = sim.stopped["mocap"]
    finally:
        rx.close()
    assert stopped["requests"] == {"CONNECT": 1, "REQUEST_MODELDEF": 1} and stopped["bad_datagrams"] == 0
    assert stopped["untracked_scheduled"] > 0 and stopped["frames_sent"] >= len(frames) > 100
    # every frame on the wire: exposed at frame / rate, uav2 untracked exactly inside its windows
    for f in frames:
        t = f.stamps.timestamp_s
        assert t == f.frame_number / 100.0
        lost = any(s <= t < s + d for s, d in windows)
        assert [b.tracked for b in f.bodies] == [True, not lost, True], t
    # the noise: std as asked (loose), no bias
    err = np.array([[np.subtract(b.position_m, want_pos[f"uav{b.body_id}"]) for b in f.bodies if b.body_id != 2]
                    for f in frames])
    assert 0.7 * noise_m < err.std() < 1.3 * noise_m and np.all(np.abs(err.mean(axis=(0, 1))) < 0.3 * noise_m)


def test_garbage_on_the_command_port_is_counted_and_the_server_answers_on(tmp_path):
    port = free_mocap_port()
    junk = [b"", b"\x00", b"\x00\x00\x00", struct.pack("<HH", 0, 100) + b"ab", struct.pack("<HH", 4, 9) + b"tail",
            bytes(random.Random(1).getrandbits(8) for _ in range(700)), b"\xff" * 65000]
    assert all(natnet.parse_header(j, trailing_ok=True) is None for j in junk)
    with running_sim(1, "--mocap-port", str(port)) as sim:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(DEADLINE_S)
            for j in junk:
                s.sendto(j, ("127.0.0.1", port))
            # datagrams are handled in order: these answers mean every piece of junk was read before them
            s.sendto(natnet.packet(NatMessage.REQUEST, b"FrameRate\x00"), ("127.0.0.1", port))
            assert natnet.parse_header(s.recv(65535)) == (NatMessage.UNRECOGNIZED_REQUEST, b"")
            s.sendto(natnet.packet(NatMessage.CONNECT), ("127.0.0.1", port))
            assert natnet.decode_server_info(s.recv(65535)).data_port == port + 1
    m = sim.stopped["mocap"]
    assert m["bad_datagrams"] == len(junk) and m["requests"] == {"CONNECT": 1, "REQUEST": 1}
    assert sim.stopped["failed_vehicles"] == {}


# ------------------------------------------------------------------- outside NatNet clients, both modes
SDK_CLIENT = r"""
import json, os, sys, threading
out = os.fdopen(os.dup(1), "w")          # the SDK prints every frame: its prints go nowhere, the records here
sys.stdout = open(os.devnull, "w")
from natnetsdk.NatNetClient import NatNetClient
client = NatNetClient()
client.set_server_address("127.0.0.1")
client.set_client_address("127.0.0.1")
client.command_port, client.data_port = int(sys.argv[1]), int(sys.argv[1]) + 1
client.set_use_multicast(sys.argv[2] == "multicast")
bodies = {}
client.rigid_body_listener = lambda body_id, pos, rot: bodies.__setitem__(f"uav{body_id}", [*pos, *rot])
def frame(info):
    out.write(json.dumps({"frame": info["frame_number"], "bodies": bodies}) + "\n")
    out.flush()
    bodies.clear()
client.new_frame_listener = frame
out.write(json.dumps({"running": client.run()}) + "\n")
out.flush()
threading.Event().wait()      # until killed: on Linux its shutdown() cannot stop its data thread
"""

SPAWN = "[[vehicle]]\nx_m = 0.0\ny_m = 0.0\n\n[[vehicle]]\nx_m = 3.0\ny_m = 1.0\nheading_deg = 90\n"
ROOM = MocapFrame((1.0, 2.0, 0.0), 30.0)
WANT_POS = {"uav1": ROOM.from_paper((0.0, 0.0, 0.0)), "uav2": ROOM.from_paper((3.0, 1.0, 0.0))}
# FLU in the paper frame: heading 0 (north) = yaw 90 deg, 90 = 0; the room's 30 deg taken off
WANT_WXYZ = {name: (math.cos(math.radians(deg) / 2), 0.0, 0.0, math.sin(math.radians(deg) / 2))
             for name, deg in (("uav1", 60.0), ("uav2", -30.0))}


def _room_args(tmp_path, port: int, *extra: str) -> list[str]:
    spawn = tmp_path / "spawn.toml"
    spawn.write_text(SPAWN)
    return ["--spawn", str(spawn), "--mocap-port", str(port), "--mocap-origin", "1,2,0", "--mocap-yaw-deg", "30",
            *extra]


def _assert_poses(poses: dict[str, list[float]], order: str) -> None:
    """Positions and attitudes of both bodies as the simulator placed them; `order` "xyzw" or "wxyz"."""
    assert set(poses) == set(WANT_POS), poses
    for name, v in poses.items():
        np.testing.assert_allclose(v[:3], WANT_POS[name], atol=1e-5, err_msg=name)
        q = v[3:] if order == "wxyz" else [v[6], *v[3:6]]
        assert _same_rotation(q, WANT_WXYZ[name], atol=1e-5), (name, q)


def test_default_server_serves_the_sdk_client_by_unicast_and_motioncapture_by_multicast_at_once(tmp_path):
    """OptiTrack's own Python client (NatNet SDK 4.1, `natnetsdk`) in unicast mode and libmotioncapture
    (multicast only) read the same server at the same time: each gets the bodies where the simulator put
    them, and only the SDK client is served by unicast (it is the one that sends keep-alives)."""
    port = free_mocap_port()
    with running_sim(2, *_room_args(tmp_path, port)) as sim:
        assert sim.ready["mocap"]["transmission"] == "both"
        with child_client(SDK_CLIENT, str(port), "unicast") as sdk, motioncapture_client(port) as mc:
            assert sdk.wait_for(lambda r: "running" in r, DEADLINE_S, "the SDK client to start")["running"]
            rec = sdk.wait_for(lambda r: len(r.get("bodies", ())) == 2, DEADLINE_S, "an SDK frame with both bodies")
            _assert_poses(rec["bodies"], "xyzw")
            mc.wait_for(lambda r: r.get("connected"), DEADLINE_S, "the motioncapture client to connect")
            _assert_poses(mc.wait_for(lambda r: len(r) == 2, DEADLINE_S, "a motioncapture frame"), "wxyz")
            later = sdk.wait_for(lambda r: r.get("frame", 0) > rec["frame"] + 100, DEADLINE_S,
                                 "the SDK client 100 frames on")          # still served: its keep-alives work
            _assert_poses(later["bodies"], "xyzw")
    m = sim.stopped["mocap"]
    assert (m["clients"], m["unicast_clients"], m["unicast_dropped"], m["bad_datagrams"]) == (2, 1, 0, 0)
    assert m["unicast_datagrams"] > 100 and m["requests"]["KEEPALIVE"] > 100 and m["send_errors"] == 0
    assert m["multicast_datagrams"] == m["frames_sent"] > 0        # every frame also went to the group


def test_the_sdk_client_in_multicast_mode_gets_nothing_on_linux_by_design():
    """The SDK client binds its multicast data socket to its own address (127.0.0.1 here), and Linux
    delivers a datagram sent to a group only to sockets bound to the group or to any address: a socket
    joined as libmotioncapture's is gets the frame, the SDK's own socket nothing, from the same datagram."""
    from natnetsdk.NatNetClient import NatNetClient

    port = free_mocap_port()
    sdk = NatNetClient()
    sdk.set_use_multicast(True)
    with contextlib.redirect_stdout(None):
        sdk_socket = sdk._NatNetClient__create_data_socket(port + 1)      # exactly the socket its run() makes
    rx = _listener(port + 1)
    try:
        assert sdk_socket.getsockname() == ("127.0.0.1", port + 1)
        with MocapServer(MocapOptions(port=port), [1], seed=0) as server:
            server.tick(0.01, time.monotonic(), lambda: _still((0.0, 0.0, 0.0))(0.01))
        rx.settimeout(DEADLINE_S)
        assert natnet.decode_frame_of_data(rx.recv(65535)).frame_number == 1
        sdk_socket.setblocking(False)     # one delivery fills every matching socket: nothing more will come
        with pytest.raises(BlockingIOError):
            sdk_socket.recv(65535)
    finally:
        rx.close()
        sdk_socket.close()


@pytest.mark.parametrize("mode", ["unicast", "multicast"])
def test_natnet_package_client_reads_the_bodies_in_either_mode(tmp_path, mode):
    """The `natnet` package (a maintained NatNet client) in each of its two modes against the default
    server: the bodies where the simulator put them; unicast only for the unicast client; its threads
    stopped when it shuts down."""
    from natnet import NatNetClient

    port = free_mocap_port()
    frames: list = []
    got = threading.Event()

    def on_frame(frame) -> None:
        if len(frame.rigid_bodies) == 2 and all(b.tracking_valid for b in frame.rigid_bodies):
            frames.append(frame)
            got.set()

    with running_sim(2, *_room_args(tmp_path, port)) as sim:
        client = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1", command_port=port,
                              data_port=port + 1, use_multicast=mode == "multicast")
        client.on_data_frame_received_event.handlers.append(on_frame)
        threads_before = set(threading.enumerate())
        client.connect(timeout=DEADLINE_S)             # waits for NAT_SERVERINFO
        try:
            assert client.server_info.nat_net_protocol_version.major == 3
            client.run_async()                         # two threads, each on a 0.1 s receive timeout
            assert got.wait(DEADLINE_S), f"no frame with both bodies in {DEADLINE_S} s ({mode})"
        finally:
            client.shutdown()                          # joins them
        assert not client.running_asynchronously and set(threading.enumerate()) == threads_before
    _assert_poses({f"uav{b.id_num}": [*b.pos, *b.rot] for b in frames[0].rigid_bodies}, "xyzw")
    m = sim.stopped["mocap"]
    assert m["unicast_clients"] == (1 if mode == "unicast" else 0) and m["bad_datagrams"] == 0
    assert (m["unicast_datagrams"] > 0) == (mode == "unicast")


def test_unicast_server_sends_to_its_clients_only(tmp_path):
    """`--mocap-transmission unicast` is Motive's Unicast: NAT_SERVERINFO says so, the SDK client in unicast
    mode gets the bodies, and nothing goes to the group."""
    port = free_mocap_port()
    with running_sim(2, *_room_args(tmp_path, port, "--mocap-transmission", "unicast")) as sim:
        assert sim.ready["mocap"]["transmission"] == "unicast"
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(DEADLINE_S)
            s.sendto(natnet.packet(NatMessage.CONNECT), ("127.0.0.1", port))
            assert natnet.decode_server_info(s.recv(65535)).multicast is False
        with child_client(SDK_CLIENT, str(port), "unicast") as sdk:
            rec = sdk.wait_for(lambda r: len(r.get("bodies", ())) == 2, DEADLINE_S, "an SDK frame with both bodies")
            _assert_poses(rec["bodies"], "xyzw")
    m = sim.stopped["mocap"]
    assert (m["clients"], m["unicast_clients"], m["bad_datagrams"], m["multicast_datagrams"]) == (2, 2, 0, 0)
    assert m["unicast_datagrams"] > 0
