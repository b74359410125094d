"""The sign-preserving fractional power `x^eta = sign(x) |x|^eta` and the odd-ratio exponents it needs."""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from etasmc_sitl.errors import ConfigError


def fracpow(x: np.ndarray, eta: float) -> np.ndarray:
    """Element-wise `sign(x) * |x|**eta`: the real odd root when eta is a ratio of odd integers."""
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.abs(x) ** eta


def odd_ratio(name: str, value: object, lo: float = 0.5, hi: float = 1.0) -> Fraction:
    """Parse an exponent given as "p/q" (or [p, q], or an int) that must be a ratio of positive odd
    integers strictly inside (lo, hi). The paper requires eta in (0.5, 1) "strictly the ratio of
    positive odd numbers" below (7)."""
    if isinstance(value, str) and "/" in value:
        try:
            p, q = (int(s) for s in value.split("/"))
        except ValueError:
            raise ConfigError(f"{name} = {value!r}: expected a ratio of odd integers such as \"5/7\"") from None
    elif isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value):
        p, q = value
    else:
        raise ConfigError(
            f"{name} = {value!r}: expected a ratio of positive odd integers written \"p/q\" (e.g. \"5/7\"), "
            f"in ({lo}, {hi})"
        )
    if p <= 0 or q <= 0 or p % 2 == 0 or q % 2 == 0:
        raise ConfigError(f"{name} = {value!r}: numerator and denominator must both be positive odd integers")
    f = Fraction(p, q)
    if not (lo < f < hi):
        raise ConfigError(f"{name} = {value!r} = {float(f):.4g}: must lie strictly inside ({lo}, {hi})")
    return f


def vnorm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (np.linalg.norm's result, at a third of its cost on the tiny
    arrays a law tick of one follower uses)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))
