"""The one registry of the consensus laws: every algorithm the project flies or simulates, by name.

`ALGORITHMS` is the one list of their names (in the order tables and figures show them); `check(name)`
refuses any other name with the accepted ones. The law objects themselves (parameters type, init,
decide, advance) are added here as the engines, the fleet and the missions move onto them.
"""

from __future__ import annotations

from etasmc_sitl.errors import ConfigError

ALGORITHMS: tuple[str, ...] = ("proposed", "alg37", "alg27")


def check(name: str, what: str = "algorithm") -> str:
    """`name` if it is a known algorithm, else ConfigError naming it and the accepted ones."""
    if name not in ALGORITHMS:
        raise ConfigError(f"{what} {name!r}: accepted are {', '.join(ALGORITHMS)}")
    return name
