"""PX4-named parameters: defaults, ranges, unknown names."""

from __future__ import annotations

import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant import PARAMS
from etasmc_sitl.plant.params import AIRFRAME_DEFAULTS, check_param, resolve_params


def test_names_the_shim_needs_exist_with_px4_defaults():
    for name, default in [("MPC_XY_VEL_MAX", 12.0), ("MPC_Z_VEL_MAX_UP", 3.0), ("MPC_Z_VEL_MAX_DN", 1.5),
                          ("MPC_TILTMAX_AIR", 45.0), ("MPC_LAND_SPEED", 0.7), ("MIS_TAKEOFF_ALT", 2.5),
                          ("MPC_TKO_SPEED", 1.5), ("MPC_XY_P", 0.95)]:
        assert PARAMS[name].default == default
    for name in ("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_P_ACC", "MC_ROLLRATE_P"):
        assert name in PARAMS


def test_every_default_is_in_range():
    for spec in PARAMS.values():
        assert spec.min_value <= spec.default <= spec.max_value
    for overrides in AIRFRAME_DEFAULTS.values():
        for name, value in overrides.items():
            check_param(name, value)


def test_unknown_and_out_of_range():
    with pytest.raises(ConfigError, match=r"unknown parameter 'MPC_XY_VEL_MAXX'.*accepted: .*MPC_XY_VEL_MAX"):
        resolve_params("qav250", {"MPC_XY_VEL_MAXX": 1.0})
    with pytest.raises(ConfigError, match=r"MPC_TILTMAX_AIR: value 120.* out of range; accepted: a finite number in "
                                          r"\[20, 89\] deg"):
        resolve_params("qav250", {"MPC_TILTMAX_AIR": 120})
    with pytest.raises(ConfigError, match="not a number"):
        check_param("MPC_XY_P", "fast")
    with pytest.raises(ConfigError, match="not finite"):
        check_param("MPC_XY_P", float("nan"))
    with pytest.raises(ConfigError, match=r"IMU_GYRO_RATEMAX: value 500.5 is not a whole number"):
        check_param("IMU_GYRO_RATEMAX", 500.5)


def test_layering():
    p = resolve_params("F450", {"MC_ROLL_P": 4.0})
    assert p["MC_ROLL_P"] == 4.0
    assert p["MC_ROLLRATE_P"] == AIRFRAME_DEFAULTS["F450"]["MC_ROLLRATE_P"]
    assert resolve_params("qav250")["MC_ROLLRATE_P"] == PARAMS["MC_ROLLRATE_P"].default
