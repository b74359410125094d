"""The parameter server's table: one ParamSpec per parameter, shared with the plant, written through."""

from __future__ import annotations

import math

import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant import PARAMS, ParamSpec, ParamType, make_vehicle
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim.param_server import ParamServer
from etasmc_sitl.shim.params import SHIM_PARAMS, vehicle_param_spec


def test_mis_takeoff_alt_has_one_definition_with_px4s_range():
    shared = [s for s in SHIM_PARAMS if s.name == "MIS_TAKEOFF_ALT"]
    assert shared == [PARAMS["MIS_TAKEOFF_ALT"]] and shared[0] is PARAMS["MIS_TAKEOFF_ALT"]
    spec = PARAMS["MIS_TAKEOFF_ALT"]
    # PX4-Autopilot src/modules/navigator/mission_params.c: @min 0, @max 80, default 2.5 m
    assert (spec.min_value, spec.max_value, spec.default, spec.unit) == (0.0, 80.0, 2.5, "m")
    assert all(isinstance(s, ParamSpec) for s in SHIM_PARAMS)


@pytest.mark.parametrize("vehicle", [KinematicVehicle, lambda: make_vehicle("qav250")], ids=["kinematic", "jsbsim"])
def test_table_order_write_through_and_refusals(vehicle):
    v = vehicle()
    server = ParamServer(v, sysid=3)
    names = server.table.names
    assert names[:len(SHIM_PARAMS)] == [s.name for s in SHIM_PARAMS] and names[-1] == "MAV_SYS_ID"
    assert set(v.params) <= set(names) and len(names) == len(set(names))
    assert server.table.spec("MPC_XY_VEL_MAX").max_value == PARAMS["MPC_XY_VEL_MAX"].max_value
    assert server.set("MIS_TAKEOFF_ALT", 0.5) == 0.5 and v.params["MIS_TAKEOFF_ALT"] == 0.5
    assert server.set("MPC_XY_VEL_MAX", 3.0) == 3.0 and v.params["MPC_XY_VEL_MAX"] == 3.0
    with pytest.raises(ConfigError, match=r"MIS_TAKEOFF_ALT: value 81\.0 out of range; accepted: a finite number in \[0, 80\] m"):
        server.set("MIS_TAKEOFF_ALT", 81.0)
    assert server.table.get("MIS_TAKEOFF_ALT") == 0.5 and v.params["MIS_TAKEOFF_ALT"] == 0.5
    assert server.set("COM_OF_LOSS_T", 0.4) == 0.4                 # the shim's own: not the vehicle's


def test_a_parameter_nobody_defines_is_served_as_an_unlimited_real32():
    spec = vehicle_param_spec("XX_GAIN", 3.5)
    assert (spec.type, spec.default, spec.min_value, spec.max_value) == (ParamType.REAL32, 3.5, -math.inf, math.inf)
    with pytest.raises(ConfigError, match="vehicle parameter XX_GAIN = nan; accepted a finite number"):
        vehicle_param_spec("XX_GAIN", math.nan)
    assert vehicle_param_spec("IMU_GYRO_RATEMAX", 500.0).type is ParamType.INT32
