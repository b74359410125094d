"""runlog.sensitivity: a sensitivity run folder written and read back."""

import pandas as pd
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.sensitivity import TABLES, read_sensitivity_run, write_sensitivity_run


def _tables():
    """Each table with three of its own columns (the data dictionary's): a number, a flag, a text."""
    from etasmc_sitl.runlog import dictionary

    out = {}
    for k, name in TABLES.items():
        a, b, c = dictionary.columns(name)[:3]
        out[k] = pd.DataFrame({a: [1.0, 2.5], b: [True, False], c: ["x", "y"]})
    return out


def test_round_trip(tmp_path):
    summary = {"name": "s", "max_abs_d": 0.64, "time": {"duration_s": 4.0}, "alg37": {"K1": 1.3}}
    paths = write_sensitivity_run(tmp_path, _tables(), summary, "name = 's'\n")
    assert {p.name for p in paths} == {*TABLES.values(), "summary.json", "config.toml"}
    run = read_sensitivity_run(tmp_path)
    assert run.max_abs_d == 0.64 and run.scenario.time.duration_s == 4.0 and run.scenario.alg37.K1 == 1.3
    for key in TABLES:
        pd.testing.assert_frame_equal(getattr(run, key), _tables()[key])


def test_a_column_outside_the_dictionary_is_refused(tmp_path):
    from etasmc_sitl.errors import RecordError

    tables = _tables()
    tables["pareto"] = tables["pareto"].assign(D=1.0)      # the old name of alg37_D
    with pytest.raises(RecordError, match=r"pareto.csv: column\(s\) 'D' are not in the data dictionary"):
        write_sensitivity_run(tmp_path, tables, {}, "")


def test_refusals(tmp_path):
    with pytest.raises(ConfigError, match=r"tables \['sign_window'\] missing"):
        write_sensitivity_run(tmp_path, {k: v for k, v in _tables().items() if k != "sign_window"}, {}, "")
    with pytest.raises(ConfigError, match="not a sensitivity run folder"):
        read_sensitivity_run(tmp_path)
