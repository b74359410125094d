"""JSBSim input and output for one vehicle: the FDM, its initial conditions and its cached property
nodes, read and written in SI units and the local NED frame. No control logic lives here.

JSBSim works in feet, pounds and slugs; every conversion happens in this module. Positions are
local NED with a common origin: `spawn_ned_m` is where the vehicle's reference point (its CG) sits
while resting on its gear, so `position_ned_m()` equals it right after creation (JSBSim's
from-start offsets are not exactly zero at the initial condition: they are measured then).
Reading a node costs about 0.1 us; the loops read and write through these methods every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.airframes import Airframe, load_fdm
from etasmc_sitl.plant.wind import Turbulence
from etasmc_sitl.rotations import wrap_pi

FT_M = 0.3048
LBF_N = 4.448222
SLUG_KG = 14.593903
SLUGFT2_KGM2 = 1.355818

Vec3 = tuple[float, float, float]


class JsbsimFdm:
    """One FGFDMExec with the airframe loaded, resting on the ground at `spawn_ned_m` with heading
    `yaw_rad`, motors stopped, stepped by `run()` at `dt_s`."""

    def __init__(self, frame: Airframe, dt_s: float, *, spawn_ned_m: Sequence[float], yaw_rad: float) -> None:
        fdm = load_fdm(frame, dt_s)
        fdm.set_property_value("ic/h-agl-ft", frame.rest_height_m / FT_M)
        fdm.set_property_value("ic/psi-true-rad", wrap_pi(float(yaw_rad)) % (2.0 * math.pi))
        for k in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            fdm.set_property_value(k, 0.0)
        if not fdm.run_ic():
            raise PlantError(f"JSBSim run_ic failed for {frame.name}")
        self._fdm = fdm
        self.run = fdm.run                           # one physics step
        self._spawn = (float(spawn_ned_m[0]), float(spawn_ned_m[1]), float(spawn_ned_m[2]))

        node = fdm.get_property_manager().get_node
        self._n_cmd = tuple(node(p) for p in frame.cmd_properties)
        self._n_pqr = (node("velocities/p-rad_sec"), node("velocities/q-rad_sec"), node("velocities/r-rad_sec"))
        self._n_euler = (node("attitude/phi-rad"), node("attitude/theta-rad"), node("attitude/psi-rad"))
        self._n_pos = (node("position/from-start-neu-n-ft"), node("position/from-start-neu-e-ft"),
                       node("position/from-start-neu-u-ft"))
        self._n_vel = (node("velocities/v-north-fps"), node("velocities/v-east-fps"), node("velocities/v-down-fps"))
        self._n_wind = (node("atmosphere/wind-north-fps"), node("atmosphere/wind-east-fps"),
                        node("atmosphere/wind-down-fps"))
        self._n_total_wind = (node("atmosphere/total-wind-north-fps"), node("atmosphere/total-wind-east-fps"),
                              node("atmosphere/total-wind-down-fps"))
        self._n_aero = (node("forces/fbx-aero-lbs"), node("forces/fby-aero-lbs"), node("forces/fbz-aero-lbs"))
        self._n_drag = (node(frame.drag_x_property), node(frame.drag_y_property))
        self._n_thrust_total = node("fcs/thrust-total-n")
        self._pos0_ft = tuple(nd.get_double_value() for nd in self._n_pos)

        self.mass_kg = fdm.get_property_value("inertia/mass-slugs") * SLUG_KG
        self.inertia_kg_m2 = tuple(fdm.get_property_value(f"inertia/i{a}-slugs_ft2") * SLUGFT2_KGM2
                                   for a in ("xx", "yy", "zz"))

    def close(self) -> None:
        """Drop the FDM and its nodes; nothing can be read or stepped after."""
        self._fdm = None
        self.run = _closed
        self._n_cmd = self._n_pqr = self._n_euler = self._n_pos = self._n_vel = ()
        self._n_wind = self._n_total_wind = self._n_aero = self._n_drag = ()
        self._n_thrust_total = None

    # ----------------------------------------------------------------- read
    def position_ned_m(self) -> Vec3:
        s = self._spawn
        o = self._pos0_ft
        pn, pe, pu = self._n_pos
        return (s[0] + (pn.get_double_value() - o[0]) * FT_M, s[1] + (pe.get_double_value() - o[1]) * FT_M,
                s[2] - (pu.get_double_value() - o[2]) * FT_M)

    def velocity_ned_m_s(self) -> Vec3:
        vn, ve, vd = self._n_vel
        return (vn.get_double_value() * FT_M, ve.get_double_value() * FT_M, vd.get_double_value() * FT_M)

    def euler_rad(self) -> Vec3:
        """(roll, pitch, yaw) as JSBSim has them (yaw in [0, 2 pi))."""
        a, b, c = self._n_euler
        return a.get_double_value(), b.get_double_value(), c.get_double_value()

    def rates_frd_rad_s(self) -> Vec3:
        p, q, r = self._n_pqr
        return p.get_double_value(), q.get_double_value(), r.get_double_value()

    def total_wind_ned_m_s(self) -> Vec3:
        """The air-mass velocity JSBSim applied this step (the set wind plus its turbulence)."""
        return tuple(n.get_double_value() * FT_M for n in self._n_total_wind)

    def aero_force_frd_n(self) -> Vec3:
        """Aerodynamic force on the vehicle, body FRD: JSBSim's aerodynamics plus the rotor drag."""
        ax, ay, az = self._n_aero
        dx, dy = self._n_drag
        return (ax.get_double_value() * LBF_N + dx.get_double_value(),
                ay.get_double_value() * LBF_N + dy.get_double_value(), az.get_double_value() * LBF_N)

    def thrust_total_n(self) -> float:
        """Sum of the rotors' thrust now, as JSBSim applies it."""
        if self._n_thrust_total is None:
            raise PlantError("vehicle is closed")
        return self._n_thrust_total.get_double_value()

    # ----------------------------------------------------------------- write
    def set_motors(self, u0: float, u1: float, u2: float, u3: float) -> None:
        """The four motor commands, 0..1, in the airframe's motor order."""
        c0, c1, c2, c3 = self._n_cmd
        c0.set_double_value(u0)
        c1.set_double_value(u1)
        c2.set_double_value(u2)
        c3.set_double_value(u3)

    def set_all_motors(self, u: float) -> None:
        for nd in self._n_cmd:
            nd.set_double_value(u)

    def set_wind_ned_m_s(self, w: Vec3) -> None:
        nn, ne, nd = self._n_wind
        nn.set_double_value(w[0] / FT_M)
        ne.set_double_value(w[1] / FT_M)
        nd.set_double_value(w[2] / FT_M)

    def set_turbulence(self, turbulence: Turbulence | None, seed: int) -> None:
        """JSBSim's own turbulence (FGWinds), seeded; None turns it off."""
        fdm = self._fdm
        if turbulence is None:
            fdm.set_property_value("atmosphere/turb-type", 0)
            return
        fdm.set_property_value("atmosphere/randomseed", seed)
        fdm.set_property_value("atmosphere/turb-type", turbulence.model.value)
        fdm.set_property_value("atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
                               turbulence.windspeed_at_20ft_m_s / FT_M)
        fdm.set_property_value("atmosphere/turbulence/milspec/severity", turbulence.severity)


def _closed() -> bool:
    raise PlantError("vehicle is closed")
