"""Study files: `mode` picks the kind (numerical by default), the loader refuses a bad mode and keys it sets."""

import pytest
from sweep_helpers import ROOT, TINY, TWO, write_study

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sweep.numerical import NumericalStudy
from etasmc_sitl.sweep.sitl import SitlStudy
from etasmc_sitl.sweep.study import load_study, study_from_dict


def test_mode_picks_the_kind(tmp_path):
    assert type(load_study(write_study(tmp_path, TINY))[0]) is NumericalStudy
    assert type(load_study(write_study(tmp_path, 'mode = "numerical"\n' + TINY))[0]) is NumericalStudy
    study, raw = load_study(write_study(tmp_path, TWO))
    assert type(study) is SitlStudy and raw["mode"] == "sitl"          # the raw mapping keeps every key
    assert type(load_study(ROOT / "missions" / "study_sitl.toml")[0]) is SitlStudy
    assert type(load_study(ROOT / "missions" / "study_robustness.toml")[0]) is NumericalStudy


@pytest.mark.parametrize("data, match", [
    ({"mode": "hardware", "base": "x.toml"}, r"where: mode = 'hardware': accepted values are 'numerical', 'sitl'"),
    ({"mode": ["sitl"], "base": "x.toml"}, r"mode = \['sitl'\]: accepted values are"),
    ({"base": "x.toml", "base_dir": "/"}, r"where: unknown key 'base_dir' \(it is set from the study file's folder\)"),
    ([1, 2], r"where: expected a table"),
])
def test_the_loader_refuses(data, match):
    with pytest.raises(ConfigError, match=match):
        study_from_dict(data, where="where")


def test_paths_are_relative_to_the_study_file(tmp_path):
    (tmp_path / "base.toml").write_text((ROOT / "missions" / "numerical_study.toml").read_text())
    text = TINY.replace(f'base = "{ROOT / "missions" / "numerical_study.toml"}"', 'base = "base.toml"')
    study, _ = load_study(write_study(tmp_path, text))
    assert study.base == "base.toml" and study.base_dir == str(tmp_path)
