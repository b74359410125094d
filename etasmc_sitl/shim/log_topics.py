"""What the vehicle's flight log holds: PX4's uORB topics by their names, fields and types, and the rate PX4's
logger gives each by default. No values here (`log_samplers`, `log_control`), no files (`flight_log`).

Topics and rates: PX4-Autopilot `src/modules/logger/logged_topics.cpp`, `LoggedTopics::add_default_topics()`
(SDLOG_PROFILE's default set, a multicopter's): `add_topic(name, interval_ms)`, a rate of 1000 / interval Hz,
no interval = every publication. The board's rates, not the SITL block's (`CONFIG_ARCH_BOARD_PX4_SITL` logs
attitude and positions at every publication): this vehicle stands in for a Pixhawk. Fields: the uORB message
definitions, PX4-Autopilot `msg/*.msg` (`msg/versioned/*.msg` for the versioned ones), in their order; each
topic here has the fields this simulation can fill (and every field Flight Review's plots read), a ULog being
self-describing. Every `timestamp` is microseconds since the vehicle's boot.

    topic (msg file)                       Hz   interval in logged_topics.cpp
    vehicle_attitude (VehicleAttitude)     20   50 ms
    vehicle_attitude_setpoint (..Setpoint) 20   50 ms
    vehicle_rates_setpoint                 50   20 ms
    vehicle_angular_velocity               50   20 ms
    vehicle_thrust_setpoint                50   20 ms  (add_topic_multi, instance 0)
    vehicle_torque_setpoint                50   20 ms  (add_topic_multi, instance 0)
    sensor_combined                       100   every publication: PX4 publishes it at IMU_INTEG_RATE; this
                                                vehicle's IMU publishes once per 10 ms update
    vehicle_local_position                 10   100 ms
    vehicle_local_position_setpoint        10   100 ms
    vehicle_gps_position (SensorGps)       10   100 ms
    actuator_outputs                       10   100 ms (add_optional_topic_multi)
    actuator_motors                        10   100 ms
    vehicle_global_position                 5   200 ms
    manual_control_setpoint                 5   200 ms; published only while stick input (MANUAL_CONTROL)
                                                counts, as PX4's manual_control module
    trajectory_setpoint                     5   200 ms; instance 1: every change received (see below)
    battery_status                          5   200 ms (add_topic_multi)
    estimator_status                        5   200 ms (add_optional_topic_multi)
    vehicle_air_data                        5   200 ms
    vehicle_magnetometer                    5   200 ms (add_optional_topic_multi: 500 ms; the 200 ms add_topic
                                                comes first and the later call sets the interval: 2 Hz)
    vehicle_status                          2   every publication: commander publishes at 2 Hz and on a change
    failsafe_flags                          2   every publication: commander's, as vehicle_status
    input_rc                                2   500 ms; published only when an RC frame is decoded
                                                (src/drivers/rc_input/RCInput.cpp): no RC, no sample
    sensor_gps                              1   1000 ms (add_topic_multi)
    sensor_baro                             1   1000 ms (add_topic_multi)
    vehicle_imu_status                      1   1000 ms (add_topic_multi)
    vehicle_visual_odometry                33   30 ms, SDLOG_PROFILE's vision-and-avoidance set (not the
                                                default): logged while external-vision samples arrive

`trajectory_setpoint` instance 0 is PX4's: the offboard setpoint sampled at 5 Hz while in Offboard. Instance 1
(`SETPOINT_CHANGES`) is this simulator's addition: one sample for each offboard setpoint received that differs
from the one before it, stamped with its arrival on the vehicle's clock, so that a log holds every setpoint
change the vehicle received (MAVSDK repeats an unchanged setpoint at 20 Hz; a change is one of the law's events)
and not only those the 5 Hz sampling happens to catch. The logger's info message `trajectory_setpoint_1` says so
in the file itself.
"""

from __future__ import annotations

from etasmc_sitl.shim.ulog import Field, Format

U64, U32, U16, U8, I32, I8 = "uint64_t", "uint32_t", "uint16_t", "uint8_t", "int32_t", "int8_t"
F32, F64, BOOL = "float", "double", "bool"
MAX_OUTPUTS = 16            # ActuatorOutputs.msg NUM_ACTUATOR_OUTPUTS
MAX_MOTORS = 12             # ActuatorMotors.msg NUM_CONTROLS
MAX_CELLS = 14
RC_CHANNELS = 18            # InputRc.msg RC_INPUT_MAX_CHANNELS
SETPOINT_CHANGES = 1        # trajectory_setpoint's instance of received changes
SETPOINT_CHANGES_INFO = ("trajectory_setpoint_1",
                         "trajectory_setpoint instance 1: one sample per offboard setpoint received that differs "
                         "from the previous one, stamped at its arrival (etasmc_sitl); instance 0 is PX4's 5 Hz")


def _fmt(name: str, *fields: tuple) -> Format:
    return Format(name, (Field(U64, "timestamp"), *(Field(*f) for f in fields)))


_GPS = ((U64, "timestamp_sample"), (U32, "device_id"), (F64, "latitude_deg"), (F64, "longitude_deg"),
        (F64, "altitude_msl_m"), (F64, "altitude_ellipsoid_m"), (F32, "s_variance_m_s"), (F32, "c_variance_rad"),
        (U8, "fix_type"), (F32, "eph"), (F32, "epv"), (F32, "hdop"), (F32, "vdop"), (I32, "noise_per_ms"),
        (U16, "automatic_gain_control"), (U8, "jamming_state"), (I32, "jamming_indicator"), (U8, "spoofing_state"),
        (F32, "vel_m_s"), (F32, "vel_n_m_s"), (F32, "vel_e_m_s"), (F32, "vel_d_m_s"), (F32, "cog_rad"),
        (BOOL, "vel_ned_valid"), (I32, "timestamp_time_relative"), (U64, "time_utc_usec"), (U8, "satellites_used"),
        (F32, "heading"), (F32, "heading_offset"), (F32, "heading_accuracy"))
_TRAJECTORY = ((F32, "position", 3), (F32, "velocity", 3), (F32, "acceleration", 3), (F32, "jerk", 3),
               (F32, "yaw"), (F32, "yawspeed"))
_XYZ = ((U64, "timestamp_sample"), (F32, "xyz", 3))

TOPICS: tuple[Format, ...] = (
    _fmt("vehicle_attitude", (U64, "timestamp_sample"), (F32, "q", 4), (F32, "delta_q_reset", 4),
         (U8, "quat_reset_counter")),
    _fmt("vehicle_local_position", (U64, "timestamp_sample"), (BOOL, "xy_valid"), (BOOL, "z_valid"),
         (BOOL, "v_xy_valid"), (BOOL, "v_z_valid"), (F32, "x"), (F32, "y"), (F32, "z"), (F32, "vx"), (F32, "vy"),
         (F32, "vz"), (F32, "z_deriv"), (F32, "heading"), (BOOL, "heading_good_for_control"), (BOOL, "xy_global"),
         (BOOL, "z_global"), (U64, "ref_timestamp"), (F64, "ref_lat"), (F64, "ref_lon"), (F32, "ref_alt"),
         (F32, "dist_bottom"), (BOOL, "dist_bottom_valid"), (BOOL, "dead_reckoning")),
    _fmt("vehicle_global_position", (U64, "timestamp_sample"), (F64, "lat"), (F64, "lon"), (F32, "alt"),
         (BOOL, "dead_reckoning")),
    _fmt("vehicle_status", (U64, "armed_time"), (U64, "takeoff_time"), (U8, "arming_state"),
         (U8, "latest_arming_reason"), (U8, "latest_disarming_reason"), (U64, "nav_state_timestamp"),
         (U8, "nav_state_user_intention"), (U8, "nav_state"), (BOOL, "failsafe"),
         (BOOL, "failsafe_and_user_took_over"), (U8, "vehicle_type"), (BOOL, "is_vtol"), (U8, "system_type"),
         (U8, "system_id"), (U8, "component_id"), (BOOL, "pre_flight_checks_pass")),
    _fmt("trajectory_setpoint", *_TRAJECTORY),
    _fmt("vehicle_local_position_setpoint", (F32, "x"), (F32, "y"), (F32, "z"), (F32, "yaw"), (F32, "yawspeed"),
         (F32, "vx"), (F32, "vy"), (F32, "vz"), (F32, "acceleration", 3), (F32, "jerk", 3), (F32, "thrust", 3)),
    _fmt("vehicle_attitude_setpoint", (F32, "yaw_sp_move_rate"), (F32, "q_d", 4), (F32, "thrust_body", 3),
         (BOOL, "reset_integral"), (BOOL, "fw_control_yaw_wheel")),
    _fmt("vehicle_rates_setpoint", (F32, "roll"), (F32, "pitch"), (F32, "yaw"), (F32, "thrust_body", 3),
         (BOOL, "reset_integral")),
    _fmt("vehicle_angular_velocity", (U64, "timestamp_sample"), (F32, "xyz", 3), (F32, "xyz_derivative", 3)),
    _fmt("vehicle_thrust_setpoint", *_XYZ),
    _fmt("vehicle_torque_setpoint", *_XYZ),
    _fmt("actuator_motors", (U64, "timestamp_sample"), (U16, "reversible_flags"), (F32, "control", MAX_MOTORS)),
    _fmt("actuator_outputs", (U32, "noutputs"), (F32, "output", MAX_OUTPUTS)),
    _fmt("sensor_combined", (F32, "gyro_rad", 3), (U32, "gyro_integral_dt"), (I32, "accelerometer_timestamp_relative"),
         (F32, "accelerometer_m_s2", 3), (U32, "accelerometer_integral_dt"), (U8, "accelerometer_clipping"),
         (U8, "gyro_clipping"), (U8, "accel_calibration_count"), (U8, "gyro_calibration_count")),
    _fmt("vehicle_gps_position", *_GPS),
    _fmt("sensor_gps", *_GPS),
    _fmt("vehicle_air_data", (U64, "timestamp_sample"), (U32, "baro_device_id"), (F32, "baro_alt_meter"),
         (F32, "baro_pressure_pa"), (F32, "ambient_temperature"), (U8, "temperature_source"), (F32, "rho"),
         (U8, "calibration_count")),
    _fmt("vehicle_magnetometer", (U64, "timestamp_sample"), (U32, "device_id"), (F32, "magnetometer_ga", 3),
         (U8, "calibration_count")),
    _fmt("sensor_baro", (U64, "timestamp_sample"), (U32, "device_id"), (F32, "pressure"), (F32, "temperature"),
         (U32, "error_count")),
    _fmt("vehicle_imu_status", (U32, "accel_device_id"), (U32, "gyro_device_id"), (F32, "accel_rate_hz"),
         (F32, "gyro_rate_hz"), (F32, "accel_vibration_metric"), (F32, "gyro_vibration_metric"),
         (F32, "mean_accel", 3), (F32, "mean_gyro", 3)),
    _fmt("estimator_status", (U64, "timestamp_sample"), (F32, "output_tracking_error", 3),
         (U16, "gps_check_fail_flags"), (U64, "control_mode_flags"), (U32, "filter_fault_flags"),
         (F32, "pos_horiz_accuracy"), (F32, "pos_vert_accuracy"), (F32, "hdg_test_ratio"), (F32, "vel_test_ratio"),
         (F32, "pos_test_ratio"), (F32, "hgt_test_ratio"), (F32, "tas_test_ratio"), (F32, "hagl_test_ratio"),
         (F32, "beta_test_ratio"), (U16, "solution_status_flags"), (U8, "reset_count_vel_ne"),
         (U8, "reset_count_vel_d"), (U8, "reset_count_pos_ne"), (U8, "reset_count_pod_d"), (U8, "reset_count_quat"),
         (F32, "time_slip"), (U32, "accel_device_id"), (U32, "gyro_device_id"), (U32, "baro_device_id"),
         (U32, "mag_device_id"), (U8, "health_flags"), (U8, "timeout_flags"), (F32, "mag_inclination_deg"),
         (F32, "mag_strength_gs")),
    _fmt("vehicle_visual_odometry", (U64, "timestamp_sample"), (U8, "pose_frame"), (F32, "position", 3),
         (F32, "q", 4), (U8, "velocity_frame"), (F32, "velocity", 3), (F32, "angular_velocity", 3),
         (F32, "position_variance", 3), (F32, "orientation_variance", 3), (F32, "velocity_variance", 3),
         (U8, "reset_counter"), (I8, "quality")),
    _fmt("battery_status", (BOOL, "connected"), (F32, "voltage_v"), (F32, "voltage_filtered_v"), (F32, "current_a"),
         (F32, "current_filtered_a"), (F32, "current_average_a"), (F32, "discharged_mah"), (F32, "remaining"),
         (F32, "scale"), (F32, "time_remaining_s"), (F32, "temperature"), (U8, "cell_count"), (U8, "source"),
         (U8, "priority"), (U16, "capacity"), (U8, "id"), (F32, "voltage_cell_v", MAX_CELLS), (U8, "warning")),
    _fmt("failsafe_flags", (BOOL, "angular_velocity_invalid"), (BOOL, "attitude_invalid"),
         (BOOL, "local_altitude_invalid"), (BOOL, "local_position_invalid"), (BOOL, "local_velocity_invalid"),
         (BOOL, "global_position_invalid"), (BOOL, "auto_mission_missing"), (BOOL, "offboard_control_signal_lost"),
         (BOOL, "home_position_invalid"), (BOOL, "manual_control_signal_lost"), (U8, "battery_warning"),
         (BOOL, "geofence_breached")),
    _fmt("manual_control_setpoint", (U64, "timestamp_sample"), (BOOL, "valid"), (U8, "data_source"),
         (F32, "roll"), (F32, "pitch"), (F32, "yaw"), (F32, "throttle"), (F32, "flaps"), (F32, "aux1"), (F32, "aux2"),
         (F32, "aux3"), (F32, "aux4"), (F32, "aux5"), (F32, "aux6"), (BOOL, "sticks_moving")),
    _fmt("input_rc", (U64, "timestamp_last_signal"), (U8, "channel_count"), (I32, "rssi"), (BOOL, "rc_failsafe"),
         (BOOL, "rc_lost"), (U16, "rc_lost_frame_count"), (U16, "rc_total_frame_count"), (U16, "rc_ppm_frame_length"),
         (U16, "rc_frame_rate"), (U8, "input_source"), (U16, "values", RC_CHANNELS), (I8, "link_quality"),
         (F32, "rssi_dbm"), (I8, "link_snr")),
)

LOG_RATES_HZ: dict[str, float] = {
    "vehicle_attitude": 20.0, "vehicle_attitude_setpoint": 20.0, "vehicle_rates_setpoint": 50.0,
    "vehicle_angular_velocity": 50.0, "vehicle_thrust_setpoint": 50.0, "vehicle_torque_setpoint": 50.0,
    "sensor_combined": 100.0, "vehicle_local_position": 10.0, "vehicle_local_position_setpoint": 10.0,
    "vehicle_gps_position": 10.0, "actuator_outputs": 10.0, "actuator_motors": 10.0, "vehicle_global_position": 5.0,
    "manual_control_setpoint": 5.0,
    "trajectory_setpoint": 5.0, "battery_status": 5.0, "estimator_status": 5.0, "vehicle_air_data": 5.0,
    "vehicle_magnetometer": 2.0, "vehicle_status": 2.0, "failsafe_flags": 2.0, "input_rc": 2.0, "sensor_gps": 1.0,
    "sensor_baro": 1.0, "vehicle_imu_status": 1.0, "vehicle_visual_odometry": 1000.0 / 30.0,
}
