"""One SITL task: fly one scenario's mission (`fleet.sitl.fly_all`: every algorithm of the study in turn, each
on a fresh simulator) on the task's own block of ports, and turn its outcome into rows.

The flights land in `<run>/flights/<chunk>/` (the fleet's whole run folder). A simulator that cannot have its
ports is retried on a new block, up to `attempts` times. A flight that fails for any other reason is a row with
`completed = False` and its reason; it does not stop the sweep. So is a follower of a completed flight that
recorded no law tick (it held from the start because a neighbour's telemetry was stale). With
`independent_flights`, each algorithm has its own fly_all and folder (`flights/<chunk>/<algorithm>/`).
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import json
import logging
import math
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import psutil

from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_summary
from etasmc_sitl.runlog.sweep import FLIGHTS, SITL_ROWS, SITL_STAT_COLUMNS
from etasmc_sitl.sweep.flights import Flight
from etasmc_sitl.sweep.ports import is_port_error, reserve_port_block

log = logging.getLogger(__name__)

_reaper_installed = False


def _install_reaper() -> None:
    """Stop simulators this process started if it exits while they still run (a worker closed mid-flight)."""
    global _reaper_installed
    if _reaper_installed:
        return

    def reap() -> None:
        for child in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):
                if "etasmc_sitl.cli" in " ".join(child.cmdline()):
                    child.terminate()

    atexit.register(reap)
    _reaper_installed = True


def fly_scenario(flight: Flight, algorithms: Sequence[str], run_dir: Path, key: str, *, speed: float,
                 attempts: int, independent: bool = False, fly: Callable | None = None,
                 realtime: bool = False) -> pd.DataFrame:
    """Rows of one scenario: fly `flight.mission` with every algorithm into `run_dir/flights/<key>/` and turn its
    summary into rows. Never raises for a failed flight: its rows say completed = False and why.
    `independent`: each algorithm flown by its own fly_all into `flights/<key>/<algorithm>/`, so that a failed
    flight does not leave the algorithms after it unflown. `fly`: stands in for fleet.sitl.fly_all (tests).
    `realtime`: every flight on the wall clock (fly --realtime); else fly_all's default clock (lockstep)."""
    fly = fly or fly_all
    _install_reaper()
    rel = Path(FLIGHTS) / key
    groups = [([a], rel / a) for a in algorithms] if independent else [(list(algorithms), rel)]
    clock = {"lockstep": False} if realtime else {}
    frames = [_fly_group(flight, algs, Path(run_dir), folder, key, speed=speed, attempts=attempts, fly=fly,
                         clock=clock) for algs, folder in groups]
    return SITL_ROWS.tidy(pd.concat(frames, ignore_index=True))


def _fly_group(flight: Flight, algorithms: list[str], run_dir: Path, rel: Path, key: str, *, speed: float,
               attempts: int, fly: Callable, clock: dict | None = None) -> pd.DataFrame:
    """One fly_all of `algorithms` into `run_dir/rel` (retried on a new block of ports up to `attempts` times
    when the simulator cannot have its ports), as rows."""
    out = run_dir / rel
    t0 = time.monotonic()
    outcomes: list[dict[str, Any]] = []
    summary: pd.DataFrame | None = None
    error = ""
    attempt = 0
    for attempt in range(1, attempts + 1):
        if out.exists():
            shutil.rmtree(out)            # a leftover of an interrupted run, or of a failed attempt
        error, outcomes, summary = "", [], None
        try:
            mission = flight.prepare(out)          # a scaled fan table is written into the flight's folder
            with reserve_port_block(flight.mission.n_followers) as base:
                result = fly(mission, list(algorithms), out, speed=float(speed), base_port=base, progress=False,
                             **(clock or {}))
            outcomes = [dataclasses.asdict(o) for o in result.outcomes]
            summary = result.summary
            break
        except Exception as exc:  # noqa: BLE001 - a failed flight is a row, not a crashed sweep
            error = f"{type(exc).__name__}: {exc}"
            outcomes, summary = _read_back(out)
            if is_port_error(exc, out) and attempt < attempts:
                log.warning("scenario %s: the simulator could not have its ports (%s); retrying on a new block",
                            key, exc)
                continue
            break
    return scenario_rows(flight, algorithms, key, outcomes, summary, error=error, attempts=attempt,
                         flight_dir=str(rel), wall_s=time.monotonic() - t0)


def _read_back(out: Path) -> tuple[list[dict[str, Any]], pd.DataFrame | None]:
    """What a failed flight left in its folder: the outcomes and the summary of what was flown, if any."""
    outcomes, summary = [], None
    with contextlib.suppress(OSError, ValueError):
        outcomes = json.loads((out / "outcome.json").read_text())
    with contextlib.suppress(OSError, ValueError, pd.errors.EmptyDataError):
        summary = read_summary(out)
    return outcomes, summary


def scenario_rows(flight: Flight, algorithms: Sequence[str], key: str, outcomes: list[dict[str, Any]],
                  summary: pd.DataFrame | None, *, error: str, attempts: int, flight_dir: str,
                  wall_s: float) -> pd.DataFrame:
    """Exactly one row per (algorithm, follower) of the study: a flight not flown (an earlier one failed) or
    cut short has completed = False, its reason, and whatever statistics its records gave (else NaN)."""
    by_alg = {o["algorithm"]: o for o in outcomes}
    stats = {}
    if summary is not None and not summary.empty:
        for r in summary.to_dict(orient="records"):
            stats[(r["algorithm"], int(r["follower"]))] = r
    rows = []
    for alg in algorithms:
        o = by_alg.get(alg)
        if o is not None:
            completed, reason = bool(o["completed"]), str(o["reason"])
            if not completed and error and reason in ("", "not started"):
                reason = error
        elif error:
            completed, reason = False, error
        else:
            completed, reason = False, "not flown: an earlier algorithm's flight failed"
        for f in range(1, flight.mission.n_followers + 1):
            s = stats.get((alg, f), {})
            ok, why = completed, reason
            if completed and not s:
                # fly_all calls a flight complete when it landed; a follower that held from its first tick
                # (a neighbour's telemetry older than neighbour_timeout_s) flew no law at all
                ok, why = False, (f"the flight completed, but follower {f} recorded no law tick (it held from the "
                                  "start: a neighbour's telemetry was older than safety.neighbour_timeout_s)")
            rows.append({"chunk": key, "algorithm": alg, "follower": f, **flight.params,
                         "completed": ok, "reason": why, "attempts": attempts,
                         "flight_wall_s": float(o.get("wall_s", math.nan)) if o else math.nan,
                         "flight_dir": flight_dir, **{k: s.get(k, math.nan) for k in SITL_STAT_COLUMNS}})
    return SITL_ROWS.tidy(pd.DataFrame(rows))
