import pytest

from sweep_helpers import write_study


@pytest.fixture
def tiny_study(tmp_path):
    from etasmc_sitl.sweep.study import load_study

    return load_study(write_study(tmp_path))
