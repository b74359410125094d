"""The values of study files, for both study kinds: one `[vary]` entry, whole numbers, the list of algorithms.

Every dimension under `[vary]` is written one of three ways:

    tau = 0.35                      # fixed
    tau = [0.2, 0.35, 0.5]          # one value drawn per scenario, uniformly among these (or a grid axis)
    tau = {min = 0.2, max = 0.5}    # drawn uniformly in [min, max] (integers: min..max inclusive);
                                    # add `log = true` for log-uniform

Numbers are checked with `etasmc_sitl.validate`; every refusal names the key, the value and what is accepted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.validate import in_range

FORMS = ("a number, a non-empty list of numbers (one drawn per scenario) or a table "
         "{min = .., max = .. [, log = true]}")


@dataclass(frozen=True)
class Dimension:
    """One varied quantity: `values` to choose among, or a [lo, hi] interval (uniform or log-uniform)."""

    name: str
    values: tuple[float, ...] = ()
    lo: float = math.nan
    hi: float = math.nan
    log: bool = False
    integer: bool = False

    @property
    def is_range(self) -> bool:
        return not self.values

    @property
    def varies(self) -> bool:
        return len(self.values) > 1 or (self.is_range and self.lo < self.hi)

    @property
    def smallest(self) -> float:
        return min(self.values) if self.values else self.lo

    @property
    def largest(self) -> float:
        return max(self.values) if self.values else self.hi

    def sample(self, rng: np.random.Generator) -> float | int:
        """One draw. A fixed value consumes no randomness."""
        if self.values:
            v = self.values[0] if len(self.values) == 1 else self.values[int(rng.integers(len(self.values)))]
        elif self.integer:
            v = int(rng.integers(int(self.lo), int(self.hi) + 1))
        elif self.log:
            v = float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))
        else:
            v = float(rng.uniform(self.lo, self.hi))
        return int(v) if self.integer else float(v)

    def sample_many(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.array([self.sample(rng) for _ in range(n)], dtype=float)

    def describe(self) -> str:
        if self.values:
            return ", ".join(f"{v:g}" for v in self.values) if len(self.values) > 1 else f"{self.values[0]:g}"
        return f"{'log-' if self.log else ''}uniform [{self.lo:g}, {self.hi:g}]"


@dataclass(frozen=True)
class Choice:
    """A text dimension (a wind file): one value, or a list to choose among (grid axis or uniform draw)."""

    name: str
    values: tuple[str, ...]

    @property
    def varies(self) -> bool:
        return len(self.values) > 1

    def sample(self, rng: np.random.Generator) -> str:
        return self.values[0] if len(self.values) == 1 else self.values[int(rng.integers(len(self.values)))]

    def describe(self) -> str:
        return ", ".join(repr(v) for v in self.values)


def dimension(name: str, value: Any, *, lo: float, lo_open: bool = False, hi: float = math.inf,
              hi_open: bool = False, integer: bool = False) -> Dimension:
    """Parse one `[vary]` entry. Every value (or both ends of a range) must lie in the accepted interval."""
    accepted = (f"{'integers' if integer else 'numbers'} in {'(' if lo_open else '['}{lo:g}, "
                f"{hi:g}{')' if hi_open or math.isinf(hi) else ']'}")

    def number(v: Any, what: str) -> float:
        try:
            f = in_range(name, v, lo, hi, lo_open=lo_open, hi_open=hi_open)
        except ConfigError:
            f = math.nan
        if math.isnan(f) or (integer and not f.is_integer()):
            raise ConfigError(f"{name} = {value!r}: {what} {v!r} is not accepted; accepted: {accepted}")
        return f

    if isinstance(value, dict):
        unknown = sorted(set(value) - {"min", "max", "log"})
        if unknown or "min" not in value or "max" not in value:
            raise ConfigError(f"{name} = {value!r}: a range needs exactly the keys min, max (and optionally log)"
                              f"{'; unknown: ' + ', '.join(unknown) if unknown else ''}")
        a, b = number(value["min"], "min"), number(value["max"], "max")
        if a > b:
            raise ConfigError(f"{name} = {value!r}: an empty range (min {a:g} > max {b:g}); accepted: min <= max")
        log = value.get("log", False)
        if not isinstance(log, bool):
            raise ConfigError(f"{name} = {value!r}: log = {log!r}; accepted: true or false")
        if log and (a <= 0 or integer):
            raise ConfigError(f"{name} = {value!r}: log = true needs a real-valued range with min > 0")
        return Dimension(name, (), a, b, log, integer)
    if isinstance(value, (list, tuple)):
        if not value:
            raise ConfigError(f"{name} = []: an empty list; accepted: {FORMS}")
        return Dimension(name, tuple(number(v, "value") for v in value), integer=integer)
    return Dimension(name, (number(value, "value"),), integer=integer)


def algorithm_list(value: Any) -> list[str]:
    """A non-empty list of the registry's algorithm names (laws.registry.ALGORITHMS), without repeats."""
    if (not isinstance(value, list) or not value or any(a not in ALGORITHMS for a in value)
            or len(set(value)) != len(value)):
        raise ConfigError(f"algorithms = {value!r}: expected a non-empty list without repeats of "
                          f"{', '.join(map(repr, ALGORITHMS))}")
    return list(value)
