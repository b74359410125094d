"""Where one simulated vehicle is, in each frame PX4 reports, and where its home is; no MAVLink in it.

The plant works in its own NED frame; the vehicle's local frame (LOCAL_POSITION_NED, offboard
setpoints) has its origin where the vehicle was created, as PX4's EKF origin is where it booted (in
external-vision mode the frame of the poses it receives, `etasmc_sitl.shim.vision`); `world_offset_ned_m`
takes plant coordinates to the world frame whose origin is `reference` (lat, lon, alt), used for
GLOBAL_POSITION_INT and HOME_POSITION (PX4's projection, `etasmc_sitl.geodesy`). Home is where the
vehicle booted until DO_SET_HOME (or a mission's) moves it. The navigator's `GeoFrame` is served here.

`Frames` is part of `etasmc_sitl.shim.px4.Px4Shim` (a mixin: the state is the shim's, set in
`Px4Shim.__init__`).
"""

from __future__ import annotations

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.commander import Commander
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.shim.vision import LocalFrame, VisionAiding


class Frames:
    """The shim's frames and home (mixed into `Px4Shim`)."""

    reference: GeoReference
    vision: VisionAiding
    commander: Commander
    _world_offset: tuple[float, float, float]
    _boot_origin_plant_ned_m: tuple[float, float, float]
    _home_plant_ned_m: tuple[float, float, float] | None

    def local_frame(self) -> LocalFrame:
        """The map plant NED -> local NED now: the boot point with GNSS; the latest vision sample's fit
        in vision mode (the boot point before the first)."""
        frame = self.vision.frame if self.vision.active else None
        return frame or LocalFrame.at_origin(self._boot_origin_plant_ned_m)

    @property
    def local_origin_plant_ned_m(self) -> tuple[float, float, float]:
        """Where the local (0, 0, 0) is in plant coordinates (the mocap room's origin in vision mode)."""
        return self.local_frame().to_plant((0.0, 0.0, 0.0))

    def local_position_valid(self) -> bool:
        """The commander's view of the local position (always with GNSS)."""
        return self.vision.local_position_valid()

    def has_global_position(self) -> bool:
        """A global position and home exist (not in vision mode)."""
        return not self.vision.active

    @property
    def local_origin_world_ned_m(self) -> tuple[float, float, float]:
        """Where this vehicle's local (0, 0, 0) sits in the world frame."""
        return tuple(o + w for o, w in zip(self.local_origin_plant_ned_m, self._world_offset))

    def local_position_ned_m(self, st: VehicleState | None = None) -> tuple[float, float, float]:
        """The local position PX4 reports: the truth with GNSS, EKF2's vision estimate in vision mode."""
        st = st or self.commander.state
        return self.local_frame().to_local(st.pos_ned_m)

    def global_position(self, st: VehicleState) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the vehicle in `st`."""
        world = tuple(p + w for p, w in zip(st.pos_ned_m, self._world_offset))
        return self.reference.to_global(world)

    def home_global(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of home: where the vehicle booted, or where DO_SET_HOME put it."""
        if self._home_plant_ned_m is None:
            return self.reference.to_global(self.local_origin_world_ned_m)
        return self.reference.to_global(tuple(p + w for p, w in zip(self._home_plant_ned_m, self._world_offset)))

    def origin_global(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the local frame's origin (PX4's EKF origin, GPS_GLOBAL_ORIGIN)."""
        return self.reference.to_global(self.local_origin_world_ned_m)

    # ----------------------------------------------------------------- the navigator's GeoFrame
    def to_plant(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """A global point in the plant frame (PX4's projection about the world reference)."""
        world = self.reference.to_ned(lat_deg, lon_deg, alt_amsl_m)
        return tuple(w - o for w, o in zip(world, self._world_offset))

    def home_plant_ned_m(self) -> tuple[float, float, float]:
        if self._home_plant_ned_m is not None:
            return self._home_plant_ned_m
        return self._boot_origin_plant_ned_m

    def home_alt_amsl_m(self) -> float:
        return self.home_global()[2]

    def set_home(self, plant_ned_m: tuple[float, float, float]) -> None:
        self.set_home_plant(plant_ned_m)

    def set_home_plant(self, plant_ned_m: tuple[float, float, float]) -> None:
        """Move home (DO_SET_HOME, a mission's DO_SET_HOME): HOME_POSITION, heights, Return follow."""
        self._home_plant_ned_m = tuple(float(v) for v in plant_ned_m)
        self.commander.set_home(self._home_plant_ned_m[2])
