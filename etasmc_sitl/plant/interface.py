"""The seam between a simulated vehicle and whatever drives it (the MAVLink shim, tests, benchmarks).

A `Vehicle` is a flight controller's view of one multirotor: it owns its physics and its inner
loops, runs on its own clock, takes guidance commands and serves its PX4-named parameters. Two
implementations exist: the JSBSim one (`etasmc_sitl.plant.jsbsim_vehicle.JsbsimVehicle`, the real
plant) and a kinematic stand-in (`etasmc_sitl.plant.kinematic.KinematicVehicle`, first-order velocity
response, for fast logic tests); both take their guidance from `etasmc_sitl.plant.guidance`, so they
answer every command the same way. The protocol is everything the shim and the simulator use: they
call nothing else on a vehicle. Everything here is NED / FRD, SI units. No MAVLink, no sockets.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class Guidance(enum.Enum):
    """What the inner loops are doing. The shim maps PX4 modes onto these."""

    IDLE = "idle"              # disarmed, motors stopped, sitting on the ground
    GROUND = "ground"          # armed on the ground, motors at idle spin, waiting for a command
    TAKEOFF = "takeoff"        # climbing vertically to the takeoff altitude, then HOLD there
    HOLD = "hold"              # position hold at the point where HOLD was entered (PX4 AUTO.LOITER)
    LAND = "land"              # descending at the land speed; on touchdown -> GROUND (landed)
    OFFBOARD = "offboard"      # following the last `Setpoint`
    AUTO = "auto"              # following the navigator's `Setpoint`s (PX4's auto flight tasks: mission, go-to,
                               # orbit, Return) and the stick-derived ones of the manual modes


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An offboard setpoint in local NED. Fields left as None are not controlled by this setpoint.

    velocity only -> velocity control; position only -> position control; both -> position control
    with the velocity as feed-forward (PX4's behaviour for combined type masks). A position component
    may be NaN where the velocity gives that axis: that axis is then velocity-controlled, as PX4's
    position controller does with a NaN position setpoint axis (`PositionControl::_positionControl`).

    An attitude (`attitude_wxyz`, body FRD -> NED) bypasses the position and velocity loops and goes to
    the attitude loop, as PX4's vehicle_attitude_setpoint; `body_rates_frd_rad_s` (with no attitude)
    bypasses the attitude loop too, as vehicle_rates_setpoint. Either takes `thrust_fraction`, the
    collective thrust 0..1 of the rotors' maximum (None: 0, as PX4 with the thrust ignored); an attitude
    without a thrust is Altitude mode's: the vertical velocity loop sets the thrust from the down
    component of `pos_ned_m` (or of `vel_ned_m_s`), and `yaw_rate_rad_s` is the yaw-rate feed-forward.
    """

    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    attitude_wxyz: tuple[float, float, float, float] | None = None
    body_rates_frd_rad_s: tuple[float, float, float] | None = None
    thrust_fraction: float | None = None

    @property
    def is_attitude(self) -> bool:
        """An attitude or body-rate setpoint (the attitude loop's entry), not a position/velocity one."""
        return self.attitude_wxyz is not None or self.body_rates_frd_rad_s is not None


@dataclass(frozen=True, slots=True)
class VehicleState:
    """One snapshot of a vehicle, on the vehicle's own clock."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float                              # wrapped to (-pi, pi]
    rates_frd_rad_s: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    armed: bool
    landed: bool                                # on the ground (PX4 landed detector)
    guidance: Guidance
    wind_ned_m_s: tuple[float, float, float]    # air-mass velocity applied at the vehicle this step
    wind_force_ned_n: tuple[float, float, float]  # aerodynamic (rotor/body drag) force on the vehicle
    thrust_fraction: float                      # collective thrust now, 0..1 of what the rotors can give
    attitude_sp_wxyz: tuple[float, float, float, float] | None = None   # the attitude loop's setpoint (None: none)
    thrust_sp_fraction: float = float("nan")    # the collective thrust asked for, 0..1 (NaN: none)


@runtime_checkable
class Vehicle(Protocol):
    """The flight controller of one simulated multirotor."""

    @property
    def time_s(self) -> float:
        """Vehicle clock, seconds since the vehicle was created."""

    def state(self) -> VehicleState:
        """The current state."""

    def advance(self, duration_s: float) -> None:
        """Run physics and inner loops for `duration_s` of vehicle time (a whole number of physics steps)."""

    def arm(self) -> None:
        """Arm (motors to idle, guidance GROUND). Raises PlantError when not on the ground."""

    def disarm(self) -> None:
        """Disarm (motors off, guidance IDLE), wherever the vehicle is (refusing a disarm in the air is
        the commander's business)."""

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        """Switch what the inner loops do (see `etasmc_sitl.plant.guidance.FlightTask.request`): IDLE
        disarms; anything else on a disarmed vehicle is a PlantError; TAKEOFF climbs to
        `takeoff_alt_m` above the ground it stands on, or MIS_TAKEOFF_ALT when None."""

    def set_setpoint(self, setpoint: Setpoint) -> None:
        """Replace the offboard setpoint (used while guidance is OFFBOARD or AUTO). NaN fields (but a position
        axis the velocity gives) are rejected by holding position and logging a warning, never by raising
        inside the simulation loop."""

    @property
    def params(self) -> Mapping[str, float]:
        """The current value of each PX4-named parameter this vehicle has (a copy); each name's
        type and range are `etasmc_sitl.plant.params.PARAMS[name]`."""

    def set_param(self, name: str, value: float) -> None:
        """Change one parameter now; ConfigError for an unknown name or a value the vehicle refuses
        (nothing changes then)."""

    def close(self) -> None:
        """Release what the vehicle holds; it cannot be stepped or read after."""
