"""Values of study files: one [vary] entry in each of its three forms, its draws, its refusals; integers; the
list of algorithms is the registry's."""

import math

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.sweep.values import Choice, Dimension, algorithm_list, dimension


def test_the_three_forms_of_a_dimension():
    fixed = dimension("tau", 0.35, lo=0, lo_open=True)
    assert fixed == Dimension("tau", (0.35,)) and not fixed.varies and fixed.describe() == "0.35"
    listed = dimension("tau", [0.2, 0.5], lo=0, lo_open=True)
    assert listed.values == (0.2, 0.5) and listed.varies and (listed.smallest, listed.largest) == (0.2, 0.5)
    ranged = dimension("tau", {"min": 0.2, "max": 0.5}, lo=0, lo_open=True)
    assert ranged.is_range and (ranged.lo, ranged.hi, ranged.log) == (0.2, 0.5, False)
    assert ranged.describe() == "uniform [0.2, 0.5]"
    logr = dimension("tau", {"min": 0.1, "max": 10, "log": True}, lo=0, lo_open=True)
    assert logr.describe() == "log-uniform [0.1, 10]"
    assert dimension("n", {"min": 2, "max": 2}, lo=1, integer=True).varies is False


def test_draws_stay_in_their_dimension_and_a_fixed_value_draws_nothing():
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert dimension("tau", 0.35, lo=0).sample(rng) == 0.35 and rng.bit_generator.state == state
    ints = [dimension("n", {"min": 3, "max": 5}, lo=1, integer=True).sample(rng) for _ in range(200)]
    assert set(ints) == {3, 4, 5} and all(isinstance(i, int) for i in ints)
    logs = dimension("x", {"min": 0.01, "max": 100, "log": True}, lo=0).sample_many(rng, 2000)
    assert logs.min() >= 0.01 and logs.max() <= 100
    assert np.mean(np.log10(logs) < 0) == pytest.approx(0.5, abs=0.05)   # log-uniform: half below 1
    assert Choice("wind", ("", "fan.toml")).varies and Choice("wind", ("",)).sample(rng) == ""


@pytest.mark.parametrize("value, kw, match", [
    ([0.3, -1], {"lo": 0, "lo_open": True}, r"tau = \[0.3, -1\]: value -1 is not accepted; accepted: numbers in \(0, inf\)"),
    (0, {"lo": 0, "lo_open": True}, r"tau = 0: value 0 is not accepted"),
    (1.0, {"lo": 0, "hi": 1, "hi_open": True}, r"accepted: numbers in \[0, 1\)"),
    (math.nan, {"lo": 0}, r"value nan is not accepted"),
    (True, {"lo": 0}, r"value True is not accepted"),
    ("fast", {"lo": 0}, r"value 'fast' is not accepted"),
    ([2.5], {"lo": 1, "integer": True}, r"value 2.5 is not accepted; accepted: integers in \[1, inf\)"),
    ({"min": -1, "max": 3}, {"lo": 0, "integer": True}, r"min -1 is not accepted"),
    ({"min": 0.5, "max": 0.2}, {"lo": 0}, r"an empty range \(min 0.5 > max 0.2\); accepted: min <= max"),
    ({"min": 0.2}, {"lo": 0}, r"a range needs exactly the keys min, max"),
    ({"min": 0.2, "max": 1, "log": "yes"}, {"lo": 0}, r"log = 'yes'; accepted: true or false"),
    ({"min": 1, "max": 3, "log": True}, {"lo": 1, "integer": True}, r"log = true needs a real-valued range"),
    ([], {"lo": 0}, r"tau = \[\]: an empty list; accepted: a number, a non-empty list"),
])
def test_refused_dimensions_name_the_key_the_value_and_what_is_accepted(value, kw, match):
    with pytest.raises(ConfigError, match=match):
        dimension("tau", value, **kw)


def test_the_algorithms_are_the_registrys():
    assert algorithm_list(list(ALGORITHMS)) == list(ALGORITHMS)
    accepted = ", ".join(map(repr, ALGORITHMS))
    for bad in (["alg99"], [], ["proposed", "proposed"], "proposed"):
        with pytest.raises(ConfigError, match=rf"expected a non-empty list without repeats of {accepted}$"):
            algorithm_list(bad)
