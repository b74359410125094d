"""The flight log's PX4 topics with values, in process: a JSBSim QAV250 behind the shim flies a take-off, offboard
velocity steps and a landing; its ULog (pyulog) is checked against what the same vehicle sent over MAVLink, against
the plant's own laws re-applied to the logged inputs, and by integration (the accelerometer against the velocity).
Then the external-vision case on the kinematic vehicle, the received setpoint changes, and Flight Review's and
pyulog's needs (every topic and field Flight Review's plots read, `ulog2kml` by default)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog
from shim_bench import NAN, TICK_S, Bench, of_type

from etasmc_sitl.plant import make_vehicle
from etasmc_sitl.plant.inner_loop import attitude_control, attitude_gains
from etasmc_sitl.shim import FlightMode, Px4Shim
from etasmc_sitl.shim.estimator import (CS_BARO_HGT, CS_EV_HGT, CS_EV_POS, CS_EV_YAW, CS_GNSS_POS, CS_GNSS_VEL,
                                        CS_GPS_HGT, CS_IN_AIR, CS_MAG_3D)
from etasmc_sitl.shim.log_control import QUAD_X
from etasmc_sitl.shim.log_topics import LOG_RATES_HZ, SETPOINT_CHANGES

A = mavlink.MAV_RESULT_ACCEPTED
STEPS = ((1.0, 0.0, 0.0), (0.0, 1.0, -0.3), (1.0, 0.0, 0.0), (-0.5, -0.5, 0.2))   # the third repeats the first
REPEATS = 20                                  # each sent 20 times at 20 Hz (MAVSDK's repetition): 1 s


class JsbsimBench(Bench):
    """shim_bench's byte-level bench around a JSBSim QAV250 that logs."""

    def __init__(self, log_dir: Path, params: dict | None = None) -> None:
        super().__init__(params=params, log_dir=log_dir)
        self.shim.close()
        self.vehicle = make_vehicle("qav250")
        self.shim = Px4Shim(self.vehicle, sysid=1, params=params, log_dir=log_dir)


def _flight(b: Bench) -> list[float]:
    """Arm, take off to 2 m, the velocity STEPS in Offboard, land until disarmed; the vehicle times (s since boot)
    at which each new setpoint arrived."""
    arrivals = []
    b.set_param("MIS_TAKEOFF_ALT", 2.0)
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7).result == A
    b.run_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == FlightMode.AUTO_LOITER.custom_mode,
                20.0, "Hold after take-off")
    b.run(1.0)
    for k, v in enumerate(STEPS):
        for r in range(REPEATS):
            if r == 0:
                arrivals.append(b.shim.time_since_boot_s())
            b.velocity(*v)
            if k == 0 and r == 0:
                assert b.set_mode(FlightMode.OFFBOARD) == A
            b.run(0.05)
    assert b.command(mavlink.MAV_CMD_NAV_LAND, *[NAN] * 7).result == A
    for _ in range(3000):
        b.run(TICK_S)
        if not b.shim.armed:
            return arrivals
    raise AssertionError("not disarmed 30 s after Land")


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    b = JsbsimBench(tmp_path_factory.mktemp("jsbsim-log") / "logs")
    try:
        arrivals = _flight(b)
    finally:
        b.shim.close()
    (log,) = b.shim.flight_log.logs()
    return b, ULog(str(log.path)), log.path, arrivals


def _data(ulog: ULog, topic: str, instance: int = 0) -> dict[str, np.ndarray]:
    return ulog.get_dataset(topic, instance).data


def _vec(d: dict, name: str, n: int = 3) -> np.ndarray:
    return np.stack([d[f"{name}[{i}]"].astype(float) for i in range(n)], axis=1)


def _at(d: dict, t_us: np.ndarray) -> np.ndarray:
    """Indices of the samples of `d` at exactly the timestamps `t_us` (which must all be there)."""
    idx = np.searchsorted(d["timestamp"], t_us)
    assert (d["timestamp"][np.clip(idx, 0, len(d["timestamp"]) - 1)] == t_us).all()
    return idx


# ------------------------------------------------------------------ setpoints received
def test_each_setpoint_change_received_is_logged_once_at_its_arrival(flown):
    b, ulog, _, arrivals = flown
    ch = _data(ulog, "trajectory_setpoint", SETPOINT_CHANGES)
    # four steps, the third equal to the first but not to the one before it: four changes, 80 setpoints received
    np.testing.assert_array_equal(ch["timestamp"], np.round(np.array(arrivals) * 1e6).astype(np.uint64))
    np.testing.assert_allclose(_vec(ch, "velocity"), np.array(STEPS), atol=1e-6)
    assert np.isnan(_vec(ch, "position")).all()
    assert b.shim.flight_log.setpoint_changes == len(STEPS) and b.shim.counters.setpoints == len(STEPS) * REPEATS
    assert "instance 1" in ulog.msg_info_dict["trajectory_setpoint_1"]
    # PX4's own sampling of the same topic, instance 0, is still there at its 5 Hz
    sampled = _data(ulog, "trajectory_setpoint")
    assert abs(len(sampled["timestamp"]) - len(STEPS) * REPEATS * 0.05 * LOG_RATES_HZ["trajectory_setpoint"]) <= 2


def test_a_setpoint_received_before_arming_and_repeated_after_is_no_change(tmp_path):
    b = Bench(log_dir=tmp_path / "logs")
    try:
        b.run(0.5)
        b.velocity(0.0, 0.0, 0.0)
        assert b.set_mode(FlightMode.OFFBOARD) == A
        assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A
        for v in ((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -1.0)):
            b.velocity(*v)
            b.run(0.1)
        assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == A      # forced disarm
        b.run(0.02)
    finally:
        b.shim.close()
    (log,) = b.shim.flight_log.logs()
    ch = _data(ULog(str(log.path)), "trajectory_setpoint", SETPOINT_CHANGES)
    np.testing.assert_allclose(_vec(ch, "velocity"), [(0.0, 0.0, -1.0)])      # only the climb is a change


# ------------------------------------------------------------------ sensors and estimator
def test_gps_topics_are_the_fix_the_vehicle_sent_as_gps_raw_int(flown):
    b, ulog, _, _ = flown
    assert ulog.msg_info_dict["ver_data_format"] == 2
    gps = _data(ulog, "vehicle_gps_position")
    sent = {m.time_usec: m for m in of_type(b.inbox, "GPS_RAW_INT")}
    both = [(i, sent[int(t)]) for i, t in enumerate(gps["timestamp"]) if int(t) in sent]
    assert len(both) > 20
    for i, m in both:
        assert (gps["fix_type"][i], gps["satellites_used"][i]) == (m.fix_type, m.satellites_visible) == (3, 12)
        assert round(gps["latitude_deg"][i] * 1e7) == m.lat and round(gps["longitude_deg"][i] * 1e7) == m.lon
        assert round(gps["altitude_msl_m"][i] * 1e3) == m.alt and round(gps["hdop"][i] * 100) == m.eph
    t = gps["timestamp"].astype(np.int64)
    assert abs(len(_data(ulog, "sensor_gps")["timestamp"]) - (t[-1] - t[0]) / 1e6) <= 2       # 1 Hz
    np.testing.assert_array_equal(gps["time_utc_usec"], gps["timestamp"] + b.shim.epoch_us)


def test_the_accelerometer_integrates_to_the_logged_velocity(flown):
    """Cross-check of two topics: the specific force of sensor_combined, turned into NED by vehicle_attitude and
    gravity added back, integrated over the flight, is the change of vehicle_local_position's velocity."""
    b, ulog, _, _ = flown
    sc, att, lp = _data(ulog, "sensor_combined"), _data(ulog, "vehicle_attitude"), _data(ulog, "vehicle_local_position")
    t = sc["timestamp"].astype(np.int64)
    acc = _vec(sc, "accelerometer_m_s2")
    q = _vec(att, "q", 4)
    ta = att["timestamp"].astype(np.int64)                          # the attitude nearest each sample (20 Hz)
    qi = np.clip(np.searchsorted(ta, t), 1, len(ta) - 1)
    qi -= (t - ta[qi - 1]) < (ta[qi] - t)
    w, x, y, z = q[qi].T
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]).transpose(2, 0, 1)
    a_ned = np.einsum("kij,kj->ki", rot, acc) + (0.0, 0.0, 9.80665)
    dv = np.cumsum(a_ned[1:] * (np.diff(t) / 1e6)[:, None], axis=0)       # each sample: the mean since the one before
    vel = np.stack([lp[k] for k in ("vx", "vy", "vz")], axis=1).astype(float)
    li = _at(lp, lp["timestamp"][(lp["timestamp"] > t[0]) & (lp["timestamp"] <= t[-1])])
    at = np.searchsorted(t, lp["timestamp"][li].astype(np.int64)) - 1
    np.testing.assert_allclose(dv[at], vel[li] - vel[0], atol=0.05)     # the attitude is up to 25 ms off
    assert np.ptp(vel[:, 2]) > 1.0                                        # it did climb and descend
    # standing still after landing, waiting for the auto-disarm: -g on the body z axis
    np.testing.assert_allclose(acc[-50], (0.0, 0.0, -9.80665), atol=0.05)
    # the gyro is the mean of the body rates w now and 10 ms before; vehicle_angular_velocity has w every 20 ms. So
    # the rates 10 ms before an angular-velocity sample, 2 gyro(t) - w(t), are also 2 gyro(t - 10 ms) - w(t - 20 ms)
    av = _data(ulog, "vehicle_angular_velocity")
    tw, w = av["timestamp"].astype(np.int64), _vec(av, "xyz")
    ok = np.flatnonzero(np.diff(tw) == 20_000) + 1
    gyro = _vec(sc, "gyro_rad")
    mid_from_now = 2 * gyro[_at(sc, tw[ok])] - w[ok]
    mid_from_before = 2 * gyro[_at(sc, tw[ok] - 10_000)] - w[ok - 1]
    assert len(ok) > 500
    np.testing.assert_allclose(mid_from_now, mid_from_before, atol=1e-5)
    assert np.abs(w).max() > 0.1


def test_estimator_status_says_gnss_is_fused(flown):
    _, ulog, _, _ = flown
    es = _data(ulog, "estimator_status")
    flags = es["control_mode_flags"].astype(np.int64)
    for bit in (CS_GNSS_POS, CS_GNSS_VEL, CS_GPS_HGT):
        assert (flags >> bit & 1).all(), bit
    for bit in (CS_EV_POS, CS_EV_HGT, CS_EV_YAW, CS_BARO_HGT):
        assert not (flags >> bit & 1).any(), bit
    assert (flags >> CS_IN_AIR & 1).any() and (flags >> CS_MAG_3D & 1).any()
    assert (es["solution_status_flags"] & mavlink.ESTIMATOR_POS_HORIZ_ABS).all()
    assert not es["gps_check_fail_flags"].any()


# ------------------------------------------------------------------ the controller side
def test_rates_setpoint_is_the_plants_attitude_law_of_the_logged_attitude(flown):
    """Cross-check: PX4's attitude law (the plant's own) applied to the logged attitude and attitude setpoint at
    the same instants gives the logged vehicle_rates_setpoint."""
    b, ulog, _, _ = flown
    att, sp, rates = (_data(ulog, n) for n in ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint"))
    gains = attitude_gains({n: b.shim.params.get(n) for n in b.shim.params.names})
    t = np.intersect1d(np.intersect1d(att["timestamp"], sp["timestamp"]), rates["timestamp"])
    assert len(t) > 100
    q, qd = _vec(att, "q", 4)[_at(att, t)], _vec(sp, "q_d", 4)[_at(sp, t)]
    want = np.array([attitude_control(tuple(a), tuple(d), 0.0, gains) for a, d in zip(q, qd)])
    got = np.stack([rates[k][_at(rates, t)] for k in ("roll", "pitch", "yaw")], axis=1)
    np.testing.assert_allclose(got, want, atol=1e-3)
    assert np.abs(got).max() > 0.05                                      # the steps made it turn


def test_motors_mix_back_to_the_collective_and_the_torque(flown):
    """actuator_motors is the quad-X mix of vehicle_thrust_setpoint and vehicle_torque_setpoint: where no motor
    saturates, the unit-geometry effectiveness gives them back; actuator_outputs is the same as PWM."""
    _, ulog, _, _ = flown
    mot, thr, tq, out = (_data(ulog, n) for n in ("actuator_motors", "vehicle_thrust_setpoint",
                                                  "vehicle_torque_setpoint", "actuator_outputs"))
    u = _vec(mot, "control", 4)
    flying = np.isfinite(u).all(axis=1) & (u > 1e-3).all(axis=1) & (u < 1 - 1e-3).all(axis=1)
    t = mot["timestamp"][flying]
    effectiveness = np.linalg.inv(np.array(QUAD_X))            # rows: collective, roll, pitch, yaw per motor thrusts
    back = u[flying] @ effectiveness.T
    np.testing.assert_allclose(back[:, 0] / 4.0, -thr["xyz[2]"][_at(thr, t)], atol=1e-5)
    torque = _vec(tq, "xyz")[_at(tq, t)]
    unsaturated = (np.abs(torque) < 0.999).all(axis=1)
    np.testing.assert_allclose(back[unsaturated, 1:], torque[unsaturated], atol=1e-5)
    assert np.ptp(u[flying], axis=1).max() > 0.01                    # the four outputs differ in the manoeuvres
    pwm = _vec(out, "output", 4)
    np.testing.assert_allclose(pwm[_at(out, t)], 1000.0 + 1000.0 * u[flying], atol=1e-3)
    assert (pwm[-1] == 900.0).all() and np.isnan(u[-1]).all()         # the disarmed sample: stopped
    assert set(out["noutputs"]) == {4}


def test_the_parameters_flight_review_reads_are_in_the_log(flown):
    b, ulog, _, _ = flown
    p = ulog.initial_parameters
    assert p["MAV_TYPE"] == 2 and p["SYS_AUTOSTART"] == 4052
    assert set(b.shim.params.names) <= set(p)


# ------------------------------------------------------------------ external vision
def test_in_the_mocap_room_the_log_has_vision_and_no_gnss(tmp_path):
    from test_external_vision import EV, Mocap

    b = Bench(params={**EV, "EKF2_EV_CTRL": 11}, log_dir=tmp_path / "logs")       # positions and yaw from vision
    try:
        feed = Mocap(b)
        b.run(1.5, every_tick=feed)
        b.velocity(0.0, 0.0, -0.5)
        assert b.set_mode(FlightMode.OFFBOARD) == A
        assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A

        def tick() -> None:
            feed()
            b.velocity(0.0, 0.0, -0.5)
        b.run(2.0, every_tick=tick)
        assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == A
        b.run(0.02)
    finally:
        b.shim.close()
    (log,) = b.shim.flight_log.logs()
    ulog = ULog(str(log.path))
    names = {d.name for d in ulog.data_list}
    assert not names & {"vehicle_gps_position", "sensor_gps", "vehicle_global_position"}
    vo = _data(ulog, "vehicle_visual_odometry")
    # every third tick a pose (33 Hz): each one logged once, at its arrival, in the room frame
    assert abs(len(vo["timestamp"]) - 2.0 * 100 / 3) <= 2 and (np.diff(vo["timestamp"].astype(np.int64)) > 0).all()
    lp = _data(ulog, "vehicle_local_position")
    np.testing.assert_allclose(_vec(vo, "position")[-1], (lp["x"][-1], lp["y"][-1], lp["z"][-1]), atol=0.05)
    assert set(vo["pose_frame"]) == {1} and np.isnan(_vec(vo, "velocity")).all()      # VISION_POSITION_ESTIMATE
    flags = _data(ulog, "estimator_status")["control_mode_flags"].astype(np.int64)
    for bit in (CS_EV_POS, CS_EV_HGT, CS_EV_YAW):
        assert (flags >> bit & 1).all(), bit
    for bit in (CS_GNSS_POS, CS_GNSS_VEL, CS_GPS_HGT, CS_BARO_HGT, CS_MAG_3D):
        assert not (flags >> bit & 1).any(), bit


# ------------------------------------------------------------------ Flight Review and pyulog
# What Flight Review's plots read, topic -> fields, for a multicopter log of PX4 >= 1.14 (ver_data_format 2, dynamic
# control allocation: actuator_motors logged). From github.com/PX4/flight_review, app/plot_app:
# configured_plots.py generate_plots (each DataPlot's dataset and add_graph fields; roll/pitch/yaw are added from q by
# pyulog's PX4ULog.add_roll_pitch_yaw, main.py), helper.py (ActuatorControls: vehicle_thrust_setpoint and
# vehicle_torque_setpoint; get_lat_lon_alt_deg), leaflet.py (the map), plotted_tables.py (the info table:
# vehicle_gps_position time_utc_usec, vehicle_local_position validity, battery_status current_a) and
# pid_analysis_plots.py. Topics a PX4 log has only with hardware this simulation does not model are not listed:
# cpuload, esc_status, distance_sensor, airspeed, tecs_status, system_power, the FIFO and ground-truth topics,
# manual_control_setpoint (only with stick input), vehicle_angular_acceleration (not in PX4's default set).
FLIGHT_REVIEW_READS = {
    "vehicle_local_position": ("x", "y", "z", "vx", "vy", "vz", "dist_bottom", "dist_bottom_valid", "xy_valid",
                               "z_valid", "v_xy_valid", "v_z_valid"),
    "vehicle_local_position_setpoint": ("x", "y", "z", "vx", "vy", "vz"),
    "vehicle_gps_position": ("latitude_deg", "longitude_deg", "altitude_msl_m", "fix_type", "eph", "epv", "hdop",
                             "vdop", "s_variance_m_s", "satellites_used", "noise_per_ms", "jamming_indicator",
                             "time_utc_usec", "vel_m_s"),
    "vehicle_global_position": ("alt",),
    "vehicle_air_data": ("baro_alt_meter",),
    "vehicle_attitude": ("q[0]", "q[1]", "q[2]", "q[3]"),
    "vehicle_attitude_setpoint": ("q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]", "yaw_sp_move_rate"),
    "vehicle_angular_velocity": ("xyz[0]", "xyz[1]", "xyz[2]"),
    "vehicle_rates_setpoint": ("roll", "pitch", "yaw"),
    "vehicle_torque_setpoint": ("xyz[0]", "xyz[1]", "xyz[2]"),
    "vehicle_thrust_setpoint": ("xyz[0]", "xyz[1]", "xyz[2]"),
    "actuator_motors": tuple(f"control[{i}]" for i in range(4)),
    "actuator_outputs": ("noutputs", *(f"output[{i}]" for i in range(4))),
    "sensor_combined": ("accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]", "gyro_rad[0]",
                        "gyro_rad[1]", "gyro_rad[2]"),
    "vehicle_magnetometer": ("magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"),
    "vehicle_imu_status": ("accel_vibration_metric",),
    "sensor_baro": ("temperature",),
    "battery_status": ("voltage_v", "current_a", "discharged_mah", "remaining", "temperature"),
    "estimator_status": ("health_flags", "timeout_flags", "time_slip"),
    "vehicle_status": ("nav_state", "failsafe", "failsafe_and_user_took_over", "is_vtol"),
    "failsafe_flags": (),
}
FLIGHT_REVIEW_PARAMS = ("MAV_TYPE", "SYS_AUTOSTART")


def test_the_log_has_every_topic_and_field_flight_reviews_plots_read(flown):
    _, ulog, _, _ = flown
    missing = {topic: sorted(set(fields) - set(_data(ulog, topic)))
               for topic, fields in FLIGHT_REVIEW_READS.items()
               if not any(d.name == topic and d.multi_id == 0 for d in ulog.data_list)
               or set(fields) - set(_data(ulog, topic))}
    assert not missing, missing
    assert set(FLIGHT_REVIEW_PARAMS) <= set(ulog.initial_parameters)
    # the map: a GNSS track with a 3-D fix
    assert (_data(ulog, "vehicle_gps_position")["fix_type"] > 2).all()


def test_pyulogs_tools_read_the_log_and_ulog2kml_draws_its_track(flown, tmp_path):
    _, _, path, _ = flown
    bindir = Path(sys.executable).parent
    for tool, args in (("ulog_info", []), ("ulog_messages", []), ("ulog_params", []),
                       ("ulog2csv", ["-o", str(tmp_path)]), ("ulog2kml", ["-o", str(tmp_path / "track.kml")])):
        proc = subprocess.run([str(bindir / tool), str(path), *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, (tool, proc.stderr[-2000:])
    kml = (tmp_path / "track.kml").read_text()
    coords = [c for block in kml.split("<coordinates>")[1:] for c in block.split("</coordinates>")[0].split()]
    assert len(coords) > 50                                               # the GNSS track (by default)
    lon, lat, _alt = map(float, coords[0].split(","))
    assert lat == pytest.approx(47.397742, abs=1e-3) and lon == pytest.approx(8.545594, abs=1e-3)
    assert (tmp_path / f"{path.stem}_trajectory_setpoint_1.csv").is_file()


def test_the_rate_law_is_re_run_every_20_ms_whoever_asks(monkeypatch):
    """The torque's integrators step by the rate law's 20 ms: a 20 Hz topic asking between two 50 Hz instants gets
    the last evaluation, not a new one (which would integrate 20 ms over 10)."""
    from etasmc_sitl.shim.log_control import ControlEstimate

    from types import SimpleNamespace

    c = ControlEstimate({})
    calls = []
    monkeypatch.setattr(c, "_evaluate", lambda shim, st: calls.append(st.time_s))
    for t_us in (0, 10_000, 20_000, 30_000, 40_000, 50_000, 60_000):
        c.at(None, SimpleNamespace(armed=True, time_s=t_us), t_us)
    assert calls == [0, 20_000, 40_000, 60_000]
    c.at(None, SimpleNamespace(armed=False, time_s=70_000), 70_000)     # disarmed: at once (the log's last sample)
    assert calls[-1] == 70_000
