"""etasmc_sitl.validate, the one set of value checks: each returns the value or names key, value and what is accepted."""

import math

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.validate import array, choice, finite, in_range, integer, number, positive


def test_number_takes_numbers_only():
    assert number("x", 2) == 2.0 and number("x", 2.5) == 2.5 and math.isnan(number("x", float("nan")))
    for bad in (True, "5", b"5", None, [1.0]):
        with pytest.raises(ConfigError, match=r"x = .*: expected a number"):
            number("x", bad)


def test_finite():
    assert finite("x", -3) == -3.0
    for bad in (math.inf, -math.inf, math.nan, "1"):
        with pytest.raises(ConfigError, match=r"x = .*: expected a (finite )?number"):
            finite("x", bad)


def test_positive_and_in_range():
    assert positive("dt_s", 0.1) == 0.1 and positive("n", 0, allow_zero=True) == 0.0
    for bad in (0, -1, math.inf, math.nan):
        with pytest.raises(ConfigError, match=r"dt_s = .*: expected a finite number > 0"):
            positive("dt_s", bad)
    assert in_range("p", 0.0, 0.0, 1.0, lo_open=False) == 0.0
    with pytest.raises(ConfigError, match=r"p = 1.0: expected a number in \(0.0, 1.0\)"):
        in_range("p", 1.0, 0.0, 1.0)


def test_integer():
    assert integer("seed", 0, 0) == 0 and integer("k", 3, 1, 3) == 3
    for bad in (-1, 2.0, True, "3"):
        with pytest.raises(ConfigError, match=rf"seed = {bad!r}: expected an integer >= 0".replace("(", r"\(")):
            integer("seed", bad, 0)
    with pytest.raises(ConfigError, match=r"k = 4: expected an integer in \[1, 3\]"):
        integer("k", 4, 1, 3)


def test_array_and_choice():
    a = array("delta", [[0, 1, 2]], (None, 3))
    assert a.shape == (1, 3) and not a.flags.writeable
    np.testing.assert_array_equal(a, [[0.0, 1.0, 2.0]])
    with pytest.raises(ConfigError, match=r"delta: shape \(2,\) given, expected \(n, 3\)"):
        array("delta", [1, 2], (None, 3))
    with pytest.raises(ConfigError, match="every entry must be finite"):
        array("v", [1.0, math.nan], (2,))
    with pytest.raises(ConfigError, match=r"mode = 'gps': accepted values are 'a', 'b'"):
        choice("mode", "gps", ("a", "b"))
