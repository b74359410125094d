"""Acceptance through the real `mavsdk` package (asyncio API) against `etasmc-sitl sim` in a subprocess.

The sequence of the issue: connect, health, arm, takeoff to 0.5 m, a setpoint, offboard start,
`set_velocity_ned` moves the vehicle in the commanded direction at the commanded speed (10 %),
offboard stop -> Hold, land, auto-disarm. Every wait has a deadline scaled to the speed factor.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from sim_harness import Drone, connect_drones, first_item, mavsdk_config, retrying, running_sim

pytestmark = pytest.mark.timeout(120)


def _near(a: float, b: float, rel: float) -> bool:
    return abs(a - b) <= rel * abs(b)


async def fly_sequence(drone: Drone, *, speed: float, vel_ned_m_s: tuple[float, float, float],
                       link_slack_s: float = 0.0) -> dict[str, float]:
    """Fly the whole sequence on one drone; returns what was measured."""
    from mavsdk.asyncio.plugins.offboard import VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    tel, act, off = drone.telemetry, drone.action, drone.offboard
    v_wait = lambda vehicle_s: vehicle_s / speed + 5.0 + link_slack_s  # noqa: E731 - deadline for a vehicle-time wait
    await first_item(tel.subscribe_health(),
                     lambda h: h.is_armable and h.is_home_position_ok and h.is_local_position_ok
                     and h.is_global_position_ok, 15.0, f"sysid {drone.sysid} healthy")
    await retrying(lambda: act.set_takeoff_altitude(0.5), 'act.set_takeoff_altitude')
    assert math.isclose(await act.get_takeoff_altitude(), 0.5, rel_tol=1e-6)
    await retrying(lambda: act.arm(), 'act.arm')
    await first_item(tel.subscribe_armed(), bool, 5.0 + link_slack_s, "armed")
    await retrying(lambda: act.takeoff(), 'act.takeoff')
    await first_item(tel.subscribe_in_air(), bool, v_wait(3.0), "in air")
    p = await first_item(tel.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -0.44,
                         v_wait(5.0), "0.5 m altitude")
    await first_item(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, v_wait(5.0), "Hold after takeoff")
    alt = -p.position.down_m
    assert 0.44 <= alt <= 0.56

    await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))   # a setpoint before start
    await retrying(lambda: off.start(), 'off.start')
    await first_item(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5.0 + link_slack_s,
                     "OFFBOARD")
    await retrying(lambda: tel.set_rate_odometry(30.0), "set_rate_odometry")
    await off.set_velocity_ned(VelocityNedYaw(*vel_ned_m_s, 0.0))
    # let the velocity settle (1.5 s of vehicle time), then measure over 2 s of vehicle time: the
    # displacement between two ODOMETRY samples (local NED position + vehicle time_usec) and the
    # reported velocity on the way
    t_cmd = (await first_item(tel.subscribe_odometry(), lambda o: True, 5.0, "odometry")).time_usec
    o1 = await first_item(tel.subscribe_odometry(), lambda o: o.time_usec >= t_cmd + 1_500_000, v_wait(2.0),
                          "odometry 1.5 s after the command")
    velocities = []

    def collect(p) -> bool:
        velocities.append((p.velocity.north_m_s, p.velocity.east_m_s, p.velocity.down_m_s))
        return len(velocities) >= 20

    await first_item(tel.subscribe_position_velocity_ned(), collect, v_wait(2.0), "20 velocity samples")
    o2 = await first_item(tel.subscribe_odometry(), lambda o: o.time_usec >= o1.time_usec + 2_000_000,
                          v_wait(3.0), "odometry 2 s later")
    cmd_speed = math.hypot(*vel_ned_m_s)
    dt = (o2.time_usec - o1.time_usec) * 1e-6
    d = (o2.position_body.x_m - o1.position_body.x_m, o2.position_body.y_m - o1.position_body.y_m,
         o2.position_body.z_m - o1.position_body.z_m)
    speed_meas = math.hypot(*d) / dt
    cos_dir = sum(a * b for a, b in zip(d, vel_ned_m_s)) / (math.hypot(*d) * cmd_speed)
    mean_v = [sum(v[i] for v in velocities) / len(velocities) for i in range(3)]
    assert _near(speed_meas, cmd_speed, 0.10), f"moved at {speed_meas:.3f} m/s, commanded {cmd_speed:.3f}"
    assert cos_dir > math.cos(math.radians(5.0)), f"displacement {d} not along {vel_ned_m_s}"
    assert all(abs(mean_v[i] - vel_ned_m_s[i]) <= 0.1 * cmd_speed for i in range(3)), mean_v

    await retrying(lambda: off.stop(), 'off.stop')
    await first_item(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5.0 + link_slack_s,
                     "Hold after offboard stop")
    await retrying(lambda: act.land(), 'act.land')
    await first_item(tel.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5.0 + link_slack_s, "Land")
    await first_item(tel.subscribe_in_air(), lambda a: not a, v_wait(5.0), "on the ground")
    await first_item(tel.subscribe_armed(), lambda a: not a, v_wait(5.0), "auto-disarm (COM_DISARM_LAND)")
    return {"alt_m": alt, "speed_m_s": speed_meas, "cos_dir": cos_dir}


async def _fly(n: int, *extra: str, speed: float = 1.0, link_slack_s: float = 0.0,
               aircraft: str = "kinematic") -> list[dict[str, float]]:
    from mavsdk.asyncio import Mavsdk

    directions = [(1.0, 0.5, 0.0), (-0.8, 0.6, 0.0), (0.0, -1.0, -0.2)]
    with running_sim(n, "--speed", str(speed), *extra, aircraft=aircraft) as sim:
        async with Mavsdk(mavsdk_config()) as mavsdk:
            drones = await connect_drones(mavsdk, [sim.port(i) for i in range(n)])
            async with asyncio.TaskGroup() as tg:
                tasks = [tg.create_task(fly_sequence(drones[i + 1], speed=speed, vel_ned_m_s=directions[i % 3],
                                                     link_slack_s=link_slack_s)) for i in range(n)]
        assert sim.proc.poll() is None, "simulator died during the flight"
    return [t.result() for t in tasks]


@pytest.mark.asyncio
async def test_mavsdk_full_sequence_one_vehicle():
    (result,) = await _fly(1)
    assert 0.44 <= result["alt_m"] <= 0.56


@pytest.mark.asyncio
async def test_mavsdk_full_sequence_real_plant_qav250():
    """The same sequence against the JSBSim QAV250 plant (the default aircraft)."""
    (result,) = await _fly(1, speed=3.0, aircraft="qav250")
    assert 0.44 <= result["alt_m"] <= 0.56


@pytest.mark.asyncio
async def test_mavsdk_three_vehicles_from_one_program():
    results = await _fly(3, speed=2.0)
    assert len(results) == 3


@pytest.mark.asyncio
async def test_mavsdk_speed_factor_5():
    (result,) = await _fly(1, speed=5.0)
    assert _near(result["speed_m_s"], math.hypot(1.0, 0.5), 0.10)


@pytest.mark.asyncio
async def test_mavsdk_sequence_with_20pct_loss_and_50ms_latency():
    (result,) = await _fly(1, "--loss", "0.2", "--latency-ms", "50", "--seed", "3", link_slack_s=10.0)
    assert result["cos_dir"] > 0.99


@pytest.mark.asyncio
async def test_mavsdk_arming_denied_while_gps_failed():
    """A real PX4 precondition: with failure injection enabled (SYS_FAILURE_EN) and the GPS off,
    health says not armable and arming is denied; with the GPS back, arming works."""
    from mavsdk.asyncio import Mavsdk
    from mavsdk.asyncio.plugins.action import ActionError, ActionResult
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
    from mavsdk.asyncio.plugins.param import ParamAsync

    with running_sim(1, "--speed", "2") as sim:
        async with Mavsdk(mavsdk_config()) as mavsdk:
            drone = (await connect_drones(mavsdk, [sim.port(0)]))[1]
            tel, act = drone.telemetry, drone.action
            await first_item(tel.subscribe_health(), lambda h: h.is_armable, 15.0, "armable at start")
            param = ParamAsync(drone.system)
            everything = await param.get_all_params()
            ints = {p.name: p.value for p in everything.int_params}
            floats = {p.name: p.value for p in everything.float_params}
            assert ints["COM_OBL_RC_ACT"] == 5 and ints["SYS_FAILURE_EN"] == 0
            assert floats["COM_OF_LOSS_T"] == 1.0 and floats["MIS_TAKEOFF_ALT"] == 2.5
            await param.set_param_int("SYS_FAILURE_EN", 1)
            # MAVSDK's failure plugin reads SYS_FAILURE_EN once when it is created: create it after the set
            failure = FailureAsync(drone.system)
            await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            await first_item(tel.subscribe_health(), lambda h: not h.is_armable and not h.is_global_position_ok,
                             10.0, "not armable with the GPS off")
            with pytest.raises(ActionError) as info:
                await act.arm()
            assert info.value.result == ActionResult.COMMAND_DENIED
            assert not await first_item(tel.subscribe_armed(), lambda a: True, 5.0, "armed state")
            await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
            await first_item(tel.subscribe_health(), lambda h: h.is_armable, 10.0, "armable again")
            await act.arm()
            await first_item(tel.subscribe_armed(), bool, 5.0, "armed")
            await act.disarm()


@pytest.mark.slow
@pytest.mark.asyncio
async def test_mavsdk_25_qav250_offboard_hover_from_one_program():
    """The benchmark's goal size, functionally: 25 JSBSim vehicles, one MAVSDK, all into offboard and
    held there for 10 s of vehicle time without a failsafe."""
    from mavsdk.asyncio import Mavsdk
    from mavsdk.asyncio.plugins.offboard import VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    n = 25
    with running_sim(n, aircraft="qav250") as sim:
        async with Mavsdk(mavsdk_config()) as mavsdk:
            drones = await connect_drones(mavsdk, [sim.port(i) for i in range(n)], timeout_s=60.0)

            async def up(d: Drone) -> None:
                await first_item(d.telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok,
                                 60.0, f"sysid {d.sysid} healthy")
                await retrying(lambda: d.action.set_takeoff_altitude(0.5), "set_takeoff_altitude")
                await retrying(d.action.arm, "arm")
                await retrying(d.action.takeoff, "takeoff")
                await first_item(d.telemetry.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -0.44,
                                 60.0, f"sysid {d.sysid} at 0.5 m")
                await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
                await retrying(d.offboard.start, "offboard start")
                await first_item(d.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10.0,
                                 f"sysid {d.sysid} OFFBOARD")

            async with asyncio.TaskGroup() as tg:
                for d in drones.values():
                    tg.create_task(up(d))
            await asyncio.sleep(10.0)
            for d in drones.values():
                assert await first_item(d.telemetry.subscribe_flight_mode(), lambda m: True, 5.0, "mode") \
                    == FlightMode.OFFBOARD, f"sysid {d.sysid} left OFFBOARD"
            assert sim.proc.poll() is None
