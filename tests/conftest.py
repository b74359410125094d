"""Shared by every test: parallel workers (pytest-xdist, `make test` runs two) look for free ports in ranges of
their own, so two simulators started at once by two workers cannot pick the same block (a block found free is
not reserved: etasmc_sitl.ports). The range goes through the environment, so the processes a test starts (fly,
sim) keep to it too."""

from __future__ import annotations

import os

from etasmc_sitl import ports

_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw") and not os.environ.get(ports.RANGE_ENV):
    _index = int(_worker[2:])
    _count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    _lo, _hi, _step = ports.SEARCH_RANGE
    _width = (_hi - _lo) // max(_count, 1) // _step * _step
    os.environ[ports.RANGE_ENV] = f"{_lo + _index * _width}-{_lo + (_index + 1) * _width}"
