"""runlog.observer: the wind-induced disturbance from a truth table (the wind superposed through the
vehicles' wind-step response) and the observer's tracking of it."""

import math

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.observer import D_WIND, observer_tracking, wind_disturbance, wind_induced_velocity

DT = 0.05
K_T = np.arange(0, 10.0 + DT / 2, DT)
# a made-up step response with a PI loop's shape: pushed, then taken back
RESPONSE = {"sample_s": DT, "north": (0.2 * K_T * np.exp(-K_T)).tolist(), "east": (0.1 * K_T * np.exp(-K_T)).tolist()}


def _truth(T=1000, dt=0.02) -> pd.DataFrame:
    t = np.arange(T) * dt + 3.0
    wind_e = np.where(t >= 8.0, 3.0, 0.0)                # a gust toward east from t = 8 s
    rows = {"vehicle_time_s": t, "sysid": 1, "wind_north_m_s": np.zeros(T), "wind_east_m_s": wind_e,
            "wind_down_m_s": np.zeros(T)}
    return pd.DataFrame(rows)


def test_a_wind_step_gives_the_step_response_scaled_and_two_steps_add():
    t = np.arange(0, 30.0, DT)
    w = np.zeros((t.size, 2))
    w[t >= 2.0 - 1e-9, 0] = 2.0
    v = wind_induced_velocity(t, w, RESPONSE)
    k = np.interp(t - 2.0, K_T, RESPONSE["north"], left=0.0)      # past its end: its last value
    np.testing.assert_allclose(v[:, 0], 2.0 * k, atol=1e-9)
    assert np.allclose(v[:, 1], 0.0)
    w2 = w.copy()
    w2[t >= 12.0 - 1e-9, 0] -= 2.0                                  # and the wind drops again at 12 s
    v2 = wind_induced_velocity(t, w2, RESPONSE)
    k2 = np.interp(t - 12.0, K_T, RESPONSE["north"], left=0.0)
    np.testing.assert_allclose(v2[:, 0], 2.0 * (k - k2), atol=1e-9)
    # a wind blowing from the first sample on counts as a step from calm there
    v3 = wind_induced_velocity(t, np.full((t.size, 2), 1.0), RESPONSE)
    np.testing.assert_allclose(v3[:, 1], np.interp(t, K_T, RESPONSE["east"]), atol=1e-9)


def test_d_wind_is_in_the_paper_frame_and_bad_input_is_refused():
    w = wind_disturbance(_truth(), RESPONSE)
    t = w["vehicle_time_s"].to_numpy()
    want = 3.0 * np.interp(t - 8.0, K_T, RESPONSE["east"], left=0.0)
    np.testing.assert_allclose(w["d_wind_x_m_s"], want, atol=1e-6)        # east is the paper's x
    assert np.allclose(w["d_wind_y_m_s"], 0.0) and np.allclose(w["d_wind_z_m_s"], 0.0)
    with pytest.raises(ConfigError, match="sample_s"):
        wind_disturbance(_truth(), {"north": [0, 1]})
    with pytest.raises(ConfigError, match="one length >= 2"):
        wind_disturbance(_truth(), {**RESPONSE, "east": [0.0]})
    with pytest.raises(ConfigError, match="times must increase"):
        wind_induced_velocity([0.0, 0.0, 1.0], np.zeros((3, 2)), RESPONSE)


def test_tracking_of_a_perfect_and_of_a_silent_observer():
    truth = _truth()
    w = wind_disturbance(truth, RESPONSE)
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
