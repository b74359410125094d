"""The one set of value checks of the project: every configuration dataclass validates itself with these.

Each returns the checked value or raises ConfigError whose message names the key, the value given and
what is accepted. Standard library only (numpy is imported by `array`, the one check that builds an
array), so that the pure law modules can validate their parameters without the loader's TOML writer.
"""

from __future__ import annotations

import math
import typing
from typing import TYPE_CHECKING, Any

from etasmc_sitl.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np


def number(name: str, value: Any) -> float:
    """`value` as a float; a boolean, a string or anything else that is not a number is a ConfigError."""
    if isinstance(value, (bool, str, bytes)):
        raise ConfigError(f"{name} = {value!r}: expected a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r}: expected a number") from None


def finite(name: str, value: Any) -> float:
    """Any finite number; otherwise ConfigError naming the key."""
    v = number(name, value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} = {value!r}: expected a finite number")
    return v


def positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """A finite positive number (or >= 0 with allow_zero); otherwise ConfigError naming the key."""
    v = number(name, value)
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ConfigError(f"{name} = {value!r}: expected a finite number {'>= 0' if allow_zero else '> 0'}")
    return v


def in_range(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = True, hi_open: bool = True) -> float:
    v = number(name, value)
    ok_lo = v > lo if lo_open else v >= lo
    ok_hi = v < hi if hi_open else v <= hi
    if not (math.isfinite(v) and ok_lo and ok_hi):
        raise ConfigError(
            f"{name} = {value!r}: expected a number in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
        )
    return v


def array(name: str, value: Any, shape: tuple[int | None, ...], *, positive_entries: bool = False,
          nonnegative: bool = False) -> "np.ndarray":
    """A numeric array of the given shape (None = any length); ConfigError naming the key otherwise."""
    if isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value)):
        raise ConfigError(f"{name} = {value!r}: expected an array of numbers of shape {_shape(shape)}")
    import numpy as np       # here, not at the top: this module needs the standard library only

    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r}: expected an array of numbers of shape {_shape(shape)}") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise ConfigError(f"{name}: shape {a.shape} given, expected {_shape(shape)}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} = {value!r}: every entry must be finite")
    if positive_entries and not np.all(a > 0):
        raise ConfigError(f"{name} = {value!r}: every entry must be > 0")
    if nonnegative and not np.all(a >= 0):
        raise ConfigError(f"{name} = {value!r}: every entry must be >= 0")
    a.setflags(write=False)
    return a


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """A whole number given as an integer (not 2.0, not "2", not True) in [lo, hi]; ConfigError otherwise."""
    ok = isinstance(value, int) and not isinstance(value, bool) and (lo is None or value >= lo) \
        and (hi is None or value <= hi)
    if not ok:
        accepted = f" in [{lo}, {hi}]" if lo is not None and hi is not None else (
            f" >= {lo}" if lo is not None else (f" <= {hi}" if hi is not None else ""))
        raise ConfigError(f"{name} = {value!r}: expected an integer{accepted}")
    return value


def choice(name: str, value: Any, accepted: typing.Iterable[str]) -> str:
    accepted = list(accepted)
    if value not in accepted:
        raise ConfigError(f"{name} = {value!r}: accepted values are {', '.join(map(repr, accepted))}")
    return value
