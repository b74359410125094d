"""`etasmc-sitl table1` end to end on a short scenario: exit codes, the run folder's files, error messages."""

import contextlib
import copy
import csv
import io
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from etasmc_sitl.cli import main
from etasmc_sitl.config import read_toml
from etasmc_sitl.numerics.scenario import load_scenario

MISSION = Path(__file__).resolve().parents[1] / "missions" / "numerical_study.toml"
COLUMNS = ["algorithm", "follower", "events", "max_inter_event_s", "min_inter_event_s", "mean_consensus_error_m",
           "inter_event_bound_s", "broadcasts"]
DURATION_S = 2.0


def _write_scenario(path: Path, mutate=None) -> Path:
    data = copy.deepcopy(read_toml(MISSION))
    data["time"]["duration_s"] = DURATION_S
    if mutate is not None:
        mutate(data)
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One `table1` run on a 2 s scenario; returns (exit code, scenario file, run folder, stdout)."""
    base = tmp_path_factory.mktemp("cli")
    scenario = _write_scenario(base / "short.toml")
    out = base / "run"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["table1", "--scenario", str(scenario), "--out", str(out), "--no-plots"])
    return code, scenario, out, buf.getvalue()


def test_table1_exits_zero_and_says_where(run):
    code, _, out, stdout = run
    assert code == 0
    assert f"run folder: {out}" in stdout
    assert "Theorem 2:" in stdout and "switching: tanh (beta = 10)" in stdout


def test_table1_csv_has_exactly_the_columns(run):
    _, _, out, _ = run
    with (out / "table1.csv").open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == COLUMNS
        rows = list(reader)
    assert [r["algorithm"] for r in rows] == ["proposed"] * 5 + ["alg37"] * 5 + ["alg27"] * 5
    assert [int(r["follower"]) for r in rows] == [1, 2, 3, 4, 5] * 3
    for r in rows:
        assert int(r["events"]) >= 1
        if r["algorithm"] == "proposed":
            assert float(r["inter_event_bound_s"]) > 0
        else:
            assert r["inter_event_bound_s"] == "", r   # empty for the baselines


def test_config_toml_loads_back_to_the_same_scenario(run):
    _, scenario, out, _ = run
    assert load_scenario(out / "config.toml") == load_scenario(scenario)


def test_timeseries_parquet_is_readable(run):
    _, _, out, _ = run
    df = pd.read_parquet(out / "timeseries.parquet")
    T = int(round(DURATION_S / 0.001)) + 1
    assert len(df) == 3 * T * 5
    assert set(df["algorithm"].astype(str)) == {"proposed", "alg37", "alg27"}
    for col in ("t_s", "follower", "pos_x_m", "pos_y_m", "pos_z_m", "xt_x_m", "S_x_m", "rho_m_s", "K0_m_s", "dh_x_m_s",
                "ideal_x_m_s", "applied_x_m_s",
                "event"):
        assert col in df.columns, col
    # the events in the time series are those counted in table1.csv
    table = pd.read_csv(out / "table1.csv")
    counted = df.groupby([df["algorithm"].astype(str), "follower"])["event"].sum()
    for _, row in table.iterrows():
        assert counted[(row["algorithm"], row["follower"])] == row["events"]


def test_positions_start_at_the_scenario_file(run):
    _, scenario, out, _ = run
    df = pd.read_parquet(out / "timeseries.parquet")
    first = df[(df["algorithm"].astype(str) == "proposed") & (df["t_s"] == 0.0)].sort_values("follower")
    np.testing.assert_allclose(first[["pos_x_m", "pos_y_m", "pos_z_m"]].to_numpy(),
                               load_scenario(scenario).followers.initial_position, atol=1e-5)   # float32


def test_algorithm_subset_and_numpy_engine(tmp_path, capsys):
    scenario = _write_scenario(tmp_path / "s.toml", lambda d: d["time"].update(duration_s=0.5))
    out = tmp_path / "run"
    assert main(["table1", "--scenario", str(scenario), "--out", str(out), "--no-plots", "--engine", "numpy",
                 "--algorithms", "alg37"]) == 0
    table = pd.read_csv(out / "table1.csv")
    assert list(table.columns) == COLUMNS
    assert table["algorithm"].tolist() == ["alg37"] * 5
    assert table["inter_event_bound_s"].isna().all()


def test_bad_scenario_exits_two_naming_the_key(tmp_path, capsys):
    scenario = _write_scenario(tmp_path / "bad.toml", lambda d: d["proposed"].update(bogus=1))
    code = main(["table1", "--scenario", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"])
    assert code == 2
    err = capsys.readouterr().err
    assert "etasmc-sitl table1: error:" in err
    assert f"{scenario} [proposed]: unknown key 'bogus'; accepted:" in err
    assert not (tmp_path / "run").exists()


def test_broken_condition_6_exits_two(tmp_path, capsys):
    scenario = _write_scenario(tmp_path / "c6.toml", lambda d: d["proposed"].update(c1=1.0, c2=1.0))
    assert main(["table1", "--scenario", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"]) == 2
    assert "break condition (6)" in capsys.readouterr().err


def test_missing_scenario_file_exits_two(tmp_path, capsys):
    missing = tmp_path / "nowhere.toml"
    assert main(["table1", "--scenario", str(missing), "--out", str(tmp_path / "run"), "--no-plots"]) == 2
    assert f"{missing}: no such file" in capsys.readouterr().err


def test_unknown_algorithm_exits_two(tmp_path, capsys):
    scenario = _write_scenario(tmp_path / "s.toml")
    assert main(["table1", "--scenario", str(scenario), "--out", str(tmp_path / "run"), "--no-plots",
                 "--algorithms", "proposed,alg99"]) == 2
    assert "accepted are proposed, alg37, alg27" in capsys.readouterr().err


def test_ragged_adjacency_exits_two_naming_the_key(tmp_path, capsys):
    def ragged(d):
        d["graph"]["adjacency"][1] = [1, 0]
    scenario = _write_scenario(tmp_path / "ragged.toml", ragged)
    assert main(["table1", "--scenario", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"]) == 2
    assert f"{scenario} [graph]: adjacency" in capsys.readouterr().err


def test_table1_for_each_observer_variant(tmp_path):
    """`--observer all`: Table 1 for the observer as printed, off and with the floor, a sub-folder each, and
    the observer's tracking error printed with each."""
    scenario = _write_scenario(tmp_path / "short.toml", lambda d: d["time"].update(duration_s=3.0))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["table1", "--scenario", str(scenario), "--out", str(tmp_path / "run"), "--no-plots",
                     "--observer", "all", "--algorithms", "proposed"])
    assert code == 0
    text = buf.getvalue()
    for o in ("paper", "off", "floor"):
        assert f"== observer = '{o}'" in text and (tmp_path / "run" / f"observer-{o}" / "table1.csv").is_file()
        assert f"observer ({o}" in text
    assert "G_floor = 2" in text


def _bad_inputs(tmp: Path) -> list[tuple[list[str], str]]:
    binary = tmp / "binary.toml"
    binary.write_bytes(bytes(range(128, 256)))
    a_file = tmp / "a_file"
    a_file.write_text("x")
    mission = str(MISSION.parent / "paper_experiment.toml")
    return [
        (["fly", str(tmp)], "a folder; expected a TOML file"),
        (["sweep", str(tmp)], "a folder; expected a TOML file"),
        (["table1", "--scenario", str(tmp)], "a folder; expected a TOML file"),
        (["fly", str(binary)], "not a text file (byte 0 is not UTF-8); expected a TOML file"),
        (["sweep", str(binary)], "not a text file"),
        (["table1", "--scenario", str(binary)], "not a text file"),
        (["table1", "--out", "/proc/etasmc-x"], "--out /proc/etasmc-x: no folder can be made in /proc"),
        (["table1", "--out", str(a_file)], "a file is there; expected a folder (new or existing)"),
        (["fly", mission, "--dry-run", "--out", str(a_file / "run")], "is a file, so no folder can be made under it"),
        (["compare", str(a_file)], "a file; expected the run folder (--out) of `etasmc-sitl fly`"),
        (["compare", str(tmp / "nothere")], "no such folder; expected the run folder"),
    ]


@pytest.mark.parametrize("case", range(11))
def test_unreadable_inputs_and_unwritable_out_folders_are_one_line_errors(tmp_path, capsys, case):
    """Folders, binary files and impossible --out folders: `etasmc-sitl CMD: error: ...`, exit 2, no traceback,
    and nothing written."""
    argv, match = _bad_inputs(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"etasmc-sitl {argv[0]}: error:" in err and match in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
