"""A small study on a real LocalCluster (2 worker processes) gives exactly the rows of the same scenarios run
in-process: seeds are per scenario, not per worker, and the numbers do not depend on the chunking."""

import dataclasses
import os

import pandas as pd
import pytest

from etasmc_sitl.sweep.dataset import read_rows
from etasmc_sitl.sweep.execute import ROW_COLUMNS, rows_in_process
from etasmc_sitl.sweep.runner import run_sweep

# No warnings filter: the cluster starts and stops without one (warnings are errors in this suite).


@pytest.mark.timeout(120)
def test_rows_on_a_two_process_local_cluster_equal_the_in_process_rows(tiny_study, tmp_path):
    from distributed import Client, LocalCluster, get_task_stream

    study, raw = tiny_study
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        pids = set(client.run(os.getpid).values())
        with get_task_stream(client) as ts:
            outcome = run_sweep(study, raw, tmp_path / "run", client=client, progress=False)
        ran_on = {t["worker"] for t in ts.data if str(t.get("key", "")).startswith("sweep-")}
    assert len(pids) == 2 and os.getpid() not in pids
    assert outcome.complete and len(outcome.computed) == outcome.chunks_total == 5
    assert len(ran_on) == 2, f"every chunk ran on one worker ({ran_on}); the cross-check needs both"

    on_cluster = read_rows(tmp_path / "run")
    here = rows_in_process(study)
    assert list(on_cluster.columns) == list(ROW_COLUMNS)
    assert len(here) == 2 * here.drop_duplicates("scenario")["n_followers"].sum()   # (scenario, alg, follower)
    pd.testing.assert_frame_equal(on_cluster, here, check_exact=True)
    assert here["scenario"].nunique() == 12 and set(here["n_followers"]) == {3, 5}
    assert here.groupby("scenario")["mean_consensus_error_m"].mean().nunique() == 12   # they really differ

    # one scenario per chunk (other batches, other padding): the same numbers
    single = rows_in_process(dataclasses.replace(study, chunk_size=1))
    pd.testing.assert_frame_equal(single.drop(columns="chunk"), here.drop(columns="chunk"), check_exact=True)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(120)
def test_a_separate_dask_scheduler_and_worker_give_the_same_rows(tiny_study, tmp_path):
    """The README's recipe: `dask scheduler`, `dask worker ADDRESS --nthreads 1`, `sweep --scheduler ADDRESS`."""
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    from etasmc_sitl.cli import main

    study, raw = tiny_study
    dask = str(Path(sys.executable).with_name("dask"))
    address = f"tcp://127.0.0.1:{_free_port()}"
    port = address.rsplit(":", 1)[1]
    log = (tmp_path / "dask.log").open("wb")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"],
                              stdout=log, stderr=log)]
    try:
        deadline = time.monotonic() + 60
        while True:   # the scheduler's port accepts connections (the sweep itself waits for a worker)
            try:
                socket.create_connection(("127.0.0.1", int(port)), timeout=1).close()
                break
            except OSError:
                assert procs[0].poll() is None, (tmp_path / "dask.log").read_text()
                assert time.monotonic() < deadline, "dask scheduler did not listen within 60 s"
                time.sleep(0.1)
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], stdout=log, stderr=log))
        study_file = tmp_path / "study.toml"
        assert main(["sweep", str(study_file), "--scheduler", address, "--out", str(tmp_path / "run"),
                     "--no-progress"]) == 0
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            p.wait(timeout=30)
        log.close()
    pd.testing.assert_frame_equal(read_rows(tmp_path / "run"), rows_in_process(study), check_exact=True)
