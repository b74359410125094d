"""Test harness: start `etasmc-sitl sim` as a subprocess on a free block of ports, wait for its ready
line under a deadline, stop it with SIGINT in `finally`; plus MAVSDK helpers where every wait has a
deadline and says what it waited for."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import tempfile
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.fleet import simproc

REPO = Path(__file__).resolve().parents[2]
READY_DEADLINE_S = 30.0
STOP_DEADLINE_S = 10.0


def free_port_block(n: int) -> tuple[int, int]:
    """(base_port, gcs_port) such that base..base+n-1, base+40..base+40+n-1 and gcs are all free
    (random in etasmc_sitl.ports.SEARCH_RANGE, so that parallel runs and other people's simulators never meet)."""
    return simproc.free_port_block(n)


@dataclass
class RunningSim:
    proc: subprocess.Popen
    ready: dict[str, Any]
    base_port: int
    gcs_port: int
    stopped: dict[str, Any] | None = None

    def port(self, instance: int) -> int:
        return self.ready["vehicles"][instance]["port"]

    def vehicle_port(self, instance: int) -> int:
        return self.ready["vehicles"][instance]["vehicle_port"]


_read_line = simproc.read_line    # the simulator's next stdout line under a deadline


@contextlib.contextmanager
def running_sim(vehicles: int = 1, *extra: str, aircraft: str = "kinematic") -> Iterator[RunningSim]:
    """`etasmc-sitl sim` in a subprocess, started and stopped as `fly` does it (etasmc_sitl.fleet.simproc:
    a free block of ports, the ready line under a deadline, SIGINT then kill on the way out); yields once
    every vehicle is up, and keeps the stop record in `.stopped` afterwards."""
    with tempfile.TemporaryDirectory() as d:
        with simproc.running_sim(["--aircraft", aircraft, *extra], vehicles, Path(d) / "sim.log") as sp:
            sim = RunningSim(sp.proc, sp.ready, sp.ready["vehicles"][0]["port"], sp.ready["gcs_port"])
            yield sim
        sim.stopped = sp.stopped


# ---------------------------------------------------------------------------------------- MAVSDK
async def first_item(agen: AsyncIterator[Any], predicate, timeout_s: float, what: str) -> Any:
    """The first item of a MAVSDK subscription satisfying `predicate`, within `timeout_s`."""
    try:
        async with asyncio.timeout(timeout_s):
            async for item in agen:
                if predicate(item):
                    return item
    except TimeoutError:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}") from None
    finally:
        await agen.aclose()
    raise AssertionError(f"subscription ended while waiting for {what}")


@dataclass
class Drone:
    """One MAVSDK System and its plugins."""

    system: Any
    sysid: int
    action: Any
    telemetry: Any
    offboard: Any


async def connect_drones(mavsdk: Any, ports: list[int], timeout_s: float = 15.0) -> dict[int, Drone]:
    """Add one udpin connection per port, wait for every sysid 1..n, and wrap each System."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    for port in ports:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
    want = set(range(1, len(ports) + 1))
    drones: dict[int, Drone] = {}
    try:
        async with asyncio.timeout(timeout_s):
            while set(drones) != want:
                for system in await mavsdk.get_systems():
                    sid = await system.get_system_id()
                    if sid in want and sid not in drones and await system.has_autopilot():
                        drones[sid] = Drone(system, sid, ActionAsync(system), TelemetryAsync(system),
                                            OffboardAsync(system))
                await asyncio.sleep(0.1)
    except TimeoutError:
        raise AssertionError(f"timed out waiting for systems {sorted(want - set(drones))}") from None
    return drones


def mavsdk_config():
    from mavsdk.asyncio import ComponentType, Configuration

    return Configuration.create_with_component_type(ComponentType.GROUND_STATION)


async def retrying(call, what: str, attempts: int = 4):
    """Await `call()` again when MAVSDK reports TIMEOUT (every retransmission lost on a lossy link),
    as mission code on a real Wi-Fi link must; any other failure is raised at once."""
    for attempt in range(attempts):
        try:
            return await call()
        except Exception as exc:      # ActionError, OffboardError, ParamError ... all carry .result
            result = getattr(exc, "result", None)
            if getattr(result, "name", "") != "TIMEOUT" or attempt == attempts - 1:
                raise
    raise AssertionError(f"{what}: unreachable")


# ------------------------------------------------------------------------------------ raw MAVLink
class RawClient:
    """A bare UDP MAVLink client (pymavlink dialect, no mavutil): sends to a vehicle's own port,
    so the vehicle learns it as a peer, and parses each datagram it gets back on its own."""

    def __init__(self, vehicle_port: int, *, sysid: int = 250, compid: int = 190) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.mavlink = mavlink
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", vehicle_port)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._rx.robust_parsing = True
        self.hello()

    def hello(self) -> None:
        """A GCS heartbeat: the vehicle answers whoever sends it valid MAVLink."""
        m = self.mavlink
        self.send(self.mav.heartbeat_encode(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE))

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> "RawClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def datagrams(self, timeout_s: float) -> Iterator[list[Any]]:
        """Yield each received datagram as its list of messages until `timeout_s` has passed."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.sock.settimeout(left)
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                return
            msgs = self._rx.parse_buffer(data) or []
            yield [m for m in msgs if m.get_type() != "BAD_DATA"]

    def wait_for(self, predicate, timeout_s: float, what: str) -> Any:
        """The first message for which `predicate(msg)` holds, within `timeout_s`."""
        for msgs in self.datagrams(timeout_s):
            for m in msgs:
                if predicate(m):
                    return m
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def command(self, command: int, *params: float, timeout_s: float = 3.0, retries: int = 3) -> Any:
        """COMMAND_LONG to sysid 1; returns its COMMAND_ACK (resent like MAVSDK when none comes)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            self.send(self.mav.command_long_encode(1, 1, command, attempt, *p))
            try:
                return self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                                     timeout_s, f"COMMAND_ACK of {command}")
            except AssertionError:
                if attempt == retries:
                    raise
        raise AssertionError("unreachable")
