"""The estimation and sensor side of the flight log: one sampler per uORB topic, `(shim, state, t_us, memory) ->
fields` (None: PX4 would publish nothing now), values from the plant's state and the shim's models.

Sensors are perfect, on the simulator's truth, at the log's instants:

* sensor_combined: the gyro the body rates (the mean of this sample's and the previous one's), the accelerometer
  the specific force of the mean acceleration since the previous sample (velocity difference, gravity removed,
  turned into body FRD by the attitude now): a still vehicle reads (0, 0, -9.81);
* vehicle_angular_velocity: the body rates and their difference quotient since the previous sample;
* vehicle_gps_position and sensor_gps: the GNSS receiver's fix (`etasmc_sitl.shim.gnss`, GPS_RAW_INT's too);
* vehicle_air_data, sensor_baro: the altitude AMSL and ISA's pressure, temperature and density there;
* vehicle_magnetometer: a field fixed in NED, its strength and inclination those of a centred dipole (IGRF-13's
  first-order 2020 coefficients g10, g11, h11) at the local origin, its declination 0 (the attitude is the truth,
  so the field's north is true north), turned into body FRD by the attitude;
* vehicle_imu_status: no vibration (0, as the VIBRATION telemetry), the mean of the last sensor_combined;
* estimator_status: EKF2's flags for the fusion in use (`etasmc_sitl.shim.estimator`), a healthy filter's ratios;
* vehicle_visual_odometry: each fused external-vision sample as received (VehicleOdometry.msg, the frame it came
  in), once, at most at the topic's rate;
* manual_control_setpoint: the sticks (MANUAL_CONTROL), while their input counts (ManualControlSetpoint.msg:
  throttle -1..1, centre 0; data_source 2, MAVLink);
* failsafe_flags: the commander's inputs it models (FailsafeFlags.msg names), the others absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.rotations import ned_to_body
from etasmc_sitl.shim import estimator
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.gnss import gnss_fix
from etasmc_sitl.shim.log_control import ControlEstimate
from etasmc_sitl.shim.log_topics import MAX_CELLS
from etasmc_sitl.shim.plan import MissionType

GRAVITY_M_S2 = 9.80665
NAN3 = (math.nan,) * 3
# IGRF-13 (2020) first-order Gauss coefficients, nT
IGRF_G10, IGRF_G11, IGRF_H11 = -29404.8, -1450.9, 4652.5


def dipole_field_ned_gauss(lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
    """Earth's field at the surface as a centred dipole (IGRF-13 first order), declination dropped: (north,
    0, down) in gauss."""
    th, lam = math.radians(90.0 - lat_deg), math.radians(lon_deg)
    g1 = IGRF_G11 * math.cos(lam) + IGRF_H11 * math.sin(lam)
    x = -IGRF_G10 * math.sin(th) + g1 * math.cos(th)
    y = IGRF_G11 * math.sin(lam) - IGRF_H11 * math.cos(lam)
    z = -2.0 * (IGRF_G10 * math.cos(th) + g1 * math.sin(th))
    return math.hypot(x, y) * 1e-5, 0.0, z * 1e-5


def isa(alt_m: float) -> tuple[float, float, float]:
    """The International Standard Atmosphere's (pressure Pa, temperature degC, density kg/m^3) at an altitude."""
    t_k = 288.15 - 0.0065 * alt_m
    p = 101325.0 * (t_k / 288.15) ** 5.25588
    return p, t_k - 273.15, p / (287.05 * t_k)


@dataclass(slots=True)
class LogMemory:
    """What the samplers carry from one sample to the next, per flight."""

    control: ControlEstimate
    mag_ned_gauss: tuple[float, float, float]
    imu: tuple[float, tuple, tuple] | None = None          # (t_s, velocity NED, rates) of the last sensor_combined
    gyro: tuple[float, tuple] | None = None                 # (t_s, rates) of the last vehicle_angular_velocity
    mean: tuple[tuple, tuple] = field(default=(NAN3, NAN3))  # the last sensor_combined (accel, gyro)
    vision_arrival_s: float | None = None


def new_memory(shim: ShimContext, params: Any) -> LogMemory:
    lat, lon, _ = shim.origin_global()
    return LogMemory(ControlEstimate(params), dipole_field_ned_gauss(lat, lon))


def sample_attitude(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    return {"timestamp": t_us, "timestamp_sample": t_us, "q": shim.local_frame().quat_to_local(st.quat_wxyz)}


def sample_local_position(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    valid = shim.local_position_valid()
    frame = shim.local_frame()
    p, v = shim.local_position_ned_m(st), frame.vec_to_local(st.vel_ned_m_s)
    out: dict[str, Any] = {
        "timestamp": t_us, "timestamp_sample": t_us, "xy_valid": valid, "z_valid": valid, "v_xy_valid": valid,
        "v_z_valid": valid, "x": p[0], "y": p[1], "z": p[2], "vx": v[0], "vy": v[1], "vz": v[2], "z_deriv": v[2],
        "heading": frame.yaw_to_local(st.yaw_rad), "heading_good_for_control": True,
        "dist_bottom": shim.commander.height_m(st), "dist_bottom_valid": True, "dead_reckoning": False,
    }
    if shim.has_global_position():
        lat, lon, alt = shim.origin_global()
        out |= {"xy_global": True, "z_global": True, "ref_lat": lat, "ref_lon": lon, "ref_alt": alt}
    return out


def sample_global_position(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    if not shim.has_global_position():
        return None
    lat, lon, alt = shim.global_position(st)
    return {"timestamp": t_us, "timestamp_sample": t_us, "lat": lat, "lon": lon, "alt": alt}


def sample_gps(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    fix = gnss_fix(shim, st)
    if fix is None:
        return None
    vn, ve, vd = fix.vel_ned_m_s
    return {"timestamp": t_us, "timestamp_sample": t_us, "device_id": 0,           # no receiver's device id
            "latitude_deg": fix.lat_deg, "longitude_deg": fix.lon_deg, "altitude_msl_m": fix.alt_msl_m,
            "altitude_ellipsoid_m": fix.alt_msl_m, "s_variance_m_s": fix.s_variance_m_s,
            "c_variance_rad": fix.c_variance_rad, "fix_type": fix.fix_type, "eph": fix.eph_m, "epv": fix.epv_m,
            "hdop": fix.hdop, "vdop": fix.vdop, "vel_m_s": fix.ground_speed_m_s, "vel_n_m_s": vn, "vel_e_m_s": ve,
            "vel_d_m_s": vd, "cog_rad": fix.cog_rad, "vel_ned_valid": True,
            "time_utc_usec": shim.epoch_us + t_us, "satellites_used": fix.satellites_used,
            "heading": math.nan, "heading_offset": math.nan}


def sample_sensor_combined(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    t, v, w = st.time_s, st.vel_ned_m_s, st.rates_frd_rad_s
    prev = mem.imu
    mem.imu = (t, v, w)
    if prev is None or t <= prev[0]:
        dt, an, ae, ad, gyro = 0.0, 0.0, 0.0, 0.0, w
    else:
        dt = t - prev[0]
        (vn, ve, vd), (pn, pe, pd), (w0, w1, w2), (p0, p1, p2) = v, prev[1], w, prev[2]
        an, ae, ad = (vn - pn) / dt, (ve - pe) / dt, (vd - pd) / dt
        gyro = (0.5 * (w0 + p0), 0.5 * (w1 + p1), 0.5 * (w2 + p2))
    accel = ned_to_body(st.quat_wxyz, (an, ae, ad - GRAVITY_M_S2))
    mem.mean = (accel, gyro)
    dt_us = int(dt * 1e6 + 0.5)
    return {"timestamp": t_us, "gyro_rad": gyro, "gyro_integral_dt": dt_us, "accelerometer_m_s2": accel,
            "accelerometer_integral_dt": dt_us}


def sample_angular_velocity(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    t, w = st.time_s, st.rates_frd_rad_s
    prev = mem.gyro
    mem.gyro = (t, w)
    if prev is None or t <= prev[0]:
        d = (0.0, 0.0, 0.0)
    else:
        dt, (w0, w1, w2), (p0, p1, p2) = t - prev[0], w, prev[1]
        d = ((w0 - p0) / dt, (w1 - p1) / dt, (w2 - p2) / dt)
    return {"timestamp": t_us, "timestamp_sample": t_us, "xyz": w, "xyz_derivative": d}


def sample_air_data(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    alt = shim.global_position(st)[2]
    p, temp, rho = isa(alt)
    return {"timestamp": t_us, "timestamp_sample": t_us, "baro_alt_meter": alt, "baro_pressure_pa": p,
            "ambient_temperature": temp, "rho": rho}


def sample_baro(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    p, temp, _ = isa(shim.global_position(st)[2])
    return {"timestamp": t_us, "timestamp_sample": t_us, "pressure": p, "temperature": temp}


def sample_magnetometer(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    return {"timestamp": t_us, "timestamp_sample": t_us, "device_id": int(shim.params.get("CAL_MAG0_ID")),
            "magnetometer_ga": ned_to_body(st.quat_wxyz, mem.mag_ned_gauss)}


def sample_imu_status(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    params = shim.params
    return {"timestamp": t_us, "accel_device_id": int(params.get("CAL_ACC0_ID")),
            "gyro_device_id": int(params.get("CAL_GYRO0_ID")), "accel_rate_hz": 100.0, "gyro_rate_hz": 100.0,
            "accel_vibration_metric": 0.0, "gyro_vibration_metric": 0.0, "mean_accel": mem.mean[0],
            "mean_gyro": mem.mean[1]}


def sample_estimator_status(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    r, acc = estimator.TEST_RATIO, estimator.POS_ACCURACY_M
    n, _, d = mem.mag_ned_gauss
    params = shim.params
    return {"timestamp": t_us, "timestamp_sample": t_us, "gps_check_fail_flags": estimator.gps_check_fail_flags(shim),
            "control_mode_flags": estimator.control_mode_flags(shim, st),
            "pos_horiz_accuracy": acc, "pos_vert_accuracy": acc, "hdg_test_ratio": r, "vel_test_ratio": r,
            "pos_test_ratio": r, "hgt_test_ratio": r, "solution_status_flags": estimator.solution_status_flags(shim),
            "accel_device_id": int(params.get("CAL_ACC0_ID")), "gyro_device_id": int(params.get("CAL_GYRO0_ID")),
            "mag_device_id": int(params.get("CAL_MAG0_ID")), "mag_inclination_deg": math.degrees(math.atan2(d, n)),
            "mag_strength_gs": math.hypot(n, d)}


def sample_visual_odometry(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    vision = shim.vision
    s = vision.last_sample if vision.active else None
    if s is None or s.arrival_s == mem.vision_arrival_s:
        return None
    mem.vision_arrival_s = s.arrival_s
    arrival_us = int(round((s.arrival_s - shim.boot_s) * 1e6))
    delay_us = int(round(shim.params.get("EKF2_EV_DELAY") * 1e3))
    return {"timestamp": arrival_us, "timestamp_sample": arrival_us - delay_us, "pose_frame": s.pose_frame,
            "position": s.position_m, "q": s.q_wxyz, "velocity_frame": s.velocity_frame, "velocity": s.velocity_m_s,
            "angular_velocity": s.rates_rad_s, "position_variance": NAN3, "orientation_variance": NAN3,
            "velocity_variance": NAN3}


def sample_battery(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    bat = shim.battery
    n = bat.pack.cells
    return {"timestamp": t_us, "connected": True, "voltage_v": bat.voltage_v, "voltage_filtered_v": bat.voltage_v,
            "current_a": -1.0, "current_filtered_a": -1.0, "current_average_a": -1.0, "discharged_mah": -1.0,
            "remaining": bat.remaining_fraction, "scale": 1.0, "time_remaining_s": math.nan,
            "temperature": math.nan, "cell_count": n, "id": 1,
            "voltage_cell_v": (bat.cell_voltage_v,) * n + (0.0,) * (MAX_CELLS - n),
            "warning": int(bat.px4_warning)}


SOURCE_MAVLINK_0 = 2          # ManualControlSetpoint.msg data_source


def sample_manual_control(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    c = shim.commander
    if not c.manual_control_valid():
        return None
    s = c.manual.sticks
    return {"timestamp": t_us, "timestamp_sample": t_us, "valid": True, "data_source": SOURCE_MAVLINK_0,
            "roll": s.roll, "pitch": s.pitch, "yaw": s.yaw, "throttle": 2.0 * s.throttle - 1.0}


def sample_failsafe_flags(shim: ShimContext, st: VehicleState, t_us: int, mem: LogMemory) -> dict[str, Any] | None:
    c = shim.commander
    local_ok = shim.local_position_valid()
    return {"timestamp": t_us, "local_position_invalid": not local_ok, "local_velocity_invalid": not local_ok,
            "global_position_invalid": not estimator.gnss_fused(shim),
            "auto_mission_missing": not shim.plans.items[MissionType.MISSION],
            "offboard_control_signal_lost": not c.offboard_available(),
            "home_position_invalid": not shim.has_global_position(),
            "manual_control_signal_lost": not c.manual_control_valid(),
            "battery_warning": int(shim.battery.px4_warning), "geofence_breached": c.geofence_breached}
