"""The ground station's mocap path without a simulator: the mission's [positions] section, the client's
frames into paper-frame samples, forwarding to PX4 (and its stop when a body is lost), and the probe
that keeps a silent mocap system from hanging the ground station.

The client library's objects are stood in for by `FakeClient` (the shapes motioncapture returns); the
real library against the simulator's NatNet server is in test_fly_mocap.py."""

from __future__ import annotations

import asyncio
import math
import socket
import threading

import numpy as np
import pytest
from fly_helpers import MISSIONS

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet.link import mocap
from etasmc_sitl.fleet.mission import MocapSpec, PositionsSpec, SimMocapSpec, load_mission
from etasmc_sitl.frames import MocapFrame


class _Quat:
    def __init__(self, w, x, y, z):
        self.w, self.x, self.y, self.z = w, x, y, z


class _Body:
    def __init__(self, position, rotation=(1.0, 0.0, 0.0, 0.0)):
        self.position = np.array(position, float)
        self.rotation = _Quat(*rotation)


class FakeClient:
    """motioncapture's client shape: waitForNextFrame() blocks until the test releases a frame."""

    def __init__(self) -> None:
        self.frames: list[dict] = []
        self.rigidBodies: dict = {}
        self._ready = threading.Semaphore(0)

    def push(self, bodies: dict) -> None:
        self.frames.append(bodies)
        self._ready.release()

    def waitForNextFrame(self) -> None:
        self._ready.acquire()
        self.rigidBodies = self.frames.pop(0)


def test_mocap_mission_reads_and_validates(tmp_path):
    m = load_mission(MISSIONS / "paper_experiment_mocap.toml")
    assert m.positions.source == "mocap" and m.frame.mode == "shared_local"
    assert m.sequence.takeoff == m.sequence.landing == "offboard"
    assert m.sim.params["EKF2_GPS_CTRL"] == 0 and m.sim.mocap.rate_hz == 100.0
    assert [m.positions.mocap.body(i, i + 1) for i in range(3)] == ["uav1", "uav2", "uav3"]
    text = (MISSIONS / "paper_experiment_mocap.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(text.replace('mode = "shared_local"', 'mode = "home_offsets"\nreference_follower = 1'))
    with pytest.raises(ConfigError, match="needs frame.mode = 'shared_local'"):
        load_mission(p)
    with pytest.raises(ConfigError, match="accepted values are 'px4', 'mocap'"):
        PositionsSpec(source="vicon")
    with pytest.raises(ConfigError, match="motioncapture backend"):
        MocapSpec(type="motive")
    with pytest.raises(ConfigError, match="distinct rigid-body names"):
        MocapSpec(bodies=["uav1", "uav1"])
    with pytest.raises(ConfigError, match="dropouts row"):
        SimMocapSpec(dropouts=[["uav1", -1.0, 2.0]])


def test_client_config_per_backend():
    assert MocapSpec(type="optitrack", hostname="10.0.0.2", port=1510, interface_ip="10.0.0.5").client_config() == {
        "hostname": "10.0.0.2", "port_command": "1510", "interface_ip": "10.0.0.5"}
    assert MocapSpec(type="qualisys", hostname="qtm", port=22223).client_config() == {"hostname": "qtm",
                                                                                     "port": "22223"}
    assert MocapSpec(type="vicon").client_config() == {}


@pytest.mark.asyncio
async def test_frames_become_paper_frame_samples_and_wake_the_clock():
    client = FakeClient()
    frame = MocapFrame((1.0, 2.0, 0.0), 90.0)      # room x axis along the paper frame's y
    async with mocap.MocapSource("optitrack", {}, ["uav1", "uav2"], frame, connect=lambda k, c: client) as src:
        client.push({"uav1": _Body([1.0, 0.0, 0.5]), "other": _Body([9, 9, 9])})
        await src.wait_time(-math.inf, 5.0)
        await asyncio.wait_for(_until(lambda: src.frames == 1), 5.0)
        p = src.positions(["uav1", "uav2"])
        np.testing.assert_allclose(p[0], frame.to_paper(np.array([1.0, 0.0, 0.5])), atol=1e-12)
        np.testing.assert_allclose(p[0], [1.0, 3.0, 0.5], atol=1e-12)
        assert np.all(np.isnan(p[1]))                       # never seen
        t1 = src.time_s
        client.push({"uav1": _Body([1.1, 0.0, 0.5]), "uav2": _Body([0.0, 0.0, 0.0])})
        await src.wait_time(t1 + 1e-9, 5.0)
        assert src.bodies["uav2"].frames == 1 and src.bodies["uav1"].frames == 2
        client.push({"uav1": _Body([math.nan, 0.0, 0.5])})   # a NaN pose is not taken
        await asyncio.wait_for(_until(lambda: src.frames == 3), 5.0)
        np.testing.assert_allclose(src.bodies["uav1"].pos_m, frame.to_paper(np.array([1.1, 0.0, 0.5])))


@pytest.mark.asyncio
async def test_wait_time_says_what_it_waited_for():
    client = FakeClient()
    async with mocap.MocapSource("optitrack", {}, ["uav1"], MocapFrame(), connect=lambda k, c: client) as src:
        with pytest.raises(LinkError, match="no frame for 0.05 s"):
            await src.wait_time(1.0, 0.05)


class _Plugin:
    def __init__(self) -> None:
        self.sent: list = []

    async def set_vision_position_estimate(self, vpe) -> None:
        self.sent.append(vpe)

    async def set_odometry(self, odo) -> None:
        self.sent.append(odo)


@pytest.mark.asyncio
@pytest.mark.parametrize("kind", ["vision_position_estimate", "odometry"])
async def test_forward_sends_ned_and_stops_when_the_body_is_lost(kind):
    client = FakeClient()
    async with mocap.MocapSource("optitrack", {}, ["uav1"], MocapFrame(), connect=lambda k, c: client) as src:
        plugin, changes = _Plugin(), []
        task = asyncio.create_task(mocap.forward(src, "uav1", plugin, kind, 200.0, 0.3,
                                                 on_lost=lambda b, lost: changes.append(lost)))
        client.push({"uav1": _Body([1.0, 2.0, 0.5])})        # paper x east 1, y north 2, z up 0.5
        await asyncio.wait_for(_until(lambda: len(plugin.sent) >= 3), 5.0)
        msg = plugin.sent[-1]
        pos = msg.position_body
        assert (pos.x_m, pos.y_m, pos.z_m) == pytest.approx((2.0, 1.0, -0.5))   # NED
        # no new frame: after lost_timeout_s the forwarding stops (PX4 then runs out of external vision)
        await asyncio.wait_for(_until(lambda: changes == [False, True]), 5.0)
        n = len(plugin.sent)
        await asyncio.sleep(0.05)
        assert len(plugin.sent) == n and src.bodies["uav1"].lost == 1
        client.push({"uav1": _Body([1.0, 2.0, 0.5])})        # seen again: forwarded again
        await asyncio.wait_for(_until(lambda: len(plugin.sent) > n), 5.0)
        assert changes == [False, True, False]
        task.cancel()


@pytest.mark.asyncio
async def test_probe_of_a_silent_system_times_out_instead_of_hanging():
    # a UDP port nobody answers on: the library's connect would wait for ever (and hold the GIL)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(LinkError, match=r"answered within 1 s"):
            await mocap.probe("optitrack", {"hostname": "127.0.0.1", "port_command": str(port),
                                            "interface_ip": "127.0.0.1"}, 1.0)


@pytest.mark.asyncio
async def test_probe_reports_the_library_error():
    with pytest.raises(LinkError, match="client library failed: .*Unknown motion capture type"):
        await mocap.probe("nosuchsystem", {}, 20.0)


async def _until(cond, step_s: float = 0.005) -> None:
    while not cond():
        await asyncio.sleep(step_s)


def test_real_vehicles_need_the_mocap_address(tmp_path):
    """With --connect the mission's own mocap system is read: an empty hostname is refused up front."""
    from etasmc_sitl.fleet.sitl import fly_all

    m = load_mission(MISSIONS / "paper_experiment_mocap.toml")
    with pytest.raises(ConfigError, match=r"\[positions.mocap\] hostname is empty"):
        fly_all(m, ["proposed"], tmp_path / "run", connect=["udpin://0.0.0.0:14540"], progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.asyncio
async def test_in_lockstep_frames_are_held_for_the_participant_and_reported_as_read():
    """Lockstep (issue 22): a watched source tells the participant of every frame its reader handed over (the
    kept bodies' room positions, None for one not in the frame) and holds the frame until `take_held`, so the
    loop takes it after the rest of a stop's news; unwatched (lockstep over) frames flow as they come."""
    client = FakeClient()
    told: list[dict] = []
    async with mocap.MocapSource("optitrack", {}, ["uav1", "uav2"], MocapFrame(), connect=lambda k, c: client) as src:
        src.watch(told.append)
        assert told == [] and not src.take_held()             # nothing read yet, nothing to take
        client.push({"uav1": _Body([1.0, 2.0, 0.5]), "other": _Body([9, 9, 9])})
        await asyncio.wait_for(_until(lambda: len(told) == 1), 5.0)
        assert told[0] == {"uav1": (1.0, 2.0, 0.5), "uav2": None}
        await asyncio.sleep(0.05)
        assert src.frames == 0                                 # held: the loop has not taken it
        client.push({"uav1": _Body([1.5, 2.0, 0.5]), "uav2": _Body([0.0, 1.0, 0.0])})
        await asyncio.wait_for(_until(lambda: len(told) == 2), 5.0)
        assert src.take_held()
        await asyncio.wait_for(_until(lambda: src.frames == 1), 5.0)
        np.testing.assert_allclose(src.bodies["uav1"].pos_m, [1.5, 2.0, 0.5])    # the newest, once
        assert src.coalesced == 1 and not src.take_held()
        src.unwatch()
        client.push({"uav1": _Body([2.0, 2.0, 0.5])})
        await asyncio.wait_for(_until(lambda: src.frames == 2), 5.0)
        assert len(told) == 2                                  # no longer told


def test_a_stop_waits_for_the_simulators_newest_mocap_frame_in_every_kept_body():
    """The participant's side: the stop's "mocap" digest (the newest frame's tracked bodies, float32 room
    positions) is in once the client's newest frame has each kept body where the digest has it, and untracked
    where the digest leaves it out; bodies the flight does not keep do not count."""
    from etasmc_sitl.fleet.lockstep import Participant
    from etasmc_sitl.lockstep import f32

    class Source:
        def watch(self, on_read):
            self.on_read = on_read

    p = Participant("127.0.0.1", 9)
    try:
        assert p._markers_in()                                 # no mocap watched: nothing to wait for
        src = Source()
        p.watch_mocap(src)
        p.handle({"op": "at", "t_s": 0.1, "stop": True, "markers": {}, "received": []})
        assert p._markers_in()                                 # the simulator sent no frame yet
        x = [f32(1.1), f32(2.2), f32(0.3)]
        p.handle({"op": "at", "t_s": 0.2, "stop": True, "markers": {}, "received": [],
                  "mocap": {"frame": 20, "bodies": {"uav1": x, "uav3": [0.0, 0.0, 0.0]}}})
        assert not p._markers_in() and "mocap" in p._missing()
        src.on_read({"uav1": (1.1, 2.2, 0.3), "uav2": None})   # float64, not what the wire carried
        assert not p._markers_in()
        src.on_read({"uav1": tuple(x), "uav2": (0.0, 0.0, 0.0)})   # uav2 tracked here, untracked there
        assert not p._markers_in()
        src.on_read({"uav1": tuple(x), "uav2": None})
        assert p._markers_in()
    finally:
        p.sock.close()
