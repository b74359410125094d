"""The runner on Dask: a small study on a real LocalCluster (2 worker processes) and on a separate `dask
scheduler` + `dask worker` gives exactly the rows of the same scenarios run in-process (seeds are per scenario,
not per worker); workers that cannot import the package are reported."""

import os

import pandas as pd
import pytest
from sweep_helpers import rows_in_process

from etasmc_sitl.runlog.sweep import ROW_COLUMNS, read_rows
from etasmc_sitl.sweep.runner import SchedulerError, check_workers_import, run_sweep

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

    study, _ = tiny_study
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


class WorkersWithout:
    """A client whose workers miss one module."""

    def __init__(self, missing):
        self.missing, self.imported = missing, []

    def run(self, function, name):
        if name == self.missing:
            raise ModuleNotFoundError(f"No module named {name!r}")
        self.imported.append(name)


def test_workers_that_cannot_import_the_package_are_reported(tiny_study):
    with pytest.raises(SchedulerError, match=r"a Dask worker cannot import the package \(No module named "
                                             r"'etasmc_sitl.sweep.execute'\): install etasmc_sitl on every worker"):
        check_workers_import(WorkersWithout("etasmc_sitl.sweep.execute"))
    study, _ = tiny_study
    client = WorkersWithout("nothing")
    check_workers_import(client, study)
    assert client.imported == ["etasmc_sitl.sweep.execute", "etasmc_sitl.sweep.numerical"]   # the study's kind too
    with pytest.raises(SchedulerError, match="etasmc_sitl.sweep.numerical"):
        check_workers_import(WorkersWithout("etasmc_sitl.sweep.numerical"), study)


def test_the_in_process_option_takes_no_cluster_options(tiny_study, tmp_path):
    from etasmc_sitl.errors import ConfigError

    study, raw = tiny_study
    with pytest.raises(ConfigError, match="--in-process runs here, without Dask"):
        run_sweep(study, raw, tmp_path / "run", in_process=True, workers=2)
    with pytest.raises(ConfigError, match=r"--max-chunks -1: expected an integer >= 0"):
        run_sweep(study, raw, tmp_path / "run", in_process=True, max_chunks=-1)
    assert not (tmp_path / "run").exists()
