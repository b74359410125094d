"""Telemetry's content: one encoder per message PX4 sends, in `ENCODERS` (beside the receiver's table of
message handlers).

As PX4's one class per stream (`src/modules/mavlink/streams/`), each encoder is a function
`(shim, state) -> message | None`: it reads one vehicle snapshot and the shim's commander, battery and
frames, and builds a pymavlink message object, which the shim packs, or None when PX4 would send
nothing (no global position in external-vision mode: no GLOBAL_POSITION_INT, GPS_RAW_INT,
HOME_POSITION, GPS_GLOBAL_ORIGIN; no valid local position: no LOCAL_POSITION_NED, ODOMETRY). When each
is sent is `etasmc_sitl.shim.streams.StreamScheduler`'s business.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.rotations import ned_to_body
from etasmc_sitl.shim.commander import Sensor
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim import messages as msgs
from etasmc_sitl.shim.estimator import POS_ACCURACY_M, TEST_RATIO, solution_status_flags
from etasmc_sitl.shim.ftp import GENERAL_METADATA_CRC, GENERAL_METADATA_URI
from etasmc_sitl.shim.gnss import FIX_3D, gnss_fix
from etasmc_sitl.shim.messages import MAVLINK_MSG_ID_PROTOCOL_VERSION, protocol_version_message
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.plan import MissionType

PX4_VERSION = (1, 15, 0)         # reported in AUTOPILOT_VERSION (firmware type: release)
_PRESENT = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
SENSOR_STATUS_BIT = {
    Sensor.GYRO: mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    Sensor.ACCEL: mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    Sensor.MAG: mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG,
    Sensor.BARO: mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    Sensor.GPS: mavlink.MAV_SYS_STATUS_SENSOR_GPS,
}
# what PX4 advertises (mavlink_main.cpp, Mavlink::get_capabilities) of what this vehicle implements:
# missions of both item forms and the fence and rally plans, MAVLink FTP, attitude and local setpoints
_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_FTP | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


_STICK_MODES = (FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL, FlightMode.POSCTL)
_M = mavlink.MAVLink(None)      # message construction only (its *_encode methods hold no state); the shim packs
def _i16(x: float) -> int:
    return int(max(-32767, min(32767, round(x))))


def _i32(x: float) -> int:
    """A millimetre or 1e-7 degree field: saturated at int32's range (a home set 2000 km up overflows it)."""
    return int(max(-2_147_483_647, min(2_147_483_647, round(x))))


def _boot_ms(shim: ShimContext, st: VehicleState) -> int:
    return int(shim.time_since_boot_s(st) * 1000.0) & 0xFFFFFFFF


def _usec(shim: ShimContext, st: VehicleState) -> int:
    return int(shim.time_since_boot_s(st) * 1e6)


def heartbeat(mode: FlightMode, st: VehicleState) -> Any:
    """HEARTBEAT for `mode` and the arming state of `st` (QUADROTOR, PX4, PX4's custom mode)."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if st.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode.is_auto or mode is FlightMode.OFFBOARD:
        base |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                 | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    elif mode in _STICK_MODES:           # PX4: flag_control_manual_enabled, and the attitude controlled
        base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
    return _M.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, mode.custom_mode, status)


def _heartbeat(shim: ShimContext, st: VehicleState) -> Any:
    return heartbeat(shim.mode, st)


def _sys_status(shim: ShimContext, st: VehicleState) -> Any:
    # in external-vision mode (MAVSDK: global position ok = GPS bit present, enabled and healthy; local
    # position ok = that, or VISION_POSITION's) the GPS is not used and the vision position is
    commander, bat = shim.commander, shim.battery
    present = _PRESENT
    if shim.vision_mode:
        present = (present & ~mavlink.MAV_SYS_STATUS_SENSOR_GPS)
        if shim.vision.horizontal:
            present |= mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    health = present
    for s in commander.failed:
        health &= ~SENSOR_STATUS_BIT[s]
    if not shim.local_position_valid():
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    if bat.warning:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    if not commander.healthy() or commander.position_failures():
        health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    return _M.sys_status_encode(present, present, health, 200, int(round(bat.voltage_v * 1000.0)), -1,
                                int(round(bat.remaining_fraction * 100.0)), 0, 0, 0, 0, 0, 0)


def _battery_status(shim: ShimContext, st: VehicleState) -> Any:
    # as PX4 SITL: no current sensor (-1), no temperature (INT16_MAX), one voltage per cell
    bat = shim.battery
    cells = [int(round(bat.cell_voltage_v * 1000.0))] * bat.pack.cells
    voltages = cells + [0xFFFF] * (10 - len(cells))
    return _M.battery_status_encode(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 0x7FFF, voltages, -1, -1, -1,
        int(round(bat.remaining_fraction * 100.0)), 0, bat.charge_state.value)


def _protocol_version(shim: ShimContext, st: VehicleState) -> Any:
    return protocol_version_message()


def _extended_sys_state(shim: ShimContext, st: VehicleState) -> Any:
    return _M.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, shim.commander.landed_state(st).value)


def _attitude(shim: ShimContext, st: VehicleState) -> Any:
    # the yaw in the local frame (the vision frame's with EKF2_EV_CTRL bit 3)
    r = st.rates_frd_rad_s
    yaw = shim.local_frame().yaw_to_local(st.yaw_rad)
    return _M.attitude_encode(_boot_ms(shim, st), st.roll_rad, st.pitch_rad, yaw, r[0], r[1], r[2])


def _attitude_quaternion(shim: ShimContext, st: VehicleState) -> Any:
    q, r = shim.local_frame().quat_to_local(st.quat_wxyz), st.rates_frd_rad_s
    return _M.attitude_quaternion_encode(_boot_ms(shim, st), q[0], q[1], q[2], q[3], r[0], r[1], r[2])


def _local_position_ned(shim: ShimContext, st: VehicleState) -> Any:
    if not shim.local_position_valid():
        return None
    p, v = shim.local_position_ned_m(st), shim.local_frame().vec_to_local(st.vel_ned_m_s)
    return _M.local_position_ned_encode(_boot_ms(shim, st), p[0], p[1], p[2], v[0], v[1], v[2])


def _vfr_hud(shim: ShimContext, st: VehicleState) -> Any:
    # no airspeed sensor: airspeed = groundspeed; heading deg; throttle %; altitude AMSL (without a
    # global position: the local altitude, -z); climb up
    alt = shim.global_position(st)[2] if shim.has_global_position() else -shim.local_position_ned_m(st)[2]
    v = st.vel_ned_m_s
    speed = math.hypot(v[0], v[1])
    heading = int(round(math.degrees(shim.local_frame().yaw_to_local(st.yaw_rad)))) % 360
    throttle = int(round(100.0 * shim.throttle_fraction(st)))
    return _M.vfr_hud_encode(speed, speed, heading, throttle, alt, -v[2])


def _global_position_int(shim: ShimContext, st: VehicleState) -> Any:
    if not shim.has_global_position():
        return None
    lat, lon, alt = shim.global_position(st)
    v = st.vel_ned_m_s
    hdg = int(round(math.degrees(st.yaw_rad) * 100.0)) % 36000
    return _M.global_position_int_encode(
        _boot_ms(shim, st), int(round(lat * 1e7)), int(round(lon * 1e7)), _i32(alt * 1000.0),
        _i32(shim.commander.height_m(st) * 1000.0), _i16(v[0] * 100.0), _i16(v[1] * 100.0),
        _i16(v[2] * 100.0), hdg)


def _gps_raw_int(shim: ShimContext, st: VehicleState) -> Any:
    # the receiver's fix (shim.gnss, the flight log's vehicle_gps_position too); none in the mocap room
    fix = gnss_fix(shim, st)
    if fix is None:
        return None
    speed = int(min(fix.ground_speed_m_s * 100.0, 65534))
    cog = int(round(math.degrees(fix.cog_rad) * 100.0)) % 36000
    return _M.gps_raw_int_encode(
        _usec(shim, st), mavlink.GPS_FIX_TYPE_3D_FIX if fix.fix_type == FIX_3D else mavlink.GPS_FIX_TYPE_NO_FIX,
        int(round(fix.lat_deg * 1e7)), int(round(fix.lon_deg * 1e7)), _i32(fix.alt_msl_m * 1000.0),
        int(round(fix.hdop * 100.0)), int(round(fix.vdop * 100.0)), speed, cog, fix.satellites_used)


def _home_position(shim: ShimContext, st: VehicleState) -> Any:
    if not shim.has_global_position():     # PX4 streams HOME_POSITION only with a global home (valid_hpos)
        return None
    lat, lon, alt = shim.home_global()
    return _M.home_position_encode(
        int(round(lat * 1e7)), int(round(lon * 1e7)), _i32(alt * 1000.0),
        0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, _usec(shim, st))


def _gps_global_origin(shim: ShimContext, st: VehicleState) -> Any:
    if not shim.has_global_position():     # no EKF origin without GNSS (or SET_GPS_GLOBAL_ORIGIN)
        return None
    lat, lon, alt = shim.origin_global()
    return _M.gps_global_origin_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), _i32(alt * 1000.0),
                                       _usec(shim, st))


def _altitude(shim: ShimContext, st: VehicleState) -> Any:
    alt = shim.global_position(st)[2] if shim.has_global_position() else math.nan
    h = shim.commander.height_m(st)
    return _M.altitude_encode(_usec(shim, st), alt, alt, -shim.local_position_ned_m(st)[2], h, math.nan, h)


def _odometry(shim: ShimContext, st: VehicleState) -> Any:
    # as PX4: pose in the local NED frame, velocity in the body FRD frame
    if not shim.local_position_valid():
        return None
    frame = shim.local_frame()
    p, q, r = shim.local_position_ned_m(st), frame.quat_to_local(st.quat_wxyz), st.rates_frd_rad_s
    vb = ned_to_body(st.quat_wxyz, st.vel_ned_m_s)
    nan21 = [math.nan] * 21
    return _M.odometry_encode(_usec(shim, st), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                              p[0], p[1], p[2], q, vb[0], vb[1], vb[2], r[0], r[1], r[2],
                              nan21, nan21, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def _system_time(shim: ShimContext, st: VehicleState) -> Any:
    # the vehicle's clock as UNIX time (it runs at the speed factor, as PX4 SITL's does)
    return _M.system_time_encode(shim.epoch_us + _usec(shim, st), _boot_ms(shim, st))


def _autopilot_version(shim: ShimContext, st: VehicleState) -> Any:
    major, minor, patch = PX4_VERSION
    sw = (major << 24) | (minor << 16) | (patch << 8) | 255
    return _M.autopilot_version_encode(_CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                       0x5349544C00 + shim.sysid)


def _attitude_target(shim: ShimContext, st: VehicleState) -> Any:
    # the attitude loop's setpoint and the collective thrust asked for (PX4's vehicle_attitude_setpoint);
    # the body-rate setpoint is not reported (type_mask: rates ignored)
    q = st.attitude_sp_wxyz
    if q is None:
        return None
    thrust = st.thrust_sp_fraction if math.isfinite(st.thrust_sp_fraction) else 0.0
    return _M.attitude_target_encode(_boot_ms(shim, st), 7, shim.local_frame().quat_to_local(q), 0.0, 0.0, 0.0,
                                     min(max(thrust, 0.0), 1.0))


_NAN3 = (math.nan,) * 3


def _position_target_local_ned(shim: ShimContext, st: VehicleState) -> Any:
    # what the position controller is given, local NED; NaN (and its type_mask bit) where not controlled
    sp = shim.commander.position_target()
    if sp is None or not shim.local_position_valid():
        return None
    frame = shim.local_frame()
    pos = frame.to_local(tuple(0.0 if math.isnan(c) else c for c in sp.pos_ned_m)) if sp.pos_ned_m else _NAN3
    if sp.pos_ned_m is not None:
        pos = tuple(math.nan if math.isnan(c) else v for c, v in zip(sp.pos_ned_m, pos))
    vel = frame.vec_to_local(sp.vel_ned_m_s) if sp.vel_ned_m_s is not None else _NAN3
    yaw = frame.yaw_to_local(sp.yaw_rad) if sp.yaw_rad is not None else math.nan
    yaw_rate = sp.yaw_rate_rad_s if sp.yaw_rate_rad_s is not None else math.nan
    mask = (0b111 << 6)                                       # no acceleration setpoints
    mask |= sum(1 << i for i in range(3) if math.isnan(pos[i]))
    mask |= sum(1 << (3 + i) for i in range(3) if math.isnan(vel[i]))
    mask |= (1 << 10 if math.isnan(yaw) else 0) | (1 << 11 if math.isnan(yaw_rate) else 0)
    return _M.position_target_local_ned_encode(_boot_ms(shim, st), mavlink.MAV_FRAME_LOCAL_NED, mask, *pos, *vel,
                                               math.nan, math.nan, math.nan, yaw, yaw_rate)


def _estimator_status(shim: ShimContext, st: VehicleState) -> Any:
    # EKF2's solution flags for what this vehicle's estimate provides (shim.estimator: the flight log's
    # estimator_status too); the test ratios and accuracies are those of a healthy filter
    r, acc = TEST_RATIO, POS_ACCURACY_M
    return _M.estimator_status_encode(_usec(shim, st), solution_status_flags(shim), r, r, r, r, 0.0, 0.0, acc, acc)


def _vibration(shim: ShimContext, st: VehicleState) -> Any:
    # no vibration model: a perfectly balanced airframe (m/s^2), no clipping
    return _M.vibration_encode(_usec(shim, st), 0.0, 0.0, 0.0, 0, 0, 0)


PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000     # PX4's PWM_MAIN_DISn, _MINn, _MAXn defaults


def _servo_output_raw(shim: ShimContext, st: VehicleState) -> Any:
    # the four motors: the collective thrust as PWM (the plant reports no per-motor command)
    u = shim.throttle_fraction(st)
    pwm = int(round(PWM_MIN + u * (PWM_MAX - PWM_MIN))) if st.armed else PWM_DISARMED
    return _M.servo_output_raw_encode(_usec(shim, st) & 0xFFFFFFFF, 0, *([pwm] * 4), *([0] * 12))


def _rc_channels(shim: ShimContext, st: VehicleState) -> Any:
    # no RC receiver: no channels (UINT16_MAX: unused), RSSI 0 (PX4's with no RC input)
    return _M.rc_channels_encode(_boot_ms(shim, st), 0, *([0xFFFF] * 18), 0)


# MAV_STANDARD_MODE of PX4's modes (src/modules/commander/ModeUtil/standard_modes.hpp)
STANDARD_MODE = {FlightMode.POSCTL: 1, FlightMode.ORBIT: 2, FlightMode.ALTCTL: 4, FlightMode.AUTO_RTL: 5,
                 FlightMode.AUTO_MISSION: 6, FlightMode.AUTO_LAND: 7, FlightMode.AUTO_TAKEOFF: 8}
# the modes this vehicle can be switched to (name, mode, properties), AVAILABLE_MODES in PX4's order and words
AVAILABLE = ((FlightMode.MANUAL, "Manual"), (FlightMode.STABILIZED, "Stabilized"), (FlightMode.ALTCTL, "Altitude"),
             (FlightMode.POSCTL, "Position"), (FlightMode.AUTO_MISSION, "Mission"), (FlightMode.AUTO_LOITER, "Hold"),
             (FlightMode.AUTO_RTL, "Return"), (FlightMode.AUTO_TAKEOFF, "Takeoff"), (FlightMode.AUTO_LAND, "Land"),
             (FlightMode.OFFBOARD, "Offboard"), (FlightMode.ORBIT, "Orbit"))


def available_modes() -> list[tuple[FlightMode, str, int]]:
    """(mode, name, MAV_MODE_PROPERTY) of each mode AVAILABLE_MODES lists (Orbit: by its command only)."""
    return [(m, name, 2 if m is FlightMode.ORBIT else 0) for m, name in AVAILABLE]


def available_modes_message(index: int, count: int, mode: FlightMode, name: str, properties: int) -> Any:
    return msgs.available_modes_message(count, index, STANDARD_MODE.get(mode, 0), mode.custom_mode, properties,
                                        name.encode())


def _current_mode(shim: ShimContext, st: VehicleState) -> Any:
    mode = shim.mode
    return msgs.current_mode_message(STANDARD_MODE.get(mode, 0), mode.custom_mode, mode.custom_mode)


def _mission_current(shim: ShimContext, st: VehicleState) -> Any:
    # the current item, the mission's size and state, and whether it flies now (1) or is suspended (2)
    nav = shim.navigator
    total = shim.plans.count(MissionType.MISSION)
    in_mission = shim.mode is FlightMode.AUTO_MISSION
    seq = min(nav.current_seq, max(total - 1, 0))
    return _M.mission_current_encode(seq, total, int(nav.mission_state(in_mission)), 1 if in_mission else 2)


def _utc_us(shim: ShimContext, vehicle_s: float | None) -> int:
    return 0 if vehicle_s is None else shim.epoch_us + int((vehicle_s - shim.boot_s) * 1e6)


def _flight_information(shim: ShimContext, st: VehicleState) -> Any:
    c = shim.commander
    armed_s = c.armed_at_s if st.armed else None
    return _M.flight_information_encode(_boot_ms(shim, st), _utc_us(shim, armed_s), _utc_us(shim, c.takeoff_at_s),
                                        c.flight_count, 0)


def _storage_information(shim: ShimContext, st: VehicleState) -> Any:
    # the log directory's file system (MiB), as PX4 reports its SD card
    log = shim.flight_log
    if log is None:
        return _M.storage_information_encode(_boot_ms(shim, st), 1, 1, mavlink.STORAGE_STATUS_NOT_SUPPORTED,
                                             0, 0, 0, math.nan, math.nan, mavlink.STORAGE_TYPE_SD, b"", 0)
    try:
        usage = shutil.disk_usage(log.directory if log.directory.exists() else log.directory.parent)
        total, free = usage.total / 2 ** 20, usage.free / 2 ** 20
    except OSError:
        total = free = 0.0
    return _M.storage_information_encode(_boot_ms(shim, st), 1, 1, mavlink.STORAGE_STATUS_READY, total,
                                         total - free, free, math.nan, math.nan, mavlink.STORAGE_TYPE_SD,
                                         b"microSD", mavlink.STORAGE_USAGE_FLAG_SET | mavlink.STORAGE_USAGE_FLAG_LOGS)


def _component_metadata(shim: ShimContext, st: VehicleState) -> Any:
    return msgs.MAVLink_component_metadata_message(_boot_ms(shim, st), GENERAL_METADATA_CRC, GENERAL_METADATA_URI)


def _component_information(shim: ShimContext, st: VehicleState) -> Any:
    return msgs.MAVLink_component_information_message(_boot_ms(shim, st), GENERAL_METADATA_CRC, GENERAL_METADATA_URI)


ENCODERS: dict[int, Callable[[ShimContext, VehicleState], Any | None]] = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: _estimator_status,
    mavlink.MAVLINK_MSG_ID_VIBRATION: _vibration,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _servo_output_raw,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: _rc_channels,
    msgs.MAVLINK_MSG_ID_CURRENT_MODE: _current_mode,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION: _flight_information,
    mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION: _storage_information,
    msgs.MAVLINK_MSG_ID_COMPONENT_METADATA: _component_metadata,
    msgs.MAVLINK_MSG_ID_COMPONENT_INFORMATION: _component_information,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
    MAVLINK_MSG_ID_PROTOCOL_VERSION: _protocol_version,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: _altitude,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: _odometry,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
}
