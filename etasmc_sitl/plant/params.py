"""PX4-named parameters: the one `ParamSpec` type, and the plant's parameters with defaults and ranges.

One definition per parameter for the whole simulator: the plant's inner loop and guidance read these
(`PARAMS`), the MAVLink shim serves them over PX4's PARAM protocol with its own commander parameters,
which use the same `ParamSpec` (`etasmc_sitl.shim.params`). A value is checked by `ParamSpec.check`,
never clamped: out of range, not finite or not whole for an INT32 is a ConfigError naming the
parameter, the value and what is accepted.

Names, meanings and units follow PX4's multicopter controllers (mc_pos_control, mc_att_control,
mc_rate_control) and navigator, with two deliberate differences, both written in `unit`:

* Rate-loop gains (MC_*RATE_P/I/D) are in physical units, angular acceleration per rate error
  ((rad/s^2)/(rad/s) = 1/s for P), because our mixer works in newtons and newton-metres through
  the airframe's inertia. PX4's are normalized torque per rate error; the numbers differ.
* The hover thrust is known from the model (PX4 estimates it online, MPC_THR_HOVER), so the
  velocity loop's acceleration maps to thrust exactly as in PX4 with a perfect estimate.

Defaults are tuned for the QAV250 model; `AIRFRAME_DEFAULTS` holds per-airframe departures
(JSBSim's F450 has 60 ms motors and needs softer rate gains). PX4's stock values are noted
where ours differ.

The position and velocity loops' gains (`VELOCITY_LOOP_PARAMS`: MPC_XY_P, MPC_Z_P, MPC_{XY,Z}_VEL_{P,I,D}_ACC)
come as named profiles, one table (`VELOCITY_LOOPS`):

* "px4_default": PX4's stock values for the paper's 250 mm quad, the Holybro QAV250 on a Pixhawk 4 mini:
  the mc_pos_control module's defaults (PX4-Autopilot
  `src/modules/mc_pos_control/multicopter_position_control_gain_params.c`: MPC_XY_P 0.95, MPC_Z_P 1.0,
  MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2, MPC_Z_VEL_P/I/D_ACC 4.0/2.0/0.0) with the one velocity-loop value the
  QAV250 airframe sets (`ROMFS/px4fmu_common/init.d/airframes/4052_holybro_qav250`:
  `param set-default MPC_Z_VEL_I_ACC 1.7`; it sets no MPC_XY_*). What a stock Pixhawk flies.
* "stiff": this project's tuning before issue 11 (MPC_XY_VEL_P/I_ACC 3.0/1.8, MPC_Z_VEL_P/I_ACC 5.0/3.0),
  so that a 2 m/s step reaches 90 % within 1 s, the plant's acceptance; the figures recorded before
  the profiles existed were flown on it.

`DEFAULT_VELOCITY_LOOP` ("stiff") is the profile of a vehicle, simulator or mission that names none, and the
`ParamSpec` defaults of those eight parameters are its values, so `PARAMS`, `resolve_params` and what the
shim serves agree. Missions meant to carry to real vehicles name "px4_default" (`[sim] velocity_loop`).

MIS_TAKEOFF_ALT's range is PX4's own metadata (PX4-Autopilot `src/modules/navigator/mission_params.c`:
`@min 0`, `@max 80`, default 2.5 m); 0 is a valid value that makes a take-off without an altitude
impossible (the shim denies it, the plant refuses a height that is not positive).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from etasmc_sitl.errors import ConfigError


class ParamType(enum.Enum):
    """How a parameter's value is stored (PX4's param_type_t: a 32-bit int or a 32-bit float)."""

    INT32 = "int32"
    REAL32 = "real32"


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: PX4 name (1-16 ASCII characters, as MAVLink's param_id), type, default,
    inclusive range, unit and meaning."""

    name: str
    type: ParamType
    default: float
    min_value: float = -math.inf
    max_value: float = math.inf
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not (1 <= len(self.name) <= 16) or not self.name.isascii():
            raise ConfigError(f"parameter name {self.name!r} must be 1-16 ASCII characters")
        if not isinstance(self.type, ParamType):
            raise ConfigError(f"parameter {self.name}: type {self.type!r}; accepted: {[t.name for t in ParamType]}")
        if math.isnan(self.min_value) or math.isnan(self.max_value) or not self.min_value <= self.max_value:
            raise ConfigError(f"parameter {self.name}: bad range [{self.min_value}, {self.max_value}]")
        if not (math.isfinite(self.default) and self.min_value <= self.default <= self.max_value):
            raise ConfigError(f"parameter {self.name}: default {self.default!r} outside "
                              f"[{self.min_value}, {self.max_value}]")
        if self.type is ParamType.INT32 and self.default != math.floor(self.default):
            raise ConfigError(f"parameter {self.name}: default {self.default!r} must be a whole number (INT32)")

    @property
    def accepted(self) -> str:
        """What `check` accepts, in words: "a whole number in [0, 7]", "a finite number in [20, 89] deg"."""
        kind = "a whole number" if self.type is ParamType.INT32 else "a finite number"
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in [{self.min_value:g}, {self.max_value:g}]{unit}"

    def check(self, value: object) -> float:
        """`value` as it would be stored (a float); never clamped: a value that is not a number, not
        finite, out of range or (INT32) not whole is a ConfigError with the name, the value and the range."""
        accepted = f"accepted: {self.accepted}"
        try:
            v = float(value)            # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"parameter {self.name}: value {value!r} is not a number; {accepted}") from None
        if not math.isfinite(v):
            raise ConfigError(f"parameter {self.name}: value {v!r} is not finite; {accepted}")
        if not self.min_value <= v <= self.max_value:
            raise ConfigError(f"parameter {self.name}: value {v!r} out of range; {accepted}")
        if self.type is ParamType.INT32 and v != math.floor(v):
            raise ConfigError(f"parameter {self.name}: value {v!r} is not a whole number; {accepted}")
        return v


def unknown_parameter(name: object, known: Iterable[str]) -> ConfigError:
    """The error for a parameter name nobody defines, listing the accepted ones."""
    return ConfigError(f"unknown parameter {name!r}; accepted: {', '.join(sorted(known))}")


def _p(name: str, default: float, lo: float, hi: float, unit: str, description: str, is_int: bool = False) -> ParamSpec:
    return ParamSpec(name, ParamType.INT32 if is_int else ParamType.REAL32, default, lo, hi, unit, description)


# ----------------------------------------------------------------- velocity-loop profiles
VELOCITY_LOOP_PARAMS = ("MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC",
                        "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC")
"""The parameters a velocity-loop profile sets: every gain of PX4's position and velocity loops."""

_PROFILE_ROWS = {
    #               MPC_XY_P  MPC_Z_P  MPC_XY_VEL_ P  I    D    MPC_Z_VEL_ P  I    D
    "px4_default": (0.95,     1.0,                1.8, 0.4, 0.2,           4.0, 1.7, 0.0),
    "stiff":       (0.95,     1.0,                3.0, 1.8, 0.2,           5.0, 3.0, 0.0),
}
VELOCITY_LOOPS: Mapping[str, Mapping[str, float]] = MappingProxyType({
    name: MappingProxyType(dict(zip(VELOCITY_LOOP_PARAMS, row))) for name, row in _PROFILE_ROWS.items()})
"""Named velocity-loop profiles (see the module docstring): "px4_default" = a stock PX4 QAV250 (module
defaults, MPC_Z_VEL_I_ACC 1.7 from airframe 4052_holybro_qav250), "stiff" = this project's stiffer tuning."""

DEFAULT_VELOCITY_LOOP = "stiff"
"""The profile of anything that names none (a vehicle, `etasmc-sitl sim`, a mission without
`[sim] velocity_loop`): the tuning every figure recorded before the profiles was measured on."""

PX4_MODULE_DEFAULTS: Mapping[str, float] = MappingProxyType({
    "MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0})
"""mc_pos_control's own defaults (multicopter_position_control_gain_params.c), before any airframe file."""


def velocity_loop_params(name: object) -> Mapping[str, float]:
    """The profile `name`'s parameter values; an unknown name is a ConfigError listing the accepted ones."""
    if not isinstance(name, str) or name not in VELOCITY_LOOPS:
        raise ConfigError(f"velocity_loop = {name!r}: accepted values are "
                          f"{', '.join(map(repr, VELOCITY_LOOPS))}")
    return VELOCITY_LOOPS[name]


def _vl(name: str, lo: float, hi: float, unit: str, what: str) -> ParamSpec:
    stock = VELOCITY_LOOPS["px4_default"][name]
    module = PX4_MODULE_DEFAULTS[name]
    px4 = f"PX4 default {module:g}" + ("" if stock == module else f", QAV250 airframe {stock:g}")
    return _p(name, VELOCITY_LOOPS[DEFAULT_VELOCITY_LOOP][name], lo, hi, unit, f"{what} ({px4})")


_SPECS = (
    # position and velocity loop (mc_pos_control); defaults: the DEFAULT_VELOCITY_LOOP profile
    _vl("MPC_XY_P", 0.0, 5.0, "1/s", "horizontal position gain"),
    _vl("MPC_Z_P", 0.0, 5.0, "1/s", "vertical position gain"),
    _vl("MPC_XY_VEL_P_ACC", 0.0, 20.0, "(m/s^2)/(m/s)", "horizontal velocity P"),
    _vl("MPC_XY_VEL_I_ACC", 0.0, 60.0, "(m/s^2)/m", "horizontal velocity I"),
    _vl("MPC_XY_VEL_D_ACC", 0.0, 2.0, "(m/s^2)/(m/s^2)", "horizontal velocity D"),
    _vl("MPC_Z_VEL_P_ACC", 0.0, 30.0, "(m/s^2)/(m/s)", "vertical velocity P"),
    _vl("MPC_Z_VEL_I_ACC", 0.0, 60.0, "(m/s^2)/m", "vertical velocity I"),
    _vl("MPC_Z_VEL_D_ACC", 0.0, 2.0, "(m/s^2)/(m/s^2)", "vertical velocity D"),
    _p("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "horizontal velocity limit (PX4 default 12)"),
    _p("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "climb rate limit (PX4 default 3)"),
    _p("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "descent rate limit (PX4 default 1.5)"),
    _p("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "tilt limit in the air (PX4 default 45)"),
    _p("MPC_THR_MIN", 0.08, 0.05, 0.5, "fraction", "minimum collective thrust, of the maximum (PX4 default 0.12)"),
    _p("MPC_THR_MAX", 1.0, 0.2, 1.0, "fraction", "maximum collective thrust, of the maximum (PX4 default 1.0)"),
    _p("MPC_TKO_SPEED", 1.5, 0.3, 5.0, "m/s", "takeoff climb rate (PX4 default 1.5)"),
    _p("MPC_LAND_SPEED", 0.7, 0.2, 2.0, "m/s", "landing descent rate (PX4 default 0.7)"),
    _p("MPC_YAWRAUTO_MAX", 45.0, 0.0, 360.0, "deg/s", "yaw rate limit in auto and offboard (PX4 default 45)"),
    # the hover thrust PX4's manual modes centre the throttle stick on (mc_pos_control, PX4 default 0.5); a
    # JSBSim vehicle's default is its model's own (its loops know it exactly; this is for the MAVLink side)
    _p("MPC_THR_HOVER", 0.5, 0.1, 0.8, "fraction", "hover thrust, of the maximum (the model's for JSBSim)"),
    # navigator (mission_params.c); the plant's guidance takes off to it when no height is given
    _p("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "take-off height above home when none is given (PX4: 2.5, 0..80)"),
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
    """Validate one plant parameter value; return it as float. Unknown name or bad value -> ConfigError."""
    spec = PARAMS.get(name)
    if spec is None:
        raise unknown_parameter(name, PARAMS)
    return spec.check(value)


def resolve_params(aircraft: str, overrides: Mapping[str, float] | None = None, *,
                   velocity_loop: str = DEFAULT_VELOCITY_LOOP) -> dict[str, float]:
    """The defaults, then the velocity-loop profile (`VELOCITY_LOOPS`; unknown name -> ConfigError), then the
    airframe's own defaults, then `overrides` (each validated): an override of one parameter wins."""
    values = {name: spec.default for name, spec in PARAMS.items()}
    values.update(velocity_loop_params(velocity_loop))
    values.update(AIRFRAME_DEFAULTS.get(aircraft, {}))
    for name, value in (overrides or {}).items():
        values[name] = check_param(name, value)
    return values
