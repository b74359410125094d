"""The simulator loop in-process (no subprocess): pacing, datagrams, peers, a failing plant."""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sim_harness import free_port_block

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.sim import server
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
    real = server.build_vehicle

    def build(options, index, spawn, wind):
        if index == 1:
            return _Exploding(spawn_ned_m=spawn.ned_m)
        return real(options, index, spawn, wind)

    monkeypatch.setattr(server, "build_vehicle", build)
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
