"""The sign-preserving fractional power x^eta = sign(x)|x|^eta and the odd-ratio exponent parser."""

from fractions import Fraction

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.power import fracpow, odd_ratio


def test_fracpow_hand_values():
    # 128^(5/7) = (2^7)^(5/7) = 2^5 = 32; the odd root keeps the sign: (-128)^(5/7) = -32.
    # 8^(5/7) = 2^(15/7) = 4 * 2^(1/7) = 4 * 1.1040895137 = 4.4163580549.
    # 32^(3/5) = (2^5)^(3/5) = 2^3 = 8.
    np.testing.assert_allclose(fracpow(np.array([128.0, -128.0, 8.0, -8.0]), 5 / 7),
                               [32.0, -32.0, 4.4163580549, -4.4163580549], rtol=1e-10)
    np.testing.assert_allclose(fracpow(np.array([32.0, -32.0]), 3 / 5), [8.0, -8.0], rtol=1e-12)


def test_fracpow_zero_and_one():
    # 0^eta = 0 (no NaN, no warning), +-1^eta = +-1
    np.testing.assert_array_equal(fracpow(np.array([0.0, -0.0, 1.0, -1.0]), 5 / 7), [0.0, 0.0, 1.0, -1.0])


def test_fracpow_is_odd_and_keeps_shape():
    x = np.linspace(-3.0, 3.0, 12).reshape(2, 2, 3)
    y = fracpow(x, 5 / 7)
    assert y.shape == x.shape
    np.testing.assert_allclose(fracpow(-x, 5 / 7), -y)
    np.testing.assert_array_equal(np.sign(y), np.sign(x))


def test_fracpow_accepts_scalars_and_lists():
    np.testing.assert_allclose(fracpow(-128, 5 / 7), -32.0)
    np.testing.assert_allclose(fracpow([128.0, 0.0], 5 / 7), [32.0, 0.0])


@pytest.mark.parametrize("value, expected", [
    ("5/7", Fraction(5, 7)),
    ("5/9", Fraction(5, 9)),        # 0.5556: odd/odd inside (0.5, 1), accepted
    ("7/9", Fraction(7, 9)),
    ([5, 7], Fraction(5, 7)),
    ((3, 5), Fraction(3, 5)),
    ("15/21", Fraction(5, 7)),      # both odd, reduces to 5/7
])
def test_odd_ratio_accepts(value, expected):
    assert odd_ratio("eta", value) == expected


@pytest.mark.parametrize("value, match", [
    ("4/7", r"eta = '4/7': numerator and denominator must both be positive odd integers"),
    ("5/8", r"eta = '5/8': numerator and denominator must both be positive odd integers"),
    ("-5/7", r"numerator and denominator must both be positive odd integers"),
    ("9/7", r"eta = '9/7' = 1\.286: must lie strictly inside \(0\.5, 1\.0\)"),
    ("7/7", r"must lie strictly inside \(0\.5, 1\.0\)"),    # = 1, the open bound
    ("1/3", r"eta = '1/3' = 0\.3333: must lie strictly inside \(0\.5, 1\.0\)"),
    (0.7, r"eta = 0\.7: expected a ratio of positive odd integers written \"p/q\""),
    (1, r"eta = 1: expected a ratio of positive odd integers"),
    ("a/b", r"eta = 'a/b': expected a ratio of odd integers such as \"5/7\""),
    ("5/7/9", r"expected a ratio of odd integers"),
    ([5.0, 7.0], r"expected a ratio of positive odd integers"),
])
def test_odd_ratio_refuses(value, match):
    with pytest.raises(ConfigError, match=match):
        odd_ratio("eta", value)


def test_odd_ratio_custom_range():
    # Algorithm 27's alpha lives in (0, 1): 1/3 is fine there
    assert odd_ratio("alpha", "1/3", 0.0, 1.0) == Fraction(1, 3)
    with pytest.raises(ConfigError, match=r"alpha = '1/1' = 1: must lie strictly inside \(0\.0, 1\.0\)"):
        odd_ratio("alpha", "1/1", 0.0, 1.0)
