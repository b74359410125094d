"""JSBSim input and output in SI units and local NED (etasmc_sitl.plant.jsbsim_io), no controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.airframes import airframe
from etasmc_sitl.plant.jsbsim_io import FT_M, JsbsimFdm


def test_rests_at_its_spawn_point_with_its_heading_and_reads_si():
    fdm = JsbsimFdm(airframe("qav250"), 0.002, spawn_ned_m=(3.0, -4.0, 0.0), yaw_rad=-1.0)
    np.testing.assert_allclose(fdm.position_ned_m(), (3.0, -4.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(fdm.velocity_ned_m_s(), (0.0, 0.0, 0.0), atol=1e-9)
    assert fdm.euler_rad()[2] == pytest.approx(2 * math.pi - 1.0)        # JSBSim's yaw is in [0, 2 pi)
    assert fdm.mass_kg == pytest.approx(0.843, rel=1e-6)
    assert fdm.thrust_total_n() == 0.0


def test_wind_goes_in_in_metres_per_second_and_comes_back():
    fdm = JsbsimFdm(airframe("qav250"), 0.002, spawn_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0)
    fdm.set_wind_ned_m_s((3.0, -1.0, 0.5))
    fdm.run()
    np.testing.assert_allclose(fdm.total_wind_ned_m_s(), (3.0, -1.0, 0.5), atol=1e-9)
    assert FT_M == 0.3048


def test_motors_spin_up_the_thrust():
    fdm = JsbsimFdm(airframe("qav250"), 0.002, spawn_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0)
    fdm.set_all_motors(0.3)
    for _ in range(500):
        fdm.run()
    assert fdm.thrust_total_n() == pytest.approx(4 * 1.549, rel=0.02)    # 1.549 N per motor at u = 0.3


def test_closed_refuses():
    fdm = JsbsimFdm(airframe("F450"), 0.002, spawn_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0)
    fdm.close()
    with pytest.raises(PlantError, match="closed"):
        fdm.run()
    with pytest.raises(PlantError, match="closed"):
        fdm.thrust_total_n()
