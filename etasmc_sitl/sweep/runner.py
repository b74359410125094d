"""Running a study of any kind (`sweep.protocol.Study`): chunks to Dask (a LocalCluster by default, a remote
scheduler when given), or in-process; finished chunks stream back and are written as they arrive.

The client writes every part file (workers need no shared file system, only the package: each worker
unpickles `execute.run_chunk` and the study's class by reference, so `etasmc_sitl` must import there, e.g. an
editable install of the same checkout). The study (with its base scenario or mission already loaded) travels
to the workers; its files need not exist there (a SITL study's wind files must: the simulator reads them).
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import socket
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from etasmc_sitl.errors import ConfigError, EtasmcError
from etasmc_sitl.sweep.dataset import Dataset, open_dataset
from etasmc_sitl.sweep.execute import run_chunk
from etasmc_sitl.sweep.protocol import Chunk, Study

log = logging.getLogger(__name__)
SCHEMES = ("tcp", "tls", "ws", "wss")
CONNECT_TIMEOUT_S = 10.0
WORKERS_TIMEOUT_S = 30.0


class SchedulerError(EtasmcError):
    """The Dask scheduler cannot be reached, has no workers, or its workers cannot import the package."""


@dataclass
class SweepOutcome:
    out: Path
    chunks_total: int
    skipped: list[str]                       # keys already finished before this run
    computed: list[str] = field(default_factory=list)
    remaining: list[str] = field(default_factory=list)   # left for a later run (max_chunks)
    wall_s: float = 0.0
    scenarios_computed: int = 0
    where: str = ""

    @property
    def complete(self) -> bool:
        return not self.remaining

    @property
    def scenarios_per_s(self) -> float:
        return self.scenarios_computed / self.wall_s if self.wall_s > 0 else float("nan")


def check_scheduler_address(address: str) -> str:
    """`tcp://HOST:PORT` (or tls/ws/wss); ConfigError naming the value and the form otherwise."""
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or scheme not in SCHEMES or not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--scheduler {address!r}: expected SCHEME://HOST:PORT with SCHEME one of "
                          f"{', '.join(SCHEMES)} and PORT in 1..65535, e.g. tcp://10.0.0.5:8786")
    return address


def _probe(address: str) -> None:
    """Fail fast on a refused or unresolvable tcp address (Dask itself retries until its timeout)."""
    scheme, _, rest = address.partition("://")
    if scheme != "tcp":
        return
    host, _, port = rest.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({exc}); is `dask scheduler` running there "
                             "and the port reachable?") from None


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A connected `distributed.Client`: to `scheduler`, or to a new LocalCluster of `workers` processes
    (default: one per core) with one thread each."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        check_scheduler_address(scheduler)
        if workers is not None:
            raise ConfigError("--workers sizes the local cluster; with --scheduler the cluster's own workers "
                              "are used (start more with `dask worker`)")
        _probe(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"--scheduler {scheduler}: cannot connect within {CONNECT_TIMEOUT_S:g} s ({exc}); "
                                 "is `dask scheduler` running there and the port reachable?") from None
        with client:
            try:
                client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
            except TimeoutError:
                raise SchedulerError(f"--scheduler {scheduler}: no worker joined within {WORKERS_TIMEOUT_S:g} s; "
                                     f"start one with `dask worker {scheduler} --nthreads 1`") from None
            yield client
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError(f"--workers {n}: expected an integer >= 1")
    # dashboard_address ":0": any free port (8787 may be taken by another cluster, which would warn)
    with _quiet_distributed(), LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


@contextlib.contextmanager
def _quiet_distributed() -> Iterator[None]:
    """The local scheduler runs in this process and logs every start, cancel and close at INFO; keep that
    out of the sweep's output unless debugging (-vv)."""
    logger = logging.getLogger("distributed")
    old = logger.level
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(old)


def check_workers_import(client: Any, study: Study | None = None) -> None:
    """Every worker imports the task (`sweep.execute`) and the module of the study's kind."""
    try:
        client.run(importlib.import_module, "etasmc_sitl.sweep.execute")
        if study is not None:
            client.run(importlib.import_module, type(study).__module__)
    except ImportError as exc:
        raise SchedulerError(f"a Dask worker cannot import the package ({exc}): install etasmc_sitl on every "
                             "worker, e.g. `pip install -e /path/to/etasmc_sitl` in the worker's environment") from None


def run_sweep(study: Study, raw: dict[str, Any], out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, in_process: bool = False, max_chunks: int | None = None,
              progress: bool | None = None, client: Any = None,
              chunk_fn: Callable[[Study, Chunk, str], pd.DataFrame] | None = None,
              retry_failed: bool = False) -> SweepOutcome:
    """Run (or resume) `study` into the run folder `out`. `max_chunks`: compute at most this many of the
    missing chunks, then stop (the rest is left for a rerun). `progress`: tqdm bar (None: when on a tty).
    `client`: an already connected `distributed.Client` to use instead of making one. Without `workers`, a
    LocalCluster has `study.default_workers()` workers (a SITL study: one per two cores, each flight keeps
    about two busy). `retry_failed`: also compute again the chunks whose written part has a row with
    completed = False (a `retryable` study's). `chunk_fn(study, chunk, run_dir)`: stands in for
    `execute.run_chunk` (tests)."""
    if in_process and (scheduler is not None or workers is not None or client is not None):
        raise ConfigError("--in-process runs here, without Dask: it takes neither --scheduler nor --workers")
    if scheduler is not None:
        check_scheduler_address(scheduler)
        if workers is not None:
            raise ConfigError("--workers sizes the local cluster; with --scheduler the cluster's own workers "
                              "are used (start more with `dask worker`)")
    if retry_failed and not study.retryable:
        raise ConfigError(f"--retry-failed is for SITL studies (mode = \"sitl\"): {study.mode} chunks do not fail")
    if max_chunks is not None and max_chunks < 0:
        raise ConfigError(f"--max-chunks {max_chunks}: expected an integer >= 0")
    chunks = study.plan()
    chunk_fn = chunk_fn or run_chunk
    if workers is None and scheduler is None and client is None and not in_process:
        workers = study.default_workers()
    ds = open_dataset(Path(out), study, raw, chunks)
    run_dir = str(Path(out).resolve())    # where a task writes more than rows (SITL flights), on its machine
    done = [c for c in chunks if ds.finished(c)]
    if retry_failed:
        done = [c for c in done if not ds.failed(c)]
    done_keys = {c.key for c in done}
    todo = [c for c in chunks if c.key not in done_keys]
    run_now = todo if max_chunks is None else todo[:max_chunks]
    outcome = SweepOutcome(Path(out), len(chunks), [c.key for c in done],
                           remaining=[c.key for c in todo[len(run_now):]])
    if done:
        log.info("resuming %s: %d of %d chunks already written", out, len(done), len(chunks))
    t0 = time.perf_counter()
    with tqdm(total=study.scenarios, initial=sum(len(c.indices) for c in done), unit="scenario",
              desc=f"sweep {study.name}", file=sys.stderr, smoothing=0.1,
              disable=(not progress) if progress is not None else None) as bar:

        def finished(chunk: Chunk, rows: pd.DataFrame) -> None:
            ds.write(chunk, rows)
            outcome.computed.append(chunk.key)
            outcome.scenarios_computed += len(chunk.indices)
            bar.update(len(chunk.indices))

        if not run_now:
            outcome.where = "nothing to do"
        elif in_process:
            outcome.where = "in-process"
            for chunk in run_now:
                finished(chunk, chunk_fn(study, chunk, run_dir))
        else:
            with contextlib.nullcontext(client) if client is not None else dask_client(scheduler, workers) as c:
                check_workers_import(c, study)
                n = len(c.nthreads())
                kind = scheduler if scheduler is not None else "LocalCluster" if client is None else "Dask"
                outcome.where = f"{kind}({n} workers)"
                _run_on(c, ds, run_now, chunk_fn, run_dir, finished)
    outcome.wall_s = time.perf_counter() - t0
    return outcome


def _run_on(client: Any, ds: Dataset, chunks: list[Chunk], chunk_fn: Callable, run_dir: str,
            finished: Callable) -> None:
    from distributed import as_completed

    study_future = client.scatter(ds.study, broadcast=True, hash=False)
    run_id = uuid.uuid4().hex[:8]   # task keys unique per run, also on a scheduler shared by several clients
    futures = {}
    # largest first (cost ~ scenarios x followers): the last tasks to start are the short ones, so the
    # workers finish together instead of one waiting on a late large chunk
    for chunk in sorted(chunks, key=lambda c: -len(c.indices) * c.n_followers):
        fut = client.submit(chunk_fn, study_future, chunk, run_dir, key=f"sweep-{chunk.key}-{run_id}",
                            pure=False, retries=1)
        futures[fut] = chunk
    try:
        for fut in as_completed(futures):
            finished(futures[fut], fut.result())
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:   # interrupted or failed: do not leave work queued on a shared cluster
            client.cancel(pending)
