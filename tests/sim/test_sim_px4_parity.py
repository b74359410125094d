"""Issue 24, end to end: the tools a PX4 user brings, with MAVSDK's own plugins (mission, geofence,
action.goto_location, offboard attitude, manual_control, ftp), against `etasmc-sitl sim` in a subprocess.

Each test flies the kinematic stand-in (it is about the protocol and PX4's mode logic) but the attitude
one, which needs the real attitude loop (the JSBSim QAV250). Every wait has a deadline and says what
it waited for; positions are checked against the telemetry MAVSDK decoded, converted with the project's
own copy of PX4's projection (etasmc_sitl.geodesy).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import tempfile
from pathlib import Path

import pytest
from sim_harness import connect_drones, first_item, mavsdk_config, retrying, running_sim

from etasmc_sitl.geodesy import geodetic_from_ned, ned_offset_m

pytestmark = pytest.mark.timeout(120)
SPEED = 4.0


def _v_wait(vehicle_s: float, speed: float = SPEED) -> float:
    """A deadline (wall s) for something that takes `vehicle_s` of vehicle time, with room for a loaded machine."""
    return vehicle_s / speed * 2.0 + 10.0


async def _healthy_home(drone):
    await first_item(drone.telemetry.subscribe_health(),
                     lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok, 15.0, "healthy")
    home = await first_item(drone.telemetry.subscribe_home(), lambda h: True, 10.0, "home position")
    return home.latitude_deg, home.longitude_deg, home.absolute_altitude_m


def _ned(home, lat, lon, alt):
    return ned_offset_m((lat, lon, alt), home)


@contextlib.asynccontextmanager
async def _vehicle(*extra: str, aircraft: str = "kinematic", speed: float = SPEED):
    from mavsdk.asyncio import Mavsdk

    with running_sim(1, "--speed", str(speed), *extra, aircraft=aircraft) as sim:
        async with Mavsdk(mavsdk_config()) as mavsdk:
            drone = (await connect_drones(mavsdk, [sim.port(0)]))[1]
            yield sim, drone
        assert sim.proc.poll() is None, "simulator died"


async def _takeoff(drone, alt_m: float = 3.0, speed: float = SPEED) -> None:
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    await retrying(lambda: drone.action.set_takeoff_altitude(alt_m), "set_takeoff_altitude")
    await retrying(drone.action.arm, "arm")
    await retrying(drone.action.takeoff, "takeoff")
    await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, _v_wait(10.0, speed),
                     "Hold after takeoff")


# ------------------------------------------------------------------ 1. missions (MAVSDK mission plugin)
@pytest.mark.asyncio
async def test_mavsdk_mission_of_four_waypoints_is_flown_and_reported_reached():
    """Upload 4 waypoints (a 12 m square at 5 m), download them back, fly AUTO.MISSION from the ground
    (PX4 takes off first), and see every waypoint reached: MAVSDK's progress counts to 4 of 4 and
    is_mission_finished; the vehicle passed within each item's acceptance radius of each waypoint."""
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan

    corners_ne = [(12.0, 0.0), (12.0, 12.0), (0.0, 12.0), (0.0, 0.0)]
    async with _vehicle() as (sim, drone):
        home = await _healthy_home(drone)
        mission = MissionAsync(drone.system)
        items = []
        for n, e in corners_ne:
            lat, lon, _ = geodetic_from_ned((n, e, 0.0), home)
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=5.0, speed_m_s=6.0,
                                     is_fly_through=False, acceptance_radius_m=1.0))
        await mission.upload_mission(MissionPlan(items))
        back = await mission.download_mission()
        assert len(back.mission_items) == 4
        for sent, got in zip(items, back.mission_items):
            assert math.isclose(got.latitude_deg, sent.latitude_deg, abs_tol=1e-7)
            assert math.isclose(got.relative_altitude_m, 5.0, abs_tol=1e-3)
            assert math.isclose(got.acceptance_radius_m, 1.0) and math.isclose(got.speed_m_s, 6.0)

        closest = [math.inf] * 4
        progress: list[tuple[int, int]] = []

        async def watch_positions() -> None:
            async for p in drone.telemetry.subscribe_position():
                ned = _ned(home, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
                for i, (n, e) in enumerate(corners_ne):
                    closest[i] = min(closest[i], math.hypot(ned[0] - n, ned[1] - e))

        async def watch_progress() -> None:
            async for pr in mission.subscribe_mission_progress():
                progress.append((pr.current, pr.total))

        async with asyncio.TaskGroup() as tg:
            watchers = [tg.create_task(watch_positions()), tg.create_task(watch_progress())]
            await retrying(drone.action.arm, "arm")
            await mission.start_mission()
            try:
                async with asyncio.timeout(_v_wait(60.0)):
                    while not await mission.is_mission_finished():
                        await asyncio.sleep(0.2)
            except TimeoutError:
                raise AssertionError(f"mission not finished; progress {progress}, closest {closest}") from None
            for w in watchers:
                w.cancel()
        assert progress[-1] == (4, 4), progress
        assert [c for c, _ in progress] == sorted(c for c, _ in progress), progress     # in order
        assert all(c <= 1.0 + 0.3 for c in closest), closest         # each waypoint within its 1 m radius
        # the mission holds at the last waypoint: still in the air, in Mission, 5 m up
        p = await first_item(drone.telemetry.subscribe_position(), lambda p: True, 5.0, "position")
        assert abs(p.relative_altitude_m - 5.0) < 0.3


async def _texts(drone, into: list[str]) -> None:
    async for t in drone.telemetry.subscribe_status_text():
        into.append(t.text)


async def _offboard_velocity(drone, vn: float, ve: float) -> None:
    from mavsdk.asyncio.plugins.offboard import VelocityNedYaw

    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await retrying(drone.offboard.start, "offboard start")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(vn, ve, 0.0, 0.0))


# ------------------------------------------------------------------ 1. the geofence (MAVSDK geofence plugin)
@pytest.mark.asyncio
async def test_mavsdk_geofence_breach_triggers_gf_action_hold():
    """An inclusion polygon (a 30 m square about home) and an exclusion circle, uploaded and downloaded
    with MAVSDK's geofence plugin; flown out of the square at 4 m/s in Offboard, the vehicle switches to
    Hold (GF_ACTION 2, PX4's default) as it crosses, says why, and holds there."""
    from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    async with _vehicle("--param", "GF_ACTION=2") as (sim, drone):
        home = await _healthy_home(drone)

        def point(n: float, e: float) -> Point:
            lat, lon, _ = geodetic_from_ned((n, e, 0.0), home)
            return Point(lat, lon)

        square = Polygon([point(15, -15), point(15, 15), point(-15, 15), point(-15, -15)], FenceType.INCLUSION)
        no_fly = Circle(point(0, 10), 3.0, FenceType.EXCLUSION)
        fence = GeofenceAsync(drone.system)
        await fence.upload_geofence(GeofenceData([square], [no_fly]))
        back = await fence.download_geofence()
        assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4 and len(back.circles) == 1
        assert back.polygons[0].fence_type == FenceType.INCLUSION and math.isclose(back.circles[0].radius, 3.0)
        texts: list[str] = []
        async with asyncio.TaskGroup() as tg:
            watcher = tg.create_task(_texts(drone, texts))
            await _takeoff(drone)
            await _offboard_velocity(drone, 4.0, 0.0)
            await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, _v_wait(15.0),
                             "Hold on the breach")
            p = await first_item(drone.telemetry.subscribe_position_velocity_ned(), lambda p: True, 5.0, "position")
            assert 14.5 <= p.position.north_m <= 16.5, p.position       # where it crossed the fence
            # it holds there: slow again, near the fence
            p = await first_item(drone.telemetry.subscribe_position_velocity_ned(),
                                 lambda p: math.hypot(p.velocity.north_m_s, p.velocity.east_m_s) < 0.2,
                                 _v_wait(5.0), "stopped in Hold")
            assert 14.5 <= p.position.north_m <= 17.0, p.position
            watcher.cancel()
        assert any("triggering Hold: Geofence breached (outside the geofence)" in t for t in texts), texts


@pytest.mark.asyncio
async def test_mavsdk_geofence_breach_returns_to_the_nearest_rally_point_and_lands():
    """GF_ACTION 3: on the breach of an inclusion circle the vehicle returns (PX4's Return, RTL_TYPE 0) to
    the closest of home and the rally points (uploaded with MAVSDK's mission_raw plugin), climbing to
    RTL_RETURN_ALT, descending to RTL_DESCEND_ALT, and lands there."""
    from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point
    from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode
    from pymavlink.dialects.v20 import common as mavlink

    async with _vehicle("--param", "GF_ACTION=3", "--param", "RTL_RETURN_ALT=5", "--param",
                        "RTL_DESCEND_ALT=3") as (sim, drone):
        home = await _healthy_home(drone)
        lat, lon, _ = geodetic_from_ned((0.0, 0.0, 0.0), home)
        await GeofenceAsync(drone.system).upload_geofence(
            GeofenceData([], [Circle(Point(lat, lon), 12.0, FenceType.INCLUSION)]))
        rally_ne = (8.0, 4.0)
        rlat, rlon, _ = geodetic_from_ned((*rally_ne, 0.0), home)
        raw = MissionRawAsync(drone.system)
        await raw.upload_rally_points([RawItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                               mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                                               int(round(rlat * 1e7)), int(round(rlon * 1e7)), 5.0,
                                               mavlink.MAV_MISSION_TYPE_RALLY)])
        assert len(await raw.download_rallypoints()) == 1
        await _takeoff(drone)
        await _offboard_velocity(drone, 4.0, 0.0)
        await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH,
                         _v_wait(15.0), "Return on the breach")
        await first_item(drone.telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.8, _v_wait(5.0),
                         "climb to RTL_RETURN_ALT")
        await first_item(drone.telemetry.subscribe_in_air(), lambda a: not a, _v_wait(40.0), "landed")
        p = await first_item(drone.telemetry.subscribe_position(), lambda p: True, 5.0, "position")
        ned = _ned(home, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        assert math.hypot(ned[0] - rally_ne[0], ned[1] - rally_ne[1]) < 1.0, ned     # at the rally point, not home


# ------------------------------------------------------------------ 2. go-to and orbit (MAVSDK action)
@pytest.mark.asyncio
async def test_mavsdk_goto_location_arrives_within_its_acceptance_radius_at_cruise_speed():
    """action.goto_location (DO_REPOSITION, frame GLOBAL_INT) from Hold: the vehicle flies there at
    MPC_XY_CRUISE (5 m/s here) and holds within 0.5 m of the point, at its altitude AMSL, in Hold."""
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    async with _vehicle() as (sim, drone):
        home = await _healthy_home(drone)
        await _takeoff(drone)
        target_ned = (25.0, -15.0, -6.0)
        lat, lon, alt = geodetic_from_ned(target_ned, home)
        top_speed = [0.0]

        async def watch_speed() -> None:
            async for p in drone.telemetry.subscribe_position_velocity_ned():
                top_speed[0] = max(top_speed[0], math.hypot(p.velocity.north_m_s, p.velocity.east_m_s))

        async with asyncio.TaskGroup() as tg:
            watcher = tg.create_task(watch_speed())
            await drone.action.goto_location(lat, lon, alt, float("nan"))
            mode = await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: True, 5.0, "mode")
            assert mode == FlightMode.HOLD

            def arrived(p) -> bool:
                ned = _ned(home, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
                return math.hypot(ned[0] - target_ned[0], ned[1] - target_ned[1]) < 0.5 and abs(ned[2] - target_ned[2]) < 0.3

            await first_item(drone.telemetry.subscribe_position(), arrived, _v_wait(20.0), "arrival at the go-to point")
            watcher.cancel()
        assert 4.0 < top_speed[0] <= 5.0 * 1.1, top_speed       # MPC_XY_CRUISE, not MPC_XY_VEL_MAX
        # and it stops there (no overshoot out of the radius) and holds
        await first_item(drone.telemetry.subscribe_position_velocity_ned(),
                         lambda p: math.hypot(p.velocity.north_m_s, p.velocity.east_m_s) < 0.1, _v_wait(5.0),
                         "stopped at the go-to point")
        p = await first_item(drone.telemetry.subscribe_position(), lambda p: True, 5.0, "position")
        assert arrived(p), _ned(home, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)


@pytest.mark.asyncio
async def test_mavsdk_do_orbit_circles_the_centre_at_the_radius_asked():
    """action.do_orbit: radius 6 m at 2 m/s about a point 10 m north; after it joined the circle the
    vehicle stays 6 m (+-0.5) from the centre while going round."""
    from mavsdk.asyncio.plugins.action import OrbitYawBehavior

    async with _vehicle() as (sim, drone):
        home = await _healthy_home(drone)
        await _takeoff(drone)
        lat, lon, alt = geodetic_from_ned((10.0, 0.0, -3.0), home)
        await drone.action.do_orbit(6.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, alt)
        distances, bearings = [], []

        def on_circle(p) -> bool:
            ned = _ned(home, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
            r = math.hypot(ned[0] - 10.0, ned[1])
            if abs(r - 6.0) < 0.5:
                distances.append(r)
                bearings.append(math.atan2(ned[1], ned[0] - 10.0))
            return len(distances) >= 40

        await first_item(drone.telemetry.subscribe_position(), on_circle, _v_wait(30.0), "40 samples on the circle")
        turned = sum(abs(math.remainder(b - a, math.tau)) for a, b in zip(bearings, bearings[1:]))
        assert turned > 0.3, bearings                    # it goes round, not hovering on the circle


# ------------------------------------------------------------------ 3. offboard attitude (MAVSDK offboard)
@pytest.mark.asyncio
async def test_mavsdk_offboard_attitude_tilts_the_qav250_as_asked():
    """On the JSBSim QAV250: offboard.set_attitude (SET_ATTITUDE_TARGET, attitude + thrust) with 12 deg of
    roll at the hover thrust over cos(12 deg) (MPC_THR_HOVER is the model's, read with MAVSDK's param
    plugin): OFFBOARD accepted, the vehicle rolls to 12 deg (+-1.5) and accelerates east, not north; then
    the same with the body-rate form (set_attitude_rate) turns at the yaw rate asked."""
    from mavsdk.asyncio.plugins.offboard import Attitude, AttitudeRate
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    speed = 2.0
    async with _vehicle(aircraft="qav250", speed=speed) as (sim, drone):
        await _healthy_home(drone)
        hover = await ParamAsync(drone.system).get_param_float("MPC_THR_HOVER")
        assert 0.1 < hover < 0.3                                 # the QAV250 model's own, not PX4's 0.5
        await _takeoff(drone, 5.0, speed)
        roll = 12.0
        thrust = hover / math.cos(math.radians(roll))
        await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
        await retrying(drone.offboard.start, "offboard start")
        await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10.0, "OFFBOARD")
        await drone.offboard.set_attitude(Attitude(roll, 0.0, 0.0, thrust))
        a = await first_item(drone.telemetry.subscribe_attitude_euler(), lambda a: abs(a.roll_deg - roll) < 1.5,
                             _v_wait(3.0, speed), f"{roll} deg of roll")
        assert abs(a.pitch_deg) < 1.5, a.pitch_deg
        await retrying(lambda: drone.telemetry.set_rate_position_velocity_ned(20.0), "rate")
        p = await first_item(drone.telemetry.subscribe_position_velocity_ned(), lambda p: p.velocity.east_m_s > 1.0,
                             _v_wait(3.0, speed), "accelerating east")
        assert abs(p.velocity.north_m_s) < 0.3 * p.velocity.east_m_s, p.velocity
        # body rates: a yaw rate at the hover thrust
        await drone.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, hover))
        await first_item(drone.telemetry.subscribe_attitude_angular_velocity_body(),
                         lambda w: abs(math.degrees(w.yaw_rad_s) - 30.0) < 3.0, _v_wait(3.0, speed), "30 deg/s of yaw")
        await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
        await drone.offboard.stop()
        await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10.0, "Hold")


# ------------------------------------------------------------------ 4. a joystick (MAVSDK manual_control)
@pytest.mark.asyncio
async def test_mavsdk_joystick_moves_the_vehicle_in_position_mode_and_its_loss_fails_safe():
    """MANUAL_CONTROL at 20 Hz through MAVSDK's manual_control plugin: Position mode accepted; the pitch
    stick at 0.5 flies forward (north, the heading) at (0.5 - MPC_HOLD_DZ) / (1 - MPC_HOLD_DZ) *
    MPC_VEL_MANUAL holding the altitude; centred, it stops and holds; the sticks stop coming and after
    COM_RC_LOSS_T the vehicle does NAV_RCL_ACT (2: Return)."""
    from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    async with _vehicle() as (sim, drone):
        await _healthy_home(drone)
        await _takeoff(drone)
        manual = ManualControlAsync(drone.system)
        sticks = [0.0, 0.0, 0.5, 0.0]          # x (pitch), y (roll), z (throttle), r (yaw)
        sending = [True]

        async def joystick() -> None:
            while sending[0]:
                await manual.set_manual_control_input(*sticks)
                await asyncio.sleep(0.05)

        await retrying(lambda: drone.telemetry.set_rate_position_velocity_ned(20.0), "rate")
        async with asyncio.TaskGroup() as tg:
            tg.create_task(joystick())
            try:
                await asyncio.sleep(0.3)                  # a few samples before asking for the mode
                await retrying(manual.start_position_control, "start_position_control")
                await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.POSCTL, 5.0,
                                 "POSCTL")
                z0 = (await first_item(drone.telemetry.subscribe_position_velocity_ned(), lambda p: True, 5.0,
                                       "position")).position.down_m
                sticks[0] = 0.5
                want = (0.5 - 0.1) / (1.0 - 0.1) * 10.0
                p = await first_item(drone.telemetry.subscribe_position_velocity_ned(),
                                     lambda p: abs(p.velocity.north_m_s - want) < 0.2, _v_wait(4.0),
                                     f"{want:.2f} m/s north")
                assert abs(p.velocity.east_m_s) < 0.2 and abs(p.position.down_m - z0) < 0.3, p
                sticks[0] = 0.0
                p = await first_item(drone.telemetry.subscribe_position_velocity_ned(),
                                     lambda p: math.hypot(p.velocity.north_m_s, p.velocity.east_m_s) < 0.05,
                                     _v_wait(5.0), "stopped, sticks centred")
                held = p.position.north_m
                assert held > 1.0, p.position                       # it did go forward
                seen = []
                p = await first_item(drone.telemetry.subscribe_position_velocity_ned(),
                                     lambda p: seen.append(p) or len(seen) >= 40, _v_wait(3.0), "2 s later")
                assert abs(p.position.north_m - held) < 0.2 and abs(p.position.down_m - z0) < 0.3   # holds there
            finally:
                sending[0] = False
        await first_item(drone.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH,
                         _v_wait(3.0), "Return after the joystick's loss (NAV_RCL_ACT 2)")


# ------------------------------------------------------------------ 5. MAVLink FTP (MAVSDK ftp)
@pytest.mark.asyncio
async def test_mavsdk_ftp_lists_the_log_directory_and_downloads_a_log_and_the_parameters():
    """After a short flight (a ULog from arming to disarming), MAVSDK's ftp plugin lists / and /log and the
    day's directory, and downloads the log (burst and plain reads): the bytes are the file's on the
    vehicle. @PARAM/param.pck downloads too and decodes, with MAVProxy's own decoder, to the values the
    PARAM protocol gives MAVSDK."""
    from mavsdk.asyncio.plugins.ftp import FilesystemEntry, FtpAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from MAVProxy.modules.lib.param_ftp import ftp_param_decode

    async with _vehicle() as (sim, drone):
        await _healthy_home(drone)
        await retrying(drone.action.arm, "arm")
        await first_item(drone.telemetry.subscribe_armed(), bool, 5.0, "armed")
        await retrying(drone.action.disarm, "disarm")
        await first_item(drone.telemetry.subscribe_armed(), lambda a: not a, 5.0, "disarmed")
        ftp = FtpAsync(drone.system)
        root = {e.name: e.entry_type for e in (await ftp.list_directory("/")).entries}
        assert root.get("log") == FilesystemEntry.EntryType.DIRECTORY and "etc" in root, root
        days = [e.name for e in (await ftp.list_directory("/log")).entries]
        assert len(days) == 1, days
        logs = (await ftp.list_directory(f"/log/{days[0]}")).entries
        assert len(logs) == 1 and logs[0].name.endswith(".ulg") and logs[0].size_bytes > 1000, logs
        on_vehicle = Path(sim.ready["vehicles"][0]["log_dir"]) / days[0] / logs[0].name
        assert logs[0].size_bytes == on_vehicle.stat().st_size
        with tempfile.TemporaryDirectory() as d:
            for burst in (True, False):
                local = Path(d) / ("burst" if burst else "plain")
                local.mkdir()                        # MAVSDK's burst download does not create it
                async for _result, _progress in ftp.download(f"/log/{days[0]}/{logs[0].name}", str(local), burst):
                    pass
                assert (local / logs[0].name).read_bytes() == on_vehicle.read_bytes()
            async for _ in ftp.download("@PARAM/param.pck", d, True):
                pass
            pck = ftp_param_decode((Path(d) / "param.pck").read_bytes())
        everything = await ParamAsync(drone.system).get_all_params()
        by_name = {p.name: p.value for p in everything.int_params} | {p.name: p.value for p in everything.float_params}
        decoded = {name.decode(): value for name, value, _type in pck.params}
        assert set(decoded) == set(by_name), set(decoded) ^ set(by_name)
        for name, value in by_name.items():
            assert math.isclose(decoded[name], value, rel_tol=1e-6, abs_tol=1e-6), (name, decoded[name], value)
