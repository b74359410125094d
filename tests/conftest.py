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


# the longest files (their flights; `--durations` lists them), longest first: `make test`'s workers take whole
# files in collection order (--dist loadfile), so these go out first and the short files even out the end
LONG_FILES = ("test_fly_sitl.py", "test_fly_decentralized.py", "test_fly_faults.py", "test_fly_safety.py",
              "test_fly_mocap.py", "test_fly_impaired.py", "test_sweep_sitl.py", "test_sim_mavsdk.py",
              "test_wheel.py", "test_ground_logs.py", "test_fly_catch_up.py", "test_shim_fuzz.py",
              "test_fly_lockstep.py", "test_sim_logs.py", "test_sim_px4_parity.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))      # stable: in-file order kept
