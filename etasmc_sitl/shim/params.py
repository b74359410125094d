"""The table of parameters the PARAM protocol serves, the commander's own definitions, and PX4's wire encoding.

Every definition is a `etasmc_sitl.plant.params.ParamSpec`: one type and one definition per parameter for
the whole simulator (MIS_TAKEOFF_ALT, the navigator's and the plant's guidance's, is the plant's entry).
The server that fills the table and answers PARAM_* messages is `etasmc_sitl.shim.param_server`.

PX4 transports an INT32 parameter in PARAM_VALUE/PARAM_SET's float field by copying its four bytes
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not by converting the number; REAL32 is a float.

A value is never clamped: one out of its range, not finite, not whole for an INT32, or sent with another
MAV_PARAM_TYPE than the parameter's, is refused with a ConfigError and the parameter keeps its value.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
from etasmc_sitl.plant.params import ParamSpec, ParamType, unknown_parameter

MAV_PARAM_TYPE = {ParamType.INT32: mavlink.MAV_PARAM_TYPE_INT32, ParamType.REAL32: mavlink.MAV_PARAM_TYPE_REAL32}
R, I = ParamType.REAL32, ParamType.INT32

# Parameters the shim itself implements (commander / navigator side of PX4), and MIS_TAKEOFF_ALT,
# which the plant's guidance shares: its one definition is the plant's.
SHIM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", R, 1.0, 0.0, 60.0, "s", "offboard loss timeout (vehicle time)"),
    ParamSpec("COM_OBL_RC_ACT", I, 5, 0, 7, "", "offboard loss action: 4 Land, 5 Hold (0-2 -> Hold without RC)"),
    ParamSpec("COM_DISARM_LAND", R, 2.0, -1.0, 20.0, "s", "auto-disarm after landing (<= 0 off)"),
    ParamSpec("COM_DISARM_PRFLT", R, 10.0, -1.0, 20.0, "s", "auto-disarm if no takeoff after arming (<= 0 off)"),
    PLANT_PARAMS["MIS_TAKEOFF_ALT"],
    ParamSpec("SYS_FAILURE_EN", I, 0, 0, 1, "", "enable MAV_CMD_INJECT_FAILURE"),
    ParamSpec("NAV_MC_ALT_RAD", R, 0.05, 0.01, 5.0, "m", "takeoff complete this close to its altitude (PX4 default 0.8)"),
    # PX4 SITL's battery simulator (src/modules/simulation/battery_simulator/battery_simulator_params.c)
    ParamSpec("SIM_BAT_DRAIN", R, 60.0, 1.0, 86400.0, "s", "simulated battery: full to empty while armed"),
    ParamSpec("SIM_BAT_MIN_PCT", R, 50.0, 0.0, 100.0, "%", "simulated battery: lowest state of charge"),
    # EKF2's aiding sources (etasmc_sitl.shim.vision), PX4's names, types, defaults and ranges:
    # src/modules/ekf2/params_external_vision.yaml, params_gnss.yaml, module.yaml (PX4-Autopilot)
    ParamSpec("EKF2_EV_CTRL", I, 0, 0, 15, "", "external vision aiding bits: 1 hor. pos, 2 vert. pos, 4 vel, 8 yaw"),
    ParamSpec("EKF2_EV_DELAY", R, 0.0, 0.0, 300.0, "ms", "external vision delay relative to IMU measurements"),
    ParamSpec("EKF2_GPS_CTRL", I, 7, 0, 15, "", "GNSS aiding bits: 1 lon/lat, 2 alt, 4 vel, 8 dual-antenna heading"),
    ParamSpec("EKF2_HGT_REF", I, 1, 0, 3, "", "height reference: 0 baro, 1 GNSS, 2 range, 3 vision"),
    ParamSpec("EKF2_NOAID_TOUT", I, 5_000_000, 500_000, 10_000_000, "us",
              "maximum inertial dead-reckoning time, then the horizontal position is invalid"),
)

# What QGroundControl reads at connection to set up its vehicle pages (airframe, sensors, power, radio, safety),
# PX4's names, types, defaults and ranges: src/modules/commander/commander_params.c, src/lib/systemlib/
# system_params.c, src/modules/mavlink/mavlink_params.yaml, src/lib/battery/module.yaml, src/modules/sensors/
# sensor_params*.c, and PX4 SITL's own values (ROMFS/px4fmu_common/init.d-posix/rcS: the simulated sensors'
# device ids, BAT1_N_CELLS 4). The calibration ids say "calibrated" to QGroundControl, as on PX4 SITL.
SERVICE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("SYS_AUTOSTART", I, 4052, 0, 9_999_999, "", "airframe: 4052 Holybro QAV250 (the paper's UAV)"),
    ParamSpec("SYS_AUTOCONFIG", I, 0, 0, 2, "", "reset parameters to the airframe's at boot (0 keep)"),
    ParamSpec("SYS_HITL", I, 0, -1, 1, "", "hardware in the loop: 0 disabled (SITL)"),
    ParamSpec("MAV_TYPE", I, mavlink.MAV_TYPE_QUADROTOR, 0, 22, "", "MAVLink airframe type: 2 quadrotor"),
    ParamSpec("CAL_ACC0_ID", I, 1310988, -2_147_483_648, 2_147_483_647, "", "accelerometer 0 device id (SITL)"),
    ParamSpec("CAL_GYRO0_ID", I, 1310988, -2_147_483_648, 2_147_483_647, "", "gyroscope 0 device id (SITL)"),
    ParamSpec("CAL_MAG0_ID", I, 197388, -2_147_483_648, 2_147_483_647, "", "magnetometer 0 device id (SITL)"),
    ParamSpec("SENS_BOARD_ROT", I, 0, -1, 40, "", "board rotation (0 none)"),
    # the battery (shim.battery): BAT1_N_CELLS, BAT1_V_CHARGED and BAT1_V_EMPTY set the simulated pack
    ParamSpec("BAT1_N_CELLS", I, 4, 1, 10, "", "battery cells in series (PX4 SITL: 4)"),
    ParamSpec("BAT1_V_CHARGED", R, 4.05, 3.0, 5.0, "V", "full cell voltage"),
    ParamSpec("BAT1_V_EMPTY", R, 3.6, 2.5, 4.5, "V", "empty cell voltage"),
    ParamSpec("BAT1_CAPACITY", R, -1.0, -1.0, 100_000.0, "mAh", "capacity (-1 unknown: no current sensor)"),
    ParamSpec("BAT1_SOURCE", I, 0, -1, 2, "", "battery measurement source: 0 power module"),
    # stick input (shim.manual_control) and its loss failsafe
    ParamSpec("COM_RC_IN_MODE", I, 3, 0, 4, "", "stick input: 0 RC only, 1 joystick only, 2 RC and joystick with "
              "fallback, 3 RC or joystick keep first, 4 disabled"),
    ParamSpec("COM_RC_LOSS_T", R, 0.5, 0.0, 35.0, "s", "manual control loss time-out (vehicle time)"),
    ParamSpec("NAV_RCL_ACT", I, 2, 0, 6, "", "manual control loss action: 0 none, 1 Hold, 2 Return, 3 Land, "
              "5 terminate (disarm here), 6 disarm"),
    ParamSpec("COM_RCL_EXCEPT", I, 0, 0, 31, "", "modes without manual control loss failsafe: bit 0 Mission, "
              "1 Hold, 2 Offboard"),
    ParamSpec("MPC_VEL_MANUAL", R, 10.0, 3.0, 20.0, "m/s", "Position mode: horizontal speed at full stick"),
    ParamSpec("MPC_MAN_TILT_MAX", R, 35.0, 0.0, 90.0, "deg", "Altitude/Manual mode: tilt at full stick"),
    ParamSpec("MPC_MAN_Y_MAX", R, 150.0, 0.0, 400.0, "deg/s", "yaw rate at full yaw stick"),
    ParamSpec("MPC_HOLD_DZ", R, 0.1, 0.0, 1.0, "", "stick dead zone in Position and Altitude mode"),
    ParamSpec("MPC_MANTHR_MIN", R, 0.08, 0.0, 1.0, "fraction", "Manual mode's thrust at zero throttle"),
    # the navigator (shim.navigator): missions, go-to, orbit, Return (src/modules/navigator/*_params.*,
    # src/modules/mc_pos_control/multicopter_autonomous_params.c)
    ParamSpec("NAV_ACC_RAD", R, 10.0, 0.05, 200.0, "m", "waypoint acceptance radius when an item gives none"),
    ParamSpec("MPC_XY_CRUISE", R, 5.0, 3.0, 20.0, "m/s", "horizontal speed in auto modes"),
    ParamSpec("MPC_Z_V_AUTO_UP", R, 3.0, 0.5, 8.0, "m/s", "climb rate in auto modes"),
    ParamSpec("MPC_Z_V_AUTO_DN", R, 1.5, 0.5, 4.0, "m/s", "descent rate in auto modes"),
    ParamSpec("MPC_ACC_HOR", R, 3.0, 2.0, 15.0, "m/s^2", "horizontal acceleration in auto modes"),
    ParamSpec("MC_ORBIT_RAD_MAX", R, 1000.0, 1.0, 10_000.0, "m", "largest orbit radius accepted"),
    ParamSpec("RTL_RETURN_ALT", R, 60.0, 0.0, 150.0, "m", "Return: climb to this height above home first"),
    ParamSpec("RTL_DESCEND_ALT", R, 30.0, 2.0, 100.0, "m", "Return: descend to this height at the destination"),
    ParamSpec("RTL_LAND_DELAY", R, 0.0, -1.0, 300.0, "s", "Return: hover this long before landing (-1: forever)"),
    # the geofence (shim.geofence): src/modules/navigator/geofence_params.c
    ParamSpec("GF_ACTION", I, 2, 0, 5, "", "geofence breach action: 0 none, 1 warning, 2 Hold, 3 Return, "
              "4 terminate (disarm here), 5 Land"),
    ParamSpec("GF_MAX_HOR_DIST", R, 0.0, 0.0, 10_000.0, "m", "largest horizontal distance from home (0 off)"),
    ParamSpec("GF_MAX_VER_DIST", R, 0.0, 0.0, 1000.0, "m", "largest height above home (0 off)"),
)
SHIM_PARAMS = SHIM_PARAMS + SERVICE_PARAMS


def float_bytes_from_int(value: int) -> float:
    """INT32 -> the float whose four bytes are the int's (PX4 bytewise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def int_from_float_bytes(value: float) -> int:
    """Inverse of float_bytes_from_int."""
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


class ParamTable:
    """An ordered table of parameters with their current values. Index order is insertion order."""

    def __init__(self, specs: tuple[ParamSpec, ...] | list[ParamSpec]) -> None:
        self._specs: dict[str, ParamSpec] = {}
        for spec in specs:
            if spec.name in self._specs:
                raise ConfigError(f"parameter {spec.name} defined twice")
            self._specs[spec.name] = spec
        self._names = list(self._specs)
        self._values: dict[str, float] = {s.name: s.default for s in self._specs.values()}

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __len__(self) -> int:
        return len(self._names)

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def get(self, name: str) -> float:
        return self._values[name]

    def check(self, name: str, value: float) -> float:
        """The value as it would be stored; raises ConfigError (name, value, accepted range) when refused."""
        spec = self._specs.get(name)
        if spec is None:
            raise unknown_parameter(name, self._names)
        return spec.check(value)

    def set(self, name: str, value: float) -> float:
        """Store a value (never clamped: see `check`, which raises for anything refused); returns it."""
        v = self.check(name, value)
        self._values[name] = v
        return v

    def wire_value(self, name: str) -> float:
        """The value as the PARAM_VALUE float field carries it."""
        spec = self._specs[name]
        v = self._values[name]
        return float_bytes_from_int(int(v)) if spec.type is ParamType.INT32 else v

    def from_wire(self, name: str, raw: float, param_type: int | None = None) -> float:
        """A PARAM_SET float field -> the number it means for this parameter. `param_type` is the
        message's MAV_PARAM_TYPE: another type than the parameter's is refused (ConfigError), as PX4 does."""
        spec = self._specs.get(name)
        if spec is None:
            raise unknown_parameter(name, self._names)
        want = MAV_PARAM_TYPE[spec.type]
        if param_type is not None and int(param_type) != want:
            raise ConfigError(f"parameter {name} is {spec.type.name} (MAV_PARAM_TYPE {want}), "
                              f"PARAM_SET sent MAV_PARAM_TYPE {param_type}; accepted: {spec.accepted}")
        if spec.type is ParamType.INT32:
            try:
                return float(int_from_float_bytes(raw))
            except (OverflowError, struct.error, TypeError, ValueError):
                raise ConfigError(f"parameter {name}: {raw!r} is not a 32-bit float carrying an INT32; "
                                  f"accepted: {spec.accepted}") from None
        return float(raw)


def vehicle_param_spec(name: str, value: float) -> ParamSpec:
    """The spec serving one of the vehicle's parameters: its definition in the plant's table, with the
    vehicle's current value as the default, else a REAL32 without limits. A value outside the
    documented range is a ConfigError (never clamped to another value)."""
    spec = PLANT_PARAMS.get(name)
    v = float(value)
    if spec is None:
        if not math.isfinite(v):
            raise ConfigError(f"vehicle parameter {name} = {v!r}; accepted a finite number")
        return ParamSpec(name, ParamType.REAL32, v)
    try:
        spec.check(v)
    except ConfigError:
        raise ConfigError(f"vehicle parameter {name} = {v!r} is outside its documented range; accepted "
                          f"{spec.accepted} (etasmc_sitl.plant.params)") from None
    return ParamSpec(name, spec.type, v, spec.min_value, spec.max_value, spec.unit, spec.description)
