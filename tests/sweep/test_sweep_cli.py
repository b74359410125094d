"""`etasmc-sitl sweep` end to end on a tiny study (in-process and on a one-worker LocalCluster), and its
refusals: a bad --scheduler address, an unreachable scheduler, a bad study file, --retry-failed for a numerical
study (exit 2 with a message)."""

import re

import pandas as pd
import pytest
from sweep_helpers import TINY, TWO, rows_in_process, write_study

from etasmc_sitl.cli import main
from etasmc_sitl.runlog.sweep import read_manifest, read_rows
from etasmc_sitl.sweep.study import load_study


def test_sweep_in_process_end_to_end_with_report(tmp_path, capsys):
    study_file = write_study(tmp_path)
    out = tmp_path / "run"
    assert main(["sweep", str(study_file), "--in-process", "--out", str(out), "--no-progress", "--report"]) == 0
    text = capsys.readouterr().out
    assert "sweep tiny: 5 chunks computed (in-process), 0 already written, 0 left; 12 scenarios" in text
    assert f"report: {out / 'report' / 'report.md'}" in text
    study, _ = load_study(study_file)
    pd.testing.assert_frame_equal(read_rows(out), rows_in_process(study), check_exact=True)
    assert read_manifest(out)["varied"] == ["alg37_D_factor", "extra_edges", "initial_distance_m", "leader_links",
                                            "n_followers", "tau"]
    assert (out / "study.toml").read_text().count("alg37_D_factor") == 1 and (out / "base_scenario.toml").exists()
    for name in ("report.md", "distribution.csv", "head_to_head.csv", "parameter_effects.csv", "distributions.png",
                 "parameter_effects.png"):
        assert (out / "report" / name).stat().st_size > 0, name
    # a rerun resumes: nothing left to do
    assert main(["sweep", str(study_file), "--in-process", "--out", str(out), "--no-progress"]) == 0
    assert "0 chunks computed (nothing to do), 5 already written" in capsys.readouterr().out


@pytest.mark.timeout(120)
def test_sweep_on_a_one_worker_local_cluster_with_a_chunk_limit_then_resumed(tmp_path, capsys):
    study_file = write_study(tmp_path)
    out = tmp_path / "run"
    assert main(["sweep", str(study_file), "--workers", "1", "--out", str(out), "--max-chunks", "2",
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2 chunks computed (LocalCluster(1 workers)), 0 already written, 3 left" in text
    assert f"incomplete: rerun with --out {out}" in text
    assert main(["sweep", str(study_file), "--in-process", "--out", str(out), "--no-progress"]) == 0
    assert "3 chunks computed (in-process), 2 already written, 0 left" in capsys.readouterr().out
    study, _ = load_study(study_file)
    pd.testing.assert_frame_equal(read_rows(out), rows_in_process(study), check_exact=True)


@pytest.mark.parametrize("args, message", [
    (["--scheduler", "localhost:8786"], r"--scheduler 'localhost:8786': expected SCHEME://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:notaport"], r"expected SCHEME://HOST:PORT .* PORT in 1..65535"),
    (["--scheduler", "tcp://127.0.0.1:1"], (r"--scheduler tcp://127.0.0.1:1: cannot connect \(.*refused.*\); "
                                            r"is `dask scheduler` running there")),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], r"--workers sizes the local cluster"),
    (["--in-process", "--workers", "2"], r"--in-process runs here, without Dask"),
])
def test_bad_scheduler_options_exit_2_with_a_message(tmp_path, capsys, args, message):
    study_file = write_study(tmp_path)
    assert main(["sweep", str(study_file), "--out", str(tmp_path / "run"), "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("etasmc-sitl sweep: error: ")
    assert re.search(message, err), err


def test_a_bad_study_file_exits_2_naming_the_key(tmp_path, capsys):
    study_file = write_study(tmp_path, TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = []"))
    assert main(["sweep", str(study_file), "--in-process", "--out", str(tmp_path / "run")]) == 2
    assert "[vary]: tau = []: an empty list; accepted:" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_bad_sitl_study_exits_2_before_anything_flies(tmp_path, capsys):
    path = write_study(tmp_path, TWO.replace("alg37_D = [0.3, 0.6]", "alg37_D = []"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "alg37_D = []: an empty list" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_retry_failed_is_refused_for_a_numerical_study(tmp_path, capsys):
    assert main(["sweep", str(write_study(tmp_path)), "--in-process", "--out", str(tmp_path / "run"),
                 "--retry-failed"]) == 2
    assert "--retry-failed is for SITL studies (mode = \"sitl\"): numerical chunks do not fail" in \
        capsys.readouterr().err
    assert not (tmp_path / "run").exists()
