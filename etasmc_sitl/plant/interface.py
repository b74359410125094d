"""The seam between a simulated vehicle and whatever drives it (the MAVLink shim, tests, benchmarks).

A `Vehicle` is a flight controller's view of one multirotor: it owns its physics and its inner
loops, runs on its own clock, and takes guidance commands. Two implementations exist: the JSBSim one
(`etasmc_sitl.plant.jsbsim_vehicle.JsbsimVehicle`, the real plant) and a kinematic stand-in
(`etasmc_sitl.plant.kinematic.KinematicVehicle`, first-order velocity response, for fast logic tests).
Everything here is NED / FRD, SI units. No MAVLink, no sockets.
"""

from __future__ import annotations

import enum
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


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An offboard setpoint in local NED. Fields left as None are not controlled by this setpoint.

    velocity only -> velocity control; position only -> position control; both -> position control
    with the velocity as feed-forward (PX4's behaviour for combined type masks).
    """

    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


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
        """Arm (motors to idle). Raises PlantError when not on the ground."""

    def disarm(self) -> None:
        """Disarm (motors off)."""

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        """Switch what the inner loops do (TAKEOFF needs takeoff_alt_m, height above home, positive)."""

    def set_setpoint(self, setpoint: Setpoint) -> None:
        """Replace the offboard setpoint (used while guidance is OFFBOARD). NaN fields are rejected by
        holding position and logging a warning, never by raising inside the simulation loop."""
