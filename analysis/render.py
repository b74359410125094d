"""The forking renderer: build and save a list of figures on two cores.

matplotlib holds the GIL while it draws, so threads do not help; `render` gives part of the jobs to a forked
child process (it reads the parent's arrays through copy-on-write memory, nothing is pickled) and draws the rest
itself. The result never depends on the fork having worked: a child that fails or overruns has its figures
redrawn here.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.plotting import save_figure, styled

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger(__name__)


def split_jobs(costs: list[float]) -> tuple[list[int], list[int]]:
    """(child's, parent's) job indices: longest first, each to the lighter side, the child taking ties
    (the parent also runs `parent_work`). Each side keeps the jobs' order."""
    child, parent, load = [], [], [0.0, 0.0]
    for k in sorted(range(len(costs)), key=lambda k: -costs[k]):
        side = 0 if load[0] <= load[1] else 1
        (child if side == 0 else parent).append(k)
        load[side] += costs[k]
    return sorted(child), sorted(parent)


def render(jobs: list[tuple[str, Callable[[], Figure]]], out: Path, *, workers: int = 2,
           timeout_s: float = 120.0, parent_work: Callable[[], None] | None = None,
           costs: list[float] | None = None) -> list[Path]:
    """Build and save each (file name, figure factory) job; returns the paths in job order. `parent_work`,
    if given, runs in this process right after the fork (while the child draws), before this process's
    own figures.

    matplotlib holds the GIL while it draws, so threads do not help; with workers = 2 (and `os.fork`
    available) every other job (from the first) is rendered by a forked child, the rest here, which halves the
    wall time on two cores (~0.85 s of CPU for the study's 7 figures). The child only builds and saves figures
    (it reads the parent's arrays through copy-on-write memory, nothing is pickled) and leaves by `os._exit`,
    never running the parent's cleanup. If it fails or overruns `timeout_s`, its figures are rendered here: the
    result never depends on the fork having worked.
    """
    _import_matplotlib()  # once, here, before any fork: the child inherits the imported modules

    out = Path(out)
    paths = [out / name for name, _ in jobs]
    mine, theirs = list(range(len(jobs))), []
    pid = 0
    if workers >= 2 and len(jobs) >= 2 and hasattr(os, "fork"):
        # the child takes every other job, or, given `costs` (seconds per job), a balanced half
        theirs, mine = split_jobs(costs) if costs is not None else (mine[0::2], mine[1::2])
        pid = _fork()
        if pid == 0:  # the child
            code = 1
            try:
                for k in theirs:
                    _build_and_save(jobs[k][1], paths[k])
                code = 0
            except BaseException:  # report, then leave without unwinding into the parent's code
                traceback.print_exc()
                sys.stderr.flush()
            finally:
                os._exit(code)
    child_ok = True
    try:
        if parent_work is not None:
            parent_work()
        for k in mine:
            _build_and_save(jobs[k][1], paths[k])
    finally:  # never leave the child behind, even when a figure of ours fails
        if pid:
            child_ok = _wait_child(pid, timeout_s)
    if not child_ok:
        log.warning("figure child process %d failed or timed out; rendering its %d figures here", pid, len(theirs))
        for k in theirs:
            _build_and_save(jobs[k][1], paths[k])
    return paths


def _build_and_save(factory: Callable[[], Figure], path: Path) -> None:
    with styled():
        save_figure(factory(), path)


def _import_matplotlib() -> None:
    """Import every module the figures use. `matplotlib.figure` alone is ~0.3 s (it pulls in the axes, the
    projections and mplot3d); imported before the fork, the child does not pay it again. Importing here also
    keeps a child from waiting on an import lock that another thread of the parent held at the fork."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.colors  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.ticker  # noqa: F401
    import PIL.PngImagePlugin  # noqa: F401  (imported lazily by the first PNG save otherwise)


def _fork() -> int:
    """os.fork() (the modules the child needs are imported by then, see `_import_matplotlib`)."""
    with warnings.catch_warnings():
        # Python >= 3.12 warns that forking a multi-threaded process may deadlock the child (a lock held by
        # another thread stays locked). The child here takes no lock of those threads (they write parquet
        # with pyarrow; the child only draws with matplotlib and PIL), and a stuck child is killed by
        # `_wait_child`'s deadline and its figures redone in the parent.
        warnings.simplefilter("ignore", DeprecationWarning)
        return os.fork()


def _wait_child(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status) == 0
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return False
        time.sleep(0.002)
