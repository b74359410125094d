"""runlog.observer: the wind-induced disturbance from a truth table (drag fit, first-order model) and the
observer's tracking of it."""

import math

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.observer import D_WIND, drag_fit, observer_tracking, wind_disturbance

MASS = 0.8
C = 0.25          # N s/m, the drag law F = C (w - v)
TAU = 0.5


def _truth(T=2000, dt=0.01) -> pd.DataFrame:
    t = np.arange(T) * dt
    wind_e = np.where(t > 5.0, 3.0, 0.0)                 # a gust toward east from t = 5 s
    vel_n = 0.5 * np.sin(0.7 * t)                         # the vehicle moves north and back
    rows = {"vehicle_time_s": t, "sysid": 1, "vel_north_m_s": vel_n, "vel_east_m_s": np.zeros(T),
            "vel_down_m_s": np.zeros(T), "wind_north_m_s": np.zeros(T), "wind_east_m_s": wind_e,
            "wind_down_m_s": np.zeros(T)}
    df = pd.DataFrame(rows)
    df["wind_force_north_n"] = C * (0.0 - vel_n)
    df["wind_force_east_n"] = C * wind_e
    df["wind_force_down_n"] = 0.0
    return df


def test_the_drag_law_is_fitted_from_the_truth():
    c, r2 = drag_fit(_truth())
    assert c == pytest.approx(C, rel=1e-9) and r2 == pytest.approx(1.0)


def test_d_wind_is_the_gust_through_the_first_order_model():
    truth = _truth()
    w = wind_disturbance(truth, {1: MASS}, TAU)
    t = w["vehicle_time_s"].to_numpy()
    # a step of acceleration a = C w / m on paper x (east) from 5 s: d = a T (1 - exp(-(t - 5)/T)), one
    # truth sample late (zero-order hold)
    a = C * 3.0 / MASS
    want = np.where(t > 5.0 + 0.01, a * TAU * (1 - np.exp(-(t - 5.0 - 0.01) / TAU)), 0.0)
    np.testing.assert_allclose(w["d_wind_x_m_s"], want, atol=1e-9)
    assert np.allclose(w["d_wind_y_m_s"], 0.0)            # the north motion is still-air drag, not wind
    with pytest.raises(ValueError, match="loop_tau_s"):
        wind_disturbance(truth, {1: MASS}, 0.0)
    assert wind_disturbance(truth, {}, TAU).empty          # no mass: nothing to say


def test_tracking_of_a_perfect_and_of_a_silent_observer():
    truth = _truth()
    w = wind_disturbance(truth, {1: MASS}, TAU)
    ticks = w.iloc[::2].reset_index(drop=True)
    rec = pd.DataFrame({"algorithm": "proposed", "follower": 1, "sysid": 1,
                        "vehicle_time_s": ticks["vehicle_time_s"]})
    rec[["dh_x_m_s", "dh_y_m_s", "dh_z_m_s"]] = ticks[D_WIND].to_numpy()
    perfect = observer_tracking(rec, w)
    assert perfect["corr_d_dh_x"].iloc[0] == pytest.approx(1.0)
    assert perfect["rms_d_minus_dh_x_m_s"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(perfect["corr_d_dh_y"].iloc[0])      # no wind on y: nothing to correlate
    silent = rec.assign(dh_x_m_s=0.0)
    s = observer_tracking(silent, w)
    assert s["rms_d_minus_dh_x_m_s"].iloc[0] == pytest.approx(s["rms_d_x_m_s"].iloc[0])
    assert set(s.columns) <= set(dictionary.columns(dictionary.OBSERVER_TRACKING))
    # a baseline (no observer: dh NaN) has no row
    assert observer_tracking(rec.assign(dh_x_m_s=np.nan), w).empty
