"""The sensitivity study's report and figures from its run folder, and `etasmc-sitl sensitivity` end to end."""

import dataclasses
from pathlib import Path

import pytest

from analysis.sensitivity import report, write_report
from etasmc_sitl.cli import main
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario
from etasmc_sitl.numerics.sensitivity import Grids, run_sensitivity
from etasmc_sitl.runlog.sensitivity import read_sensitivity_run, write_sensitivity_run

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
TINY = Grids(beta=(5.0, 10.0), tau=(0.2, 0.35, 0.5), alg37_beta=(10.0,), k1_factor=(1.5, 2.0),
             rho_b_fraction=(0.3, 0.5), d_factor=(0.5, 1.0), d_k1_factor=(1.5, 2.0), d_rho_b_fraction=(0.5,),
             eps=(0.35,), budgets=(100, 300, 1000))


def short(duration_s=4.0):
    return dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=duration_s))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("sens")
    sc = short()
    r = run_sensitivity(sc, TINY, progress=False)
    write_sensitivity_run(out, r.tables(), r.summary(), sc.to_toml())
    return out, r


def test_figures_and_report_from_the_folder(folder):
    out, r = folder
    files = write_report(out)
    for name in ("sensitivity_beta_tau.png", "sensitivity_alg37_knobs.png", "sensitivity_alg37_D.png", "pareto.png",
                 "sign_chattering.png", "report.md"):
        assert out / name in files and (out / name).stat().st_size > 0, name
    text = (out / "report.md").read_text()
    for heading in ("## The scenario as written", "## (a)", "## (a')", "## (b)", "## (c)", "## (d)"):
        assert heading in text
    # the report of the folder is the report of the run: the numbers survive the CSV round trip
    assert f"{r.max_abs_d:.4f}" in text
    assert report(read_sensitivity_run(out)) == text


def test_command_line(tmp_path, capsys):
    path = tmp_path / "short.toml"
    path.write_text(short(1.5).to_toml())
    assert main(["sensitivity", "--scenario", str(path), "--out", str(tmp_path / "out"), "--grid", "quick",
                 "--no-plots", "--no-progress"]) == 0
    assert (tmp_path / "out" / "report.md").is_file()
    assert "## (d) Pure sign()" in capsys.readouterr().out


def test_command_line_bad_scenario(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[time]\nnot_a_key = 1\n")
    assert main(["sensitivity", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not_a_key" in capsys.readouterr().err
