"""The vehicle's GNSS receiver: one fix per instant, the same for its telemetry (GPS_RAW_INT) and its flight
log (vehicle_gps_position, sensor_gps), so the two always agree.

A receiver without noise on the simulator's truth (the position and velocity of the plant, on the globe by the
shim's projection), with the accuracies PX4 SITL's own simulated receiver reports (PX4-Autopilot
`src/modules/simulation/sensor_gps_sim/SensorGpsSim.cpp`: with a fix eph 0.9 m, epv 1.78 m, hdop 0.7, vdop
1.1, speed accuracy 0.4 m/s, course accuracy 0.1 rad; without one 100 for each) and 12 satellites. An injected
GPS failure (MAV_CMD_INJECT_FAILURE) is no fix. No receiver in external-vision mode (the mocap room): None,
and PX4 then sends no GPS_RAW_INT and logs no GNSS topic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.commander import Sensor
from etasmc_sitl.shim.context import ShimContext

FIX_3D, NO_FIX = 3, 0                 # SensorGps.msg FIX_TYPE_3D; 0 is also "no fix" there (and GPS_FIX_TYPE_NO_FIX)
SATELLITES = 12
_WITH_FIX = (0.9, 1.78, 0.7, 1.1, 0.4, 0.1)      # eph m, epv m, hdop, vdop, speed and course accuracy
_WITHOUT_FIX = (100.0,) * 6


@dataclass(frozen=True, slots=True)
class GnssFix:
    """One receiver output: WGS84 position (altitude AMSL), NED velocity and the receiver's quality figures."""

    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_m_s: tuple[float, float, float]
    fix_type: int
    eph_m: float
    epv_m: float
    hdop: float
    vdop: float
    s_variance_m_s: float
    c_variance_rad: float
    satellites_used: int

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1])

    @property
    def cog_rad(self) -> float:
        """Course over ground, -pi..pi (the direction of motion, not the heading)."""
        return math.atan2(self.vel_ned_m_s[1], self.vel_ned_m_s[0])


def gnss_fix(shim: ShimContext, st: VehicleState) -> GnssFix | None:
    """The receiver's output for the vehicle state `st`; None without a receiver (external-vision mode)."""
    if not shim.has_global_position():
        return None
    lat, lon, alt = shim.global_position(st)
    ok = Sensor.GPS not in shim.commander.failed
    eph, epv, hdop, vdop, s_var, c_var = _WITH_FIX if ok else _WITHOUT_FIX
    return GnssFix(lat, lon, alt, st.vel_ned_m_s, FIX_3D if ok else NO_FIX, eph, epv, hdop, vdop, s_var, c_var,
                   SATELLITES if ok else 0)
