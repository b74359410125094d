"""Simulated multirotors: JSBSim airframes, a PX4-style inner loop, wind tables.

    from etasmc_sitl.plant import make_vehicle
    from etasmc_sitl.plant.wind import load_wind
    v = make_vehicle("qav250", wind=load_wind("aircraft/wind/fan.toml"))

`make_vehicle` is the one constructor the simulator and the tests use; `PARAMS` lists the plant's
PX4-named parameters (defaults, ranges, units, as `ParamSpec`, the one parameter type the MAVLink
shim's PARAM protocol serves too); `VELOCITY_LOOPS` the named gain profiles of its position and
velocity loops ("px4_default", "stiff").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle, VehicleState
from etasmc_sitl.plant.params import (DEFAULT_VELOCITY_LOOP, PARAMS, VELOCITY_LOOPS, ParamSpec, ParamType,
                                      resolve_params)

AIRCRAFT = ("qav250", "F450")

__all__ = ["AIRCRAFT", "DEFAULT_VELOCITY_LOOP", "PARAMS", "VELOCITY_LOOPS", "Guidance", "ParamSpec", "ParamType",
           "Setpoint", "Vehicle", "VehicleState", "make_vehicle", "resolve_params"]


def make_vehicle(aircraft: str = "qav250", *, spawn_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 wind=None, physics_rate_hz: float | None = None, params: Mapping[str, float] | None = None,
                 seed: int = 0, velocity_loop: str = DEFAULT_VELOCITY_LOOP) -> Vehicle:
    """A JSBSim vehicle resting on the ground at `spawn_ned_m` (local NED, common origin), disarmed.

    aircraft: "qav250" (ours, aircraft/qav250) or "F450" (JSBSim's bundled); else ConfigError.
    wind: a `WindField` (see `etasmc_sitl.plant.wind.load_wind`) or None for calm.
    physics_rate_hz: JSBSim step rate, default 500 Hz; below a loop rate -> ConfigError.
    params: PX4-named overrides (see `PARAMS`); unknown names or out-of-range values -> ConfigError.
    seed: seeds JSBSim's turbulence, so a run with turbulence repeats exactly.
    velocity_loop: the position/velocity loops' gain profile, a name of `VELOCITY_LOOPS` ("px4_default":
        a stock PX4 QAV250; "stiff", the default: this project's stiffer tuning); `params` override it
        one parameter at a time; an unknown name -> ConfigError.
    """
    from etasmc_sitl.plant.airframes import airframe
    from etasmc_sitl.plant.jsbsim_vehicle import JsbsimVehicle

    return JsbsimVehicle(airframe(aircraft), spawn_ned_m=spawn_ned_m, yaw_rad=yaw_rad, wind=wind,
                         physics_rate_hz=physics_rate_hz, params=params, seed=seed, velocity_loop=velocity_loop)
