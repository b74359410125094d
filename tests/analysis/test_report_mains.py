"""The report modules' command lines (analysis.cli.print_report): a folder that is no sweep run is one line of
error and exit code 2, nothing printed to stdout, no report folder left behind."""

import pytest

from analysis import fan_fair, latency_margin, sitl_fronts


@pytest.mark.parametrize("module", [fan_fair, latency_margin, sitl_fronts], ids=lambda m: m.__name__)
def test_a_folder_that_is_no_sweep_run_is_a_one_line_error(module, tmp_path, capsys):
    not_a_run = tmp_path / "nothing"
    not_a_run.mkdir()
    assert module.main([str(not_a_run), "--out", str(tmp_path / "report")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "report").exists()
