"""A chunk where it runs: `run_chunk` is the study's own `run`; the numerical chunk's rows have the run folder's
schema, one per (scenario, algorithm, follower), and do not depend on how the scenarios are chunked."""

import dataclasses

import numpy as np
import pandas as pd
from sweep_helpers import rows_in_process

from etasmc_sitl.runlog.sweep import NUMERICAL_ROWS
from etasmc_sitl.sweep.execute import run_chunk, run_draws


def test_run_chunk_is_the_studys_run(tiny_study, tmp_path):
    study, _ = tiny_study
    chunk = study.plan()[0]
    pd.testing.assert_frame_equal(run_chunk(study, chunk), study.run(chunk), check_exact=True)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    pd.testing.assert_frame_equal(run_chunk(study, chunk, str(run_dir)), study.run(chunk), check_exact=True)
    assert list(run_dir.iterdir()) == []                      # a numerical chunk writes nothing


def test_numerical_rows_one_per_scenario_algorithm_and_follower(tiny_study):
    study, _ = tiny_study
    chunk = study.plan()[0]
    draws = [study.draw(i) for i in chunk.indices]
    rows = run_draws(draws, ["alg37", "proposed"], transient_s=study.transient_s, key=chunk.key)
    assert list(rows.columns) == list(NUMERICAL_ROWS.columns)
    assert rows.dtypes["events"] == np.int64 and rows.dtypes["tau"] == np.float64
    n = chunk.n_followers
    assert len(rows) == len(draws) * 2 * n and set(rows["chunk"]) == {chunk.key}
    first = rows[rows["scenario"] == draws[0].index]
    assert first["algorithm"].tolist() == ["alg37"] * n + ["proposed"] * n    # in the order asked for
    assert first["follower"].tolist() == list(range(1, n + 1)) * 2
    for d in draws:                                                           # each row describes its scenario
        mine = rows[rows["scenario"] == d.index]
        assert (mine["seed"] == d.seed).all() and (mine["tau"] == d.params["tau"]).all()


def test_the_numbers_do_not_depend_on_the_chunking(tiny_study):
    study, _ = tiny_study
    here = rows_in_process(study)
    single = rows_in_process(dataclasses.replace(study, chunk_size=1))   # other batches, other padding
    pd.testing.assert_frame_equal(single.drop(columns="chunk"), here.drop(columns="chunk"), check_exact=True)
