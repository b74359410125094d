import pytest
from sweep_helpers import TWO, write_study

from etasmc_sitl.sweep.study import load_study


@pytest.fixture
def tiny_study(tmp_path):
    return load_study(write_study(tmp_path))


@pytest.fixture
def two_flights(tmp_path):
    """The two-scenario SITL study (sweep_helpers.TWO) and its raw mapping."""
    return load_study(write_study(tmp_path, TWO, "two.toml"))
