"""The fair fan measure (analysis.fan_fair): each windy flight against its calm twin of the same repeat, the
increase and ratio per cell, each law's onset by the study's rule, and the laws compared against the spread."""

import numpy as np
import pandas as pd
import pytest

from analysis.fan_fair import cells, claim, comparisons, onsets, twin_flights
from etasmc_sitl.errors import ConfigError

# fan-zone error per (algorithm, wind) over 2 repeats
E = {("proposed", "calm_turbulence"): (0.26, 0.28), ("proposed", "fan_6ms_1m_turbulence"): (0.30, 0.30),
     ("proposed", "fan_12ms_1m_turbulence"): (0.40, 0.44), ("alg37", "calm_turbulence"): (0.38, 0.40),
     ("alg37", "fan_6ms_1m_turbulence"): (0.45, 0.41), ("alg37", "fan_12ms_1m_turbulence"): (0.70, 0.72)}


def rows(incomplete=None) -> pd.DataFrame:
    out, scenario = [], 0
    winds = ["calm_turbulence", "fan_6ms_1m_turbulence", "fan_12ms_1m_turbulence"]
    for rep in (0, 1):
        for w in winds:
            for alg in ("proposed", "alg37"):
                for f in (1, 2, 3):
                    out.append({"scenario": scenario, "algorithm": alg, "follower": f, "wind": w, "repeat": rep,
                                "seed": 10 + rep, "completed": incomplete != (scenario, alg), "events": 100,
                                "mean_consensus_error_m": 0.2, "fan_zone_mean_error_m": E[(alg, w)][rep]})
            scenario += 1
    return pd.DataFrame(out)


def test_every_windy_flight_is_measured_against_the_calm_flight_of_its_repeat():
    f = twin_flights(rows()).set_index(["repeat", "algorithm", "fan_outlet_speed_m_s"])
    np.testing.assert_allclose(f.loc[(1, "alg37", 12.0), ["calm_fan_zone_mean_error_m", "increase_m", "ratio"]]
                               .to_numpy(float), [0.40, 0.32, 1.8])
    assert f.loc[(0, "proposed", 6.0), "calm_seed"] == 10


def test_cells_onsets_and_the_comparison_follow_the_rule():
    c = cells(twin_flights(rows()))
    a12 = c[(c["algorithm"] == "alg37") & (c["fan_outlet_speed_m_s"] == 12)].iloc[0]
    np.testing.assert_allclose([a12["increase_m_median"], a12["increase_m_range"]], [0.32, 0.0], atol=1e-12)
    on = onsets(c)
    assert on == {"proposed": None, "alg37": 12.0}          # alg37's 0.32 m > 0.25 m; proposed's 0.15 m is not
    assert claim(on) == "Alg 37 degrades first"
    cmp_ = comparisons(c).set_index("fan_outlet_speed_m_s")
    # at 6 m/s: proposed +0.04 / +0.02 (median 0.03, range 0.02), Alg 37 +0.07 / +0.01 (0.04, 0.06): within
    assert cmp_.loc[6.0, "verdict"] == "within spread"
    assert cmp_.loc[12.0, "verdict"] == "Alg 37's increase larger"


def test_an_incomplete_flight_counts_as_degraded_and_twins_must_be_unique():
    c = cells(twin_flights(rows(incomplete=(1, "proposed"))))   # proposed's 6 m/s flight of repeat 0
    assert onsets(c)["proposed"] == 6.0
    assert claim({"proposed": 6.0, "alg37": 12.0}) == "the proposed law degrades first"
    assert claim({"proposed": None, "alg37": None}) == "neither degrades"
    twice = rows()
    twice.loc[twice["wind"] == "fan_6ms_1m_turbulence", "wind"] = "calm_turbulence"
    with pytest.raises(ConfigError, match="more than one calm flight"):
        twin_flights(twice)
    odd = rows()
    odd.loc[odd["wind"] == "fan_6ms_1m_turbulence", "wind"] = "gusts"
    with pytest.raises(ConfigError, match="not a scaled fan"):
        twin_flights(odd)
    # a calm twin that did not complete leaves its repeat's windy flights out of the cell (no increase to take)
    c = cells(twin_flights(rows(incomplete=(0, "alg37")))).query("algorithm == 'alg37'")
    assert (c["completed"] == 1).all() and (c["repeats"] == 2).all()
    assert onsets(c)["alg37"] == 6.0                            # fewer completed than flown: degraded
