"""The simulator loop in-process (no subprocess): pacing, datagrams, peers, a failing plant."""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sim_harness import free_port_block

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.sim import pacing, world
from etasmc_sitl.sim.config import SimOptions
from etasmc_sitl.sim.server import MAX_DATAGRAM_BYTES, Simulator


def _options(n: int, **kw) -> SimOptions:
    base, gcs = free_port_block(n)
    kw.setdefault("aircraft", "kinematic")
    return SimOptions(vehicles=n, base_port=base, gcs_port=gcs, **kw)


def _sink(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


def _drain(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recvfrom(65535)[0])
        except BlockingIOError:
            return out


def test_telemetry_reaches_api_port_and_gcs_gets_heartbeats_only():
    o = _options(2, speed=math.inf, duration_s=2.0)
    api, gcs = _sink(o.base_port + 1), _sink(o.gcs_port)
    try:
        with Simulator(o) as sim:
            stats = sim.run()
        assert stats.vehicle_time_s == pytest.approx(2.0)
        rx = mavlink.MAVLink(None)
        api_types, gcs_types = set(), []
        for d in _drain(api):
            assert len(d) <= MAX_DATAGRAM_BYTES
            for m in rx.parse_buffer(d) or []:
                api_types.add(m.get_type())
                assert m.get_srcSystem() == 2
        for d in _drain(gcs):
            gcs_types += [(m.get_type(), m.get_srcSystem()) for m in rx.parse_buffer(d) or []]
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SYS_STATUS", "GLOBAL_POSITION_INT"} <= api_types
        assert {t for t, _ in gcs_types} == {"HEARTBEAT"} and {s for _, s in gcs_types} == {1, 2}
    finally:
        api.close()
        gcs.close()


def test_paced_to_the_speed_factor():
    o = _options(1, speed=4.0, duration_s=2.0)
    with Simulator(o) as sim:
        stats = sim.run()
    # paced to the speed factor, not run flat out (a loaded machine may only make it slower)
    assert 2.0 <= stats.real_time_factor <= 4.0 * 1.02


class _Exploding(KinematicVehicle):
    def advance(self, duration_s: float) -> None:
        if self.time_s >= 0.5:
            raise PlantError("diverged")
        super().advance(duration_s)


def test_a_failing_plant_leaves_the_others_running(monkeypatch):
    real = world.build_vehicle

    def build(options, index, spawn, wind):
        if index == 1:
            return _Exploding(spawn_ned_m=spawn.ned_m)
        return real(options, index, spawn, wind)

    monkeypatch.setattr(world, "build_vehicle", build)
    o = _options(2, speed=math.inf, duration_s=1.0)
    with Simulator(o) as sim:
        sim.run()
        assert sim.vehicles[0].shim.time_s == pytest.approx(1.0)
        assert sim.vehicles[1].shim.time_s == pytest.approx(0.5)
        assert sim.stopped_record()["failed_vehicles"] == {1: "diverged"}


def test_a_taken_port_is_a_clear_error():
    o = _options(1)
    blocker = _sink(o.local_port_base)
    try:
        with pytest.raises(Exception, match="cannot bind UDP"):
            with Simulator(o):
                pass
    finally:
        blocker.close()


@pytest.mark.parametrize("aircraft, wind", [("qav250", "aircraft/wind/steady_3ms.toml"), ("F450", None)])
def test_jsbsim_aircraft_and_wind_reach_the_plant(aircraft, wind):
    from sim_harness import REPO

    o = _options(2, speed=math.inf, duration_s=0.5, aircraft=aircraft,
                 wind=None if wind is None else REPO / wind)
    with Simulator(o) as sim:
        sim.run()
        for sv in sim.vehicles:
            assert sv.shim.time_s == pytest.approx(0.5)
            assert "MPC_XY_VEL_MAX" in sv.shim.params      # the plant's PX4 parameters are served
        if wind is not None:
            assert any(abs(w) > 1.0 for w in sim.vehicles[0].shim.vehicle.state().wind_ned_m_s)


@pytest.mark.parametrize("mocap", [False, True])
def test_a_short_stall_is_caught_up_smoothly_not_in_a_burst(mocap):
    """A stall of 30 ms of wall time at speed 5 (15 ticks of 10 ms: less than the 50 ms the loop may lag): the
    loop catches up, at most CATCHUP_SPEEDUP x the speed asked, one tick a pass and never two ticks closer
    than tick_s / speed / CATCHUP_SPEEDUP of wall time (a vehicle's clock must not jump: a burst of samples
    is ticks the ground station cannot serve), and is back on its schedule without a reset; with a mocap
    server too (its frames are scheduled between ticks by a clock of their own)."""
    from etasmc_sitl.sim.config import MocapOptions
    from etasmc_sitl.ports import free_pair as free_udp_pair

    wall = [0.0]
    ticks_at = []
    stalled = []
    extra = {"mocap": MocapOptions(port=free_udp_pair())} if mocap else {}
    o = _options(1, speed=5.0, duration_s=1.0, **extra)
    with Simulator(o, clock=lambda: wall[0]) as sim:
        tick = sim._tick

        def recording_tick(now: float) -> None:
            ticks_at.append(now)
            tick(now)

        sim._tick = recording_tick

        def should_stop() -> bool:       # asked once per pass of the loop: the fake clock moves here
            if len(ticks_at) == 20 and not stalled:
                stalled.append(wall[0])
                wall[0] += 0.03
            else:
                wall[0] += 0.0001
            return False

        sim._selector.select = lambda timeout: []
        stats = sim.run(should_stop)
    tick_wall = o.tick_s / o.speed
    gaps = [b - a for a, b in zip(ticks_at, ticks_at[1:])]
    assert stats.lag_resets == 0 and stats.vehicle_time_s == pytest.approx(1.0)
    assert max(gaps) >= 0.03                                         # the stall
    assert min(gaps) >= tick_wall / 2.0 - 1e-4                       # never a burst
    # caught up: the last ticks on the schedule set before the stall
    assert ticks_at[-1] == pytest.approx((len(ticks_at) - 1) * tick_wall, abs=2 * tick_wall)


def test_a_stalled_simulator_does_not_run_ahead_of_its_inputs():
    """The machine stalls the simulator for 1 s of wall time at speed 5. Afterwards it runs at most
    MAX_LAG_VEHICLE_S of vehicle time before it gives up catching up (then it runs slower than asked),
    instead of up to MAX_LAG_S of wall time = 1 s of vehicle time on the setpoints read before the stall,
    which PX4's offboard failsafe (COM_OF_LOSS_T = 1 s) would take for a lost link."""
    wall = [0.0]
    seen = {}

    o = _options(1, speed=5.0, duration_s=3.0)
    with Simulator(o, clock=lambda: wall[0]) as sim:
        def should_stop() -> bool:       # asked once per pass of the loop: the fake clock moves here
            st = sim.stats
            if "stall" not in seen and st.vehicle_time_s >= 1.0:
                seen["stall"] = st.vehicle_time_s
                wall[0] += 1.0
            elif "stall" in seen and "reset" not in seen and st.lag_resets:
                seen["reset"] = st.vehicle_time_s
            else:
                wall[0] += 0.0005
            return False

        sim._selector.select = lambda timeout: []          # no sockets, no sleep: the fake clock drives
        stats = sim.run(should_stop)
    assert stats.vehicle_time_s == pytest.approx(3.0) and stats.lag_resets == 1
    ran_on_stale_inputs_s = seen["reset"] - seen["stall"]
    assert ran_on_stale_inputs_s <= pacing.MAX_LAG_VEHICLE_S + o.tick_s, ran_on_stale_inputs_s
