"""Velocity-loop profiles (px4_default, stiff): the stated values, the selection, and the identification of
the closed loop (a first-order lag with dead time) on synthetic responses and on the real JSBSim plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant import DEFAULT_VELOCITY_LOOP, PARAMS, VELOCITY_LOOPS, make_vehicle
from etasmc_sitl.plant.identify import (fit_first_order_dead_time, fly_step_response, identify, step_figures,
                                        two_point_fit)
from etasmc_sitl.plant.params import VELOCITY_LOOP_PARAMS, resolve_params, velocity_loop_params

# PX4-Autopilot src/modules/mc_pos_control/multicopter_position_control_gain_params.c, with the QAV250
# airframe's one velocity-loop override (ROMFS/px4fmu_common/init.d/airframes/4052_holybro_qav250:
# MPC_Z_VEL_I_ACC 1.7), written out by hand
PX4_QAV250 = {"MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4,
              "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 1.7, "MPC_Z_VEL_D_ACC": 0.0}
STIFF = {"MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 3.0, "MPC_XY_VEL_I_ACC": 1.8,
         "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_VEL_P_ACC": 5.0, "MPC_Z_VEL_I_ACC": 3.0, "MPC_Z_VEL_D_ACC": 0.0}


def test_profiles_carry_the_stated_values():
    assert sorted(VELOCITY_LOOPS) == ["px4_default", "stiff"]
    assert dict(VELOCITY_LOOPS["px4_default"]) == PX4_QAV250
    assert dict(VELOCITY_LOOPS["stiff"]) == STIFF
    assert set(VELOCITY_LOOP_PARAMS) == set(PX4_QAV250)
    for profile in VELOCITY_LOOPS.values():          # every value is one the parameter accepts
        for name, value in profile.items():
            assert PARAMS[name].check(value) == value


def test_the_default_profile_is_stiff_and_is_what_params_default_to():
    assert DEFAULT_VELOCITY_LOOP == "stiff"
    assert {n: PARAMS[n].default for n in VELOCITY_LOOP_PARAMS} == STIFF
    assert {n: resolve_params("qav250")[n] for n in VELOCITY_LOOP_PARAMS} == STIFF
    assert "PX4 default 1.8" in PARAMS["MPC_XY_VEL_P_ACC"].description
    assert "QAV250 airframe 1.7" in PARAMS["MPC_Z_VEL_I_ACC"].description


def test_selection_layering_and_refusal():
    p = resolve_params("qav250", velocity_loop="px4_default")
    assert {n: p[n] for n in VELOCITY_LOOP_PARAMS} == PX4_QAV250
    # an override of one parameter wins over the profile; the rest stay the profile's
    p = resolve_params("qav250", {"MPC_XY_VEL_I_ACC": 0.6}, velocity_loop="px4_default")
    assert p["MPC_XY_VEL_I_ACC"] == 0.6 and p["MPC_XY_VEL_P_ACC"] == 1.8
    # the airframe's own defaults (rate loop) are untouched by the profile
    assert resolve_params("F450", velocity_loop="px4_default")["MC_ROLLRATE_P"] == 14.0
    with pytest.raises(ConfigError, match=r"velocity_loop = 'soft': accepted values are 'px4_default', 'stiff'"):
        resolve_params("qav250", velocity_loop="soft")
    with pytest.raises(ConfigError, match=r"velocity_loop = None: accepted values are"):
        velocity_loop_params(None)


def test_make_vehicle_flies_the_profile():
    v = make_vehicle("qav250", velocity_loop="px4_default", params={"MPC_Z_VEL_P_ACC": 4.5})
    try:
        assert {n: v.params[n] for n in VELOCITY_LOOP_PARAMS} == PX4_QAV250 | {"MPC_Z_VEL_P_ACC": 4.5}
    finally:
        v.close()
    with pytest.raises(ConfigError, match="accepted values are 'px4_default', 'stiff'"):
        make_vehicle("qav250", velocity_loop="PX4")


# ------------------------------------------------------------------ the fit, on responses with known answers
def _fopdt(t, T, L, K=1.0):
    return K * np.where(t >= L, 1.0 - np.exp(-(t - L) / T), 0.0)


@pytest.mark.parametrize("T, L, K", [(0.4, 0.12, 1.0), (0.57, 0.1, 0.99), (0.25, 0.0, 1.05), (1.5, 0.3, 1.0)])
def test_fit_recovers_a_first_order_lag_with_dead_time(T, L, K):
    t = np.arange(0.0, 8.0, 0.01)
    fit = fit_first_order_dead_time(t, _fopdt(t, T, L, K))
    np.testing.assert_allclose([fit.time_constant_s, fit.delay_s, fit.gain], [T, L, K], rtol=1e-4, atol=1e-4)
    assert fit.rms_residual < 1e-4
    # the model's 90 % rise: L + T ln(K / (K - 0.9)); K = 1: L + T ln 10
    assert fit.rise_90_s == pytest.approx(L + T * math.log(K / (K - 0.9)), rel=1e-3)
    np.testing.assert_allclose(fit.response(t), _fopdt(t, T, L, K), atol=1e-4)


def test_fit_with_the_gain_fixed_and_a_window():
    t = np.arange(0.0, 6.0, 0.01)
    y = _fopdt(t, 0.5, 0.1) + 0.05 * np.where(t > 3.0, 1.0, 0.0)      # a change after the window
    fit = fit_first_order_dead_time(t, y, window_s=3.0, gain=1.0)
    assert fit.gain == 1.0 and fit.window_s == pytest.approx(3.0)
    np.testing.assert_allclose([fit.time_constant_s, fit.delay_s], [0.5, 0.1], atol=1e-4)


def test_two_point_method_agrees_on_a_true_first_order_response():
    t = np.arange(0.0, 6.0, 0.001)
    tp = two_point_fit(t, _fopdt(t, 0.4, 0.12))
    np.testing.assert_allclose([tp.time_constant_s, tp.delay_s], [0.4, 0.12], atol=2e-3)


def test_step_figures_by_hand():
    t = np.arange(0.0, 10.0, 0.001)
    f = step_figures(t, _fopdt(t, 0.5, 0.2))
    assert f.rise_90_s == pytest.approx(0.2 + 0.5 * math.log(10.0), abs=2e-3)          # 1.351 s
    assert f.rise_10_90_s == pytest.approx(0.5 * math.log(9.0), abs=2e-3)              # 1.099 s
    assert f.overshoot_frac == 0.0
    assert f.settling_2pct_s == pytest.approx(0.2 + 0.5 * math.log(50.0), abs=2e-3)    # 2.156 s
    # a second-order underdamped response: overshoot exp(-pi zeta / sqrt(1 - zeta^2))
    zeta, wn = 0.5, 4.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    g = step_figures(t, y)
    assert g.overshoot_frac == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), abs=1e-4)
    assert g.peak_s == pytest.approx(math.pi / wd, abs=2e-3)


def test_fit_refuses_what_it_cannot_fit():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ConfigError, match="never reaches half the step"):
        fit_first_order_dead_time(t, 0.3 * np.ones_like(t))
    with pytest.raises(ConfigError, match="matching 1-D arrays"):
        fit_first_order_dead_time(t, t[:-1])
    with pytest.raises(ConfigError, match="window_s = 0: expected a number of seconds > 0"):
        fit_first_order_dead_time(t, _fopdt(t, 0.1, 0.0), window_s=0)


# ------------------------------------------------------------------ the real plant
@pytest.fixture(scope="module")
def identified():
    return {name: identify(fly_step_response("qav250", velocity_loop=name, axis="north", speed_m_s=1.0,
                                             duration_s=6.0))
            for name in VELOCITY_LOOPS}


def test_px4_default_is_a_slower_loop_than_stiff(identified):
    px4, stiff = identified["px4_default"], identified["stiff"]
    assert px4.fit.time_constant_s > 1.5 * stiff.fit.time_constant_s
    assert px4.figures.rise_90_s > 1.5 * stiff.figures.rise_90_s
    # stock PX4 gains are damped (no overshoot); the stiff ones overshoot a little
    assert px4.figures.overshoot_frac < 0.01 < stiff.figures.overshoot_frac < 0.15
    for r in (px4, stiff):
        assert 0.0 <= r.fit.delay_s < 0.3 and 0.9 < r.fit.gain < 1.1 and r.fit.rms_residual < 0.05
        # the two-point method sees the same loop
        assert r.two_point.time_constant_s == pytest.approx(r.fit.time_constant_s, rel=0.15)


def test_the_stiff_step_is_the_plant_acceptance_figure(identified):
    # docs/plant.md: 0 -> 2 m/s north reaches 90 % in 0.66 s on the stiff loop; 1 m/s is the same loop
    assert identified["stiff"].figures.rise_90_s < 1.0


# ------------------------------------------------------------------ the loop's answer to the wind
def test_a_wind_step_pushes_the_vehicle_and_the_velocity_integrator_takes_it_back(tmp_path, monkeypatch):
    """The JSBSim QAV250 hovering on a zero-velocity setpoint in a 1 m/s wind step: it starts at rest, is
    pushed downwind (the rotor drag), and PX4's velocity integrator takes the push back; the stock loop
    lets more through, for longer, than the stiff one; north and east alike (a symmetric airframe). Flown
    here, not read from the cache of earlier runs."""
    from etasmc_sitl.plant import identify
    from etasmc_sitl.plant.identify import fly_wind_step_response, wind_response

    monkeypatch.setenv(identify.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(identify, "_WIND_RESPONSES", {})

    stock = wind_response("qav250", "px4_default")
    stiff = wind_response("qav250", "stiff")
    for r in (stock, stiff):
        k = np.asarray(r.north)
        assert r.sample_s == 0.05 and k.size == 601
        assert abs(k[0]) < 1e-3 and k.max() > 0.05                   # at rest at the step, then pushed downwind
        assert abs(k[-1]) < 0.1 * k.max()                             # 30 s later: taken back
        np.testing.assert_allclose(r.east, r.north, atol=0.02 * k.max())
    assert max(stock.north) > max(stiff.north)
    assert sum(stock.north) > sum(stiff.north)                        # the stock loop lets the wind push further
    assert wind_response("qav250", "px4_default") is stock            # flown once per key
    # twice the wind, twice the push: the superposition the diagnostics rely on
    r2 = fly_wind_step_response("qav250", velocity_loop="px4_default", wind_m_s=2.0, duration_s=5.0)
    np.testing.assert_allclose(r2.normalised, stock.north[: r2.t_s.size], atol=0.02 * max(stock.north))
    with pytest.raises(ConfigError, match="'north', 'east'"):
        fly_wind_step_response("qav250", velocity_loop="px4_default", axis="up")
