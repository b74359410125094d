"""The inner loop's parameters, named after PX4's, with defaults and ranges.

The MAVLink shim serves PX4's PARAM protocol from `PARAMS` and a vehicle's `params` /
`set_param`. Names, meanings and units follow PX4's multicopter controllers (mc_pos_control,
mc_att_control, mc_rate_control) with two deliberate differences, both written in `unit`:

* Rate-loop gains (MC_*RATE_P/I/D) are in physical units, angular acceleration per rate error
  ((rad/s^2)/(rad/s) = 1/s for P), because our mixer works in newtons and newton-metres through
  the airframe's inertia. PX4's are normalized torque per rate error; the numbers differ.
* The hover thrust is known from the model (PX4 estimates it online, MPC_THR_HOVER), so the
  velocity loop's acceleration maps to thrust exactly as in PX4 with a perfect estimate.

Defaults are tuned for the QAV250 model; `AIRFRAME_DEFAULTS` holds per-airframe departures
(JSBSim's F450 has 60 ms motors and needs softer rate gains). PX4's stock values are noted
where ours differ: the velocity loop is stiffer than PX4's stock 1.8/0.4/0.2 so that a 2 m/s
step reaches 90 % within 1 s, as the project's acceptance asks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from etasmc_sitl.errors import ConfigError


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: PX4 name, default, inclusive range, unit and meaning."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    is_int: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min) and math.isfinite(self.max) and self.min <= self.max):
            raise ConfigError(f"parameter {self.name}: bad range [{self.min}, {self.max}]")
        if not self.min <= self.default <= self.max:
            raise ConfigError(f"parameter {self.name}: default {self.default} outside [{self.min}, {self.max}]")


def _p(name: str, default: float, lo: float, hi: float, unit: str, description: str, is_int: bool = False) -> ParamSpec:
    return ParamSpec(name, default, lo, hi, unit, description, is_int)


_SPECS = (
    # position and velocity loop (mc_pos_control)
    _p("MPC_XY_P", 0.95, 0.0, 5.0, "1/s", "horizontal position gain (PX4 default 0.95)"),
    _p("MPC_Z_P", 1.0, 0.0, 5.0, "1/s", "vertical position gain (PX4 default 1.0)"),
    _p("MPC_XY_VEL_P_ACC", 3.0, 0.0, 20.0, "(m/s^2)/(m/s)", "horizontal velocity P (PX4 default 1.8)"),
    _p("MPC_XY_VEL_I_ACC", 1.8, 0.0, 60.0, "(m/s^2)/m", "horizontal velocity I (PX4 default 0.4)"),
    _p("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "(m/s^2)/(m/s^2)", "horizontal velocity D (PX4 default 0.2)"),
    _p("MPC_Z_VEL_P_ACC", 5.0, 0.0, 30.0, "(m/s^2)/(m/s)", "vertical velocity P (PX4 default 4.0)"),
    _p("MPC_Z_VEL_I_ACC", 3.0, 0.0, 60.0, "(m/s^2)/m", "vertical velocity I (PX4 default 2.0)"),
    _p("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "(m/s^2)/(m/s^2)", "vertical velocity D (PX4 default 0.0)"),
    _p("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "horizontal velocity limit (PX4 default 12)"),
    _p("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "climb rate limit (PX4 default 3)"),
    _p("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "descent rate limit (PX4 default 1.5)"),
    _p("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "tilt limit in the air (PX4 default 45)"),
    _p("MPC_THR_MIN", 0.08, 0.05, 0.5, "fraction", "minimum collective thrust, of the maximum (PX4 default 0.12)"),
    _p("MPC_THR_MAX", 1.0, 0.2, 1.0, "fraction", "maximum collective thrust, of the maximum (PX4 default 1.0)"),
    _p("MPC_TKO_SPEED", 1.5, 0.3, 5.0, "m/s", "takeoff climb rate (PX4 default 1.5)"),
    _p("MPC_LAND_SPEED", 0.7, 0.2, 2.0, "m/s", "landing descent rate (PX4 default 0.7)"),
    _p("MPC_YAWRAUTO_MAX", 45.0, 0.0, 360.0, "deg/s", "yaw rate limit in auto and offboard (PX4 default 45)"),
    _p("MIS_TAKEOFF_ALT", 2.5, 0.1, 100.0, "m", "takeoff altitude when none is given (PX4 default 2.5)"),
    # attitude loop (mc_att_control)
    _p("MC_ROLL_P", 8.0, 0.0, 20.0, "1/s", "roll attitude gain (PX4 default 6.5)"),
    _p("MC_PITCH_P", 8.0, 0.0, 20.0, "1/s", "pitch attitude gain (PX4 default 6.5)"),
    _p("MC_YAW_P", 3.0, 0.0, 10.0, "1/s", "yaw attitude gain (PX4 default 2.8)"),
    _p("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "roll rate limit (PX4 default 220)"),
    _p("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "pitch rate limit (PX4 default 220)"),
    _p("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "yaw rate limit (PX4 default 200)"),
    # rate loop (mc_rate_control), physical units (see the module docstring)
    _p("MC_ROLLRATE_P", 30.0, 0.0, 200.0, "(rad/s^2)/(rad/s)", "roll rate P, angular acceleration per rate error"),
    _p("MC_ROLLRATE_I", 20.0, 0.0, 500.0, "(rad/s^2)/rad", "roll rate I"),
    _p("MC_ROLLRATE_D", 0.3, 0.0, 5.0, "(rad/s^2)/(rad/s^2)", "roll rate D, on the measured rate's derivative"),
    _p("MC_PITCHRATE_P", 30.0, 0.0, 200.0, "(rad/s^2)/(rad/s)", "pitch rate P"),
    _p("MC_PITCHRATE_I", 20.0, 0.0, 500.0, "(rad/s^2)/rad", "pitch rate I"),
    _p("MC_PITCHRATE_D", 0.3, 0.0, 5.0, "(rad/s^2)/(rad/s^2)", "pitch rate D"),
    _p("MC_YAWRATE_P", 10.0, 0.0, 200.0, "(rad/s^2)/(rad/s)", "yaw rate P"),
    _p("MC_YAWRATE_I", 5.0, 0.0, 500.0, "(rad/s^2)/rad", "yaw rate I"),
    _p("MC_YAWRATE_D", 0.0, 0.0, 5.0, "(rad/s^2)/(rad/s^2)", "yaw rate D"),
    # loop rates (PX4: IMU_GYRO_RATEMAX drives the rate loop, IMU_INTEG_RATE the attitude loop,
    # EKF2_PREDICT_US the estimator and with it the position loop)
    _p("IMU_GYRO_RATEMAX", 500.0, 50.0, 4000.0, "Hz", "rate loop rate (PX4 default 400)", True),
    _p("IMU_INTEG_RATE", 250.0, 50.0, 1000.0, "Hz", "attitude loop rate (PX4 default 200)", True),
    _p("EKF2_PREDICT_US", 10000.0, 1000.0, 20000.0, "us", "velocity/position loop period (PX4 default 10000)", True),
)

PARAMS: Mapping[str, ParamSpec] = MappingProxyType({s.name: s for s in _SPECS})
"""Every parameter the inner loop knows, by PX4 name."""

AIRFRAME_DEFAULTS: Mapping[str, Mapping[str, float]] = MappingProxyType({
    "qav250": MappingProxyType({}),
    # The F450's motors answer in 60 ms (its electric motor and 9.4-inch prop in JSBSim, measured),
    # so the rate loop must be slower than the QAV250's.
    "F450": MappingProxyType({
        "MC_ROLLRATE_P": 14.0, "MC_ROLLRATE_I": 8.0, "MC_ROLLRATE_D": 0.15,
        "MC_PITCHRATE_P": 14.0, "MC_PITCHRATE_I": 8.0, "MC_PITCHRATE_D": 0.15,
        "MC_ROLL_P": 5.0, "MC_PITCH_P": 5.0,
    }),
})


def check_param(name: str, value: float) -> float:
    """Validate one parameter value; return it as float. Unknown name or bad value -> ConfigError."""
    spec = PARAMS.get(name)
    if spec is None:
        raise ConfigError(f"unknown parameter {name!r}; accepted: {', '.join(sorted(PARAMS))}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"parameter {name}: value {value!r} is not a number") from None
    if not math.isfinite(v) or not spec.min <= v <= spec.max:
        raise ConfigError(f"parameter {name}: value {value!r} outside [{spec.min}, {spec.max}] {spec.unit}")
    if spec.is_int and v != int(v):
        raise ConfigError(f"parameter {name}: value {value!r} must be a whole number")
    return v


def resolve_params(aircraft: str, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """PX4 defaults, then the airframe's own defaults, then `overrides` (each validated)."""
    values = {name: spec.default for name, spec in PARAMS.items()}
    values.update(AIRFRAME_DEFAULTS.get(aircraft, {}))
    for name, value in (overrides or {}).items():
        values[name] = check_param(name, value)
    return values
