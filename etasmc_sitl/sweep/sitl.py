"""SITL sweeps: each task flies one mission (`fleet.sitl.fly_all`) on its own simulator and its own ports.

A SITL study (`mode = "sitl"`) names a base mission, fixed changes to it (`[set]`, any mission key), the
speed factor, the algorithms, and under `[vary]` the mission parameters that change per scenario:

    wind = ["", "../aircraft/wind/fan.toml"]   # wind table per scenario ("" = calm; relative to the study)
    alg37_D = [0.15, 0.3, 0.6]                 # Alg 37's assumed bound D (alg37.disturbance_bound)
    rate_hz = [20.0, 50.0]                     # the law's rate (law.rate_hz)
    tau = {min = 0.03, max = 0.08}             # the proposed law's event threshold
    loss = [0.0, 0.05]                         # datagram loss per direction (sim.loss)
    latency_ms = [0.0, 20.0]                   # one-way link latency (sim.latency_ms)
    spawn_distance_m = {min = 0.3, max = 1.0}  # each follower spawns this far from its slot (per follower,
                                               # random direction in x-y, seeded per scenario)

`design = "grid"` flies every combination of the list-valued dimensions (`repeats` times); ranges and
`spawn_distance_m` are drawn per scenario from its seed. `design = "random"` draws every dimension per
scenario, `scenarios` times, like the numerical sweep. Scenario i's seed is `scenario_seed(seed, i)`.

One scenario = one task = one chunk (`s00003`): its flights land in `OUT/flights/s00003/` (the fleet's whole
run folder: records, events, summary, mission, simulator logs), its rows in `OUT/rows/part-s00003.parquet`.
Each task holds its own block of UDP ports for the whole scenario (`reserve_port_block`: a free block, locked
by a file lock in the temporary folder, so two tasks on one machine never pick the same block, whatever the
race between probing and binding); a simulator that still fails to bind (another program took a port) is
retried on a new block, up to `attempts` times. A flight that fails for any other reason is a row with
`completed = False` and its reason; it does not stop the sweep. So is a follower of a completed flight
that recorded no law tick (it held from the start because a neighbour's telemetry was stale).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import errno
import hashlib
import itertools
import json
import logging
import math
import os
import random
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.sweep.scenarios import Chunk, scenario_seed
from etasmc_sitl.sweep.study import FORMS, Dimension, dimension

log = logging.getLogger(__name__)

MODE = "sitl"
DESIGNS = ("grid", "random")
FLIGHTS = "flights"
STATS = ("events", "setpoint_messages", "max_inter_event_s", "min_inter_event_s", "mean_consensus_error_m",
         "max_consensus_error_m", "fan_zone_mean_error_m")
# numeric dimensions: key -> (mission path, lower bound, lower bound open, upper bound, upper bound open)
NUMERIC_DIMENSIONS: dict[str, tuple[tuple[str, str], float, bool, float, bool]] = {
    "alg37_D": (("alg37", "disturbance_bound"), 0.0, True, math.inf, False),
    "rate_hz": (("law", "rate_hz"), 0.0, True, 200.0, False),
    "tau": (("proposed", "tau"), 0.0, True, math.inf, False),
    "loss": (("sim", "loss"), 0.0, False, 1.0, True),
    "latency_ms": (("sim", "latency_ms"), 0.0, False, math.inf, False),
}
PARAM_COLUMNS = ("scenario", "seed", "cell", "repeat", "n_followers", "wind", "spawn_distance_m", "alg37_D",
                 "rate_hz", "tau", "loss", "latency_ms", "speed", "aircraft")
OUTCOME_COLUMNS = ("completed", "reason", "attempts", "flight_wall_s", "flight_dir")
ROW_COLUMNS = ("chunk", "algorithm", "follower") + PARAM_COLUMNS + OUTCOME_COLUMNS + STATS
TEXT_COLUMNS = ("chunk", "algorithm", "wind", "aircraft", "reason", "flight_dir")
INT_COLUMNS = ("follower", "scenario", "seed", "cell", "repeat", "n_followers", "attempts")


@dataclass(frozen=True)
class Choice:
    """A text dimension (a wind file): one value, or a list to choose among (grid axis or uniform draw)."""

    name: str
    values: tuple[str, ...]

    @property
    def varies(self) -> bool:
        return len(self.values) > 1

    def sample(self, rng: np.random.Generator) -> str:
        return self.values[0] if len(self.values) == 1 else self.values[int(rng.integers(len(self.values)))]

    def describe(self) -> str:
        return ", ".join(repr(v) for v in self.values)


def wind_label(path: str) -> str:
    """The row's `wind`: "calm" for "", else the file's stem ("fan")."""
    return Path(path).stem if path else "calm"


@dataclass(frozen=True)
class SitlVary:
    wind: Any = None
    alg37_D: Any = None
    rate_hz: Any = None
    tau: Any = None
    loss: Any = None
    latency_ms: Any = None
    spawn_distance_m: Any = None

    def __post_init__(self) -> None:
        if self.wind is not None:
            w = [self.wind] if isinstance(self.wind, str) else self.wind
            if not isinstance(w, list) or not w or not all(isinstance(v, str) for v in w):
                raise ConfigError(f"wind = {self.wind!r}: expected a wind table file, or a non-empty list of them "
                                  "(\"\" = calm air), relative to the study file")
            if len(set(w)) != len(w):
                raise ConfigError(f"wind = {self.wind!r}: a file is listed twice")
            object.__setattr__(self, "wind", Choice("wind", tuple(w)))
        for key, (_, lo, lo_open, hi, hi_open) in NUMERIC_DIMENSIONS.items():
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, dimension(key, v, lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open))
        if self.spawn_distance_m is not None:
            object.__setattr__(self, "spawn_distance_m", dimension("spawn_distance_m", self.spawn_distance_m, lo=0,
                                                                   hi=20.0))

    def dimensions(self) -> dict[str, Dimension | Choice]:
        """Every given dimension, in draw order (wind, the numeric ones, spawn_distance_m)."""
        names = ("wind", *NUMERIC_DIMENSIONS, "spawn_distance_m")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}


@dataclass(frozen=True)
class SitlStudy:
    mission: str                                   # the base mission file (relative to the study file)
    mode: str = MODE
    name: str = "sitl-study"
    description: str = ""
    algorithms: list[str] | None = None            # default: the mission's own
    design: str = "grid"
    scenarios: int | None = None                   # random: how many; grid: optional check (cells x repeats)
    repeats: int = 1                               # grid: every cell this many times
    seed: int = 0
    speed: float = 5.0                             # simulator speed factor, the same for every flight
    attempts: int = 3                              # a simulator that cannot bind its ports: retry on a new block
    set: dict[str, Any] = field(default_factory=dict)   # fixed changes to the base mission (any mission key)
    vary: SitlVary = field(default_factory=SitlVary)
    base_dir: str = field(default=".", repr=False, compare=False)   # set by the loader, not by the file

    def __post_init__(self) -> None:
        from etasmc_sitl.fleet.mission import ALGORITHMS

        if self.mode != MODE:
            raise ConfigError(f"mode = {self.mode!r}: this loader reads SITL studies (mode = \"sitl\")")
        if not isinstance(self.mission, str) or not self.mission:
            raise ConfigError(f"mission = {self.mission!r}: expected the path of a mission file")
        if self.design not in DESIGNS:
            raise ConfigError(f"design = {self.design!r}: accepted: {', '.join(map(repr, DESIGNS))}")
        for key, lo in (("repeats", 1), ("seed", 0), ("attempts", 1)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{key} = {v!r}: expected an integer >= {lo}")
        sp = self.speed
        if isinstance(sp, bool) or not isinstance(sp, (int, float)) or not (math.isfinite(sp) and 0 < sp <= 50):
            raise ConfigError(f"speed = {sp!r}: expected a simulator speed factor in (0, 50]")
        if not isinstance(self.set, dict):
            raise ConfigError(f"set = {self.set!r}: expected a table of mission keys, e.g. [set.sequence]")
        for key in ("mission", "source"):
            if key in self.set:
                raise ConfigError(f"[set]: unknown key {key!r}; accepted: the mission file's keys (name, algorithms, "
                                  "graph, formation, law, sequence, sim, frame, safety, fan_zone, proposed, alg37, "
                                  "alg27, description)")
        base_path = (Path(self.base_dir) / self.mission).resolve()
        try:
            base_raw = read_toml(base_path)
        except ConfigError as exc:
            raise ConfigError(f"mission = {self.mission!r}: the base mission does not load: {exc}") from None
        if "source" in base_raw:
            raise ConfigError(f"mission = {self.mission!r}: the base mission does not load: 'source' is set by the "
                              "loader, not in the file")
        merged = _merge(base_raw, self.set)
        object.__setattr__(self, "_base_path", str(base_path))
        object.__setattr__(self, "_base_text", base_path.read_text())
        object.__setattr__(self, "_base_raw", merged)
        try:
            base = self._build(merged)
        except ConfigError as exc:
            raise ConfigError(f"mission = {self.mission!r} with [set]: the base mission is refused: {exc}") from None
        object.__setattr__(self, "_base", base)
        algs = self.algorithms if self.algorithms is not None else list(base.algorithms)
        if (not isinstance(algs, list) or not algs or any(a not in ALGORITHMS for a in algs)
                or len(set(algs)) != len(algs)):
            raise ConfigError(f"algorithms = {algs!r}: expected a non-empty list without repeats of "
                              f"{', '.join(map(repr, ALGORITHMS))}")
        object.__setattr__(self, "algorithms", list(algs))
        # wind files: resolved against the study's folder now (the worker gets absolute paths)
        v = self.vary
        if v.wind is not None:
            resolved = []
            for w in v.wind.values:
                if not w:
                    resolved.append("")
                    continue
                p = (Path(self.base_dir) / w).resolve()
                if not p.is_file():
                    raise ConfigError(f"[vary] wind = {v.wind.describe()}: {w!r} is not a file (looked for {p})")
                resolved.append(str(p))
            object.__setattr__(self, "_winds", tuple(resolved))
        if self.design == "grid":
            n_cells = len(self.cells())
            total = n_cells * self.repeats
            if self.scenarios is not None and self.scenarios != total:
                raise ConfigError(f"scenarios = {self.scenarios!r}: the grid has {n_cells} cells x {self.repeats} "
                                  f"repeats = {total} scenarios; leave scenarios out or set it to {total}")
            object.__setattr__(self, "scenarios", total)
        else:
            if self.repeats != 1:
                raise ConfigError("repeats is for design = \"grid\"; with design = \"random\" set scenarios")
            s = self.scenarios if self.scenarios is not None else 8
            if isinstance(s, bool) or not isinstance(s, int) or s < 1:
                raise ConfigError(f"scenarios = {s!r}: expected an integer >= 1")
            object.__setattr__(self, "scenarios", s)
        # every scenario must make a mission the fleet accepts (cheap next to one flight)
        for index in range(self.scenarios):
            try:
                make_flight(self, index)
            except ConfigError as exc:
                raise ConfigError(f"scenario {index} of the study is refused: {exc}") from None

    # ------------------------------------------------------------------ the plan
    @property
    def chunk_size(self) -> int:
        return 1

    @property
    def base_mission(self):
        return self._base

    @property
    def n_followers(self) -> int:
        return self._base.n_followers

    def grid_axes(self) -> dict[str, tuple]:
        """The list-valued dimensions with several values (grid design), in draw order; spawn distances and
        ranges are drawn per scenario instead."""
        if self.design != "grid":
            return {}
        out = {}
        for name, d in self.vary.dimensions().items():
            if name == "spawn_distance_m" or not d.varies:
                continue
            if isinstance(d, Choice) or d.values:
                out[name] = d.values
        return out

    def cells(self) -> list[dict[str, Any]]:
        axes = self.grid_axes()
        return [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())] or [{}]

    def winds(self) -> tuple[str, ...]:
        return getattr(self, "_winds", ())

    def _build(self, data: dict[str, Any]):
        from etasmc_sitl.fleet.mission import Mission

        return build(Mission, {**data, "source": self._base_path}, self._base_path)

    def fingerprint(self, raw: dict[str, Any]) -> str:
        """What a rerun must match to resume: the study's own keys, the base mission's and wind files' text."""
        winds = {w: Path(w).read_text() for w in self.winds() if w}
        text = json.dumps({"study": raw, "base": self._base_text, "winds": winds}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def base_record(self) -> tuple[str, str]:
        """(file name, text) of the resolved base mission, for the run folder."""
        return "base_mission.toml", self._base.to_toml()


def _merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


# ---------------------------------------------------------------------- one scenario
@dataclass(frozen=True)
class Flight:
    index: int
    seed: int
    mission: Any                 # fleet.mission.Mission, modified
    params: dict[str, Any]


def make_flight(study: SitlStudy, index: int) -> Flight:
    """Scenario `index`: the base mission (with [set]) changed by the scenario's grid cell and draws.
    Draw order (fixed): wind, alg37_D, rate_hz, tau, loss, latency_ms, then per follower the spawn distance
    and direction. A grid axis or a fixed value consumes no randomness."""
    seed = scenario_seed(study.seed, index)
    rng = np.random.default_rng(seed)
    cells = study.cells()
    cell_i = index % len(cells) if study.design == "grid" else -1
    cell = cells[cell_i] if study.design == "grid" else {}
    data = copy.deepcopy(study._base_raw)
    base = study.base_mission
    v = study.vary
    values: dict[str, Any] = {}
    if v.wind is not None:
        label = cell["wind"] if "wind" in cell else v.wind.sample(rng)
        values["wind"] = study.winds()[v.wind.values.index(label)]
        data.setdefault("sim", {})["wind"] = values["wind"]
    for key, (path, *_bounds) in NUMERIC_DIMENSIONS.items():
        dim = getattr(v, key)
        if dim is None:
            continue
        values[key] = float(cell[key]) if key in cell else dim.sample(rng)
        data.setdefault(path[0], {})[path[1]] = values[key]
    n = base.n_followers
    x0 = np.asarray(base.sequence.leader_start, float)
    slots = x0[None, :2] - np.asarray(base.formation.delta, float)[:, :2]
    if v.spawn_distance_m is not None:
        dist = v.spawn_distance_m.sample_many(rng, n)
        ang = rng.uniform(0.0, 2 * math.pi, n)
        spawn = slots + dist[:, None] * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
        data.setdefault("sim", {})["spawn"] = [[float(a), float(b)] for a, b in spawn]
    data["name"] = f"{study.name}-s{index:05d}"
    mission = study._build(data)
    spawn_now = np.asarray(mission.sim.spawn, float) if mission.sim.spawn else None
    wind_path = mission.resolve(mission.sim.wind)
    if mission.sim.aircraft == "kinematic" and wind_path is not None:
        raise ConfigError(f"wind {mission.sim.wind!r} with aircraft 'kinematic': the kinematic stand-in has no drag; "
                          "use qav250 or F450, or calm air")
    if wind_path is not None and not wind_path.is_file():
        raise ConfigError(f"sim.wind {mission.sim.wind!r}: no such file ({wind_path})")
    params = {
        "scenario": index, "seed": seed, "cell": cell_i, "repeat": index // len(cells) if cell_i >= 0 else 0,
        "n_followers": n, "wind": wind_label(mission.sim.wind),
        "spawn_distance_m": (float(np.mean(np.linalg.norm(spawn_now - slots, axis=-1)))
                             if spawn_now is not None else math.nan),
        "alg37_D": float(mission.alg37.disturbance_bound), "rate_hz": float(mission.law.rate_hz),
        "tau": float(mission.proposed.tau), "loss": float(mission.sim.loss),
        "latency_ms": float(mission.sim.latency_ms), "speed": float(study.speed), "aircraft": mission.sim.aircraft,
    }
    return Flight(index, seed, mission, params)


def plan_flights(study: SitlStudy) -> list[Chunk]:
    """One chunk per scenario, `s00003`; the keys depend only on the study, so a rerun finds the same ones."""
    return [Chunk(f"s{i:05d}", study.n_followers, (i,)) for i in range(study.scenarios)]


# ---------------------------------------------------------------------- ports
def lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "etasmc-sitl-ports"
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def reserve_port_block(n: int, *, candidates: list[int] | None = None) -> Iterator[int]:
    """A block of UDP ports for one scenario's simulators (base..base+n-1, base+10, base+40..base+40+n-1, as
    `fleet.simproc` uses with a given base), held for the whole block: a file lock per base in the temporary
    folder (released by the kernel if the process dies), so no other task on this machine picks it, and a probe
    that every port is free now. `candidates`: bases to try in this order (default: random bases 20000-58900)."""
    import fcntl

    from etasmc_sitl.fleet.simproc import free_port_block

    if candidates is None:
        rng = random.Random(os.getpid() ^ time.monotonic_ns())
        candidates = [rng.randrange(20000, 59000, 100) for _ in range(200)]
    d = lock_dir()
    for base in candidates:
        fh = open(d / f"{base}.lock", "w")  # noqa: SIM115 - held across the yield, closed in finally
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            fh.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                continue
            raise
        try:
            try:
                free_port_block(n, base)
            except LinkError:
                continue
            fh.write(f"{os.getpid()}\n")
            fh.flush()
            yield base
            return
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
    raise LinkError("no free, unreserved block of UDP ports found for the simulator")


def is_port_error(exc: BaseException, flight_dir: Path) -> bool:
    """A simulator that could not have its ports: the probe found one taken, or the simulator could not bind."""
    text = str(exc)
    if "are not all free" in text or "no free" in text and "ports" in text:
        return True
    if "before it was ready" in text:
        for logf in flight_dir.glob("sim-*.log"):
            with contextlib.suppress(OSError):
                if "cannot bind" in logf.read_text(errors="replace"):
                    return True
    return False


# ---------------------------------------------------------------------- the task
_children_reaper_installed = False


def _install_reaper() -> None:
    """Stop simulators this process started if it exits while they still run (a worker closed mid-flight)."""
    global _children_reaper_installed
    if _children_reaper_installed:
        return
    import atexit

    def reap() -> None:
        try:
            import psutil
        except ImportError:
            return
        for child in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):
                if "etasmc_sitl.cli" in " ".join(child.cmdline()):
                    child.terminate()

    atexit.register(reap)
    _children_reaper_installed = True


def run_flight(study: SitlStudy, chunk: Chunk, *, fly: Callable | None = None) -> pd.DataFrame:
    """Rows of one scenario: fly the scenario's mission (every algorithm of the study, each on a fresh
    simulator on this task's port block) into `<run>/flights/<key>/` and turn its summary into rows. Never
    raises for a failed flight: its rows say completed = False and why. `fly`: stands in for fly_all (tests)."""
    from etasmc_sitl.fleet.sitl import fly_all

    fly = fly or fly_all
    _install_reaper()
    (index,) = chunk.indices
    flight = make_flight(study, index)
    run_dir = getattr(chunk, "run_dir", "")
    if not run_dir:
        raise ConfigError(f"chunk {chunk.key}: a SITL chunk needs its run folder (plan it with sitl.plan_for)")
    run_dir = Path(run_dir)
    rel = Path(FLIGHTS) / chunk.key
    out = run_dir / rel
    t0 = time.monotonic()
    outcomes: list[dict[str, Any]] = []
    summary: pd.DataFrame | None = None
    error = ""
    attempts = 0
    for attempts in range(1, study.attempts + 1):
        if out.exists():
            shutil.rmtree(out)            # a leftover of an interrupted run, or of a failed attempt
        error, outcomes, summary = "", [], None
        try:
            with reserve_port_block(flight.mission.n_followers) as base:
                result = fly(flight.mission, list(study.algorithms), out, speed=float(study.speed),
                             base_port=base, progress=False)
            outcomes = [dataclasses.asdict(o) for o in result.outcomes]
            summary = result.summary
            break
        except Exception as exc:  # noqa: BLE001 - a failed flight is a row, not a crashed sweep
            error = f"{type(exc).__name__}: {exc}"
            outcomes, summary = _read_back(out)
            if is_port_error(exc, out) and attempts < study.attempts:
                log.warning("scenario %s: the simulator could not have its ports (%s); retrying on a new block",
                            chunk.key, exc)
                continue
            break
    rows = scenario_rows(study, chunk, flight, outcomes, summary, error, attempts, str(rel),
                         time.monotonic() - t0)
    return rows


def _read_back(out: Path) -> tuple[list[dict[str, Any]], pd.DataFrame | None]:
    outcomes, summary = [], None
    with contextlib.suppress(OSError, ValueError):
        outcomes = json.loads((out / "outcome.json").read_text())
    with contextlib.suppress(OSError, ValueError, pd.errors.EmptyDataError):
        summary = pd.read_csv(out / "summary.csv")
    return outcomes, summary


def scenario_rows(study: SitlStudy, chunk: Chunk, flight: Flight, outcomes: list[dict[str, Any]],
                  summary: pd.DataFrame | None, error: str, attempts: int, flight_dir: str,
                  wall_s: float) -> pd.DataFrame:
    """Exactly one row per (algorithm, follower) of the study: a flight not flown (an earlier one failed) or
    cut short has completed = False, its reason, and whatever statistics its records gave (else NaN)."""
    by_alg = {o["algorithm"]: o for o in outcomes}
    stats = {}
    if summary is not None and not summary.empty:
        for r in summary.to_dict(orient="records"):
            stats[(r["algorithm"], int(r["follower"]))] = r
    rows = []
    for alg in study.algorithms:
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
            rows.append({"chunk": chunk.key, "algorithm": alg, "follower": f, **flight.params,
                         "completed": ok, "reason": why, "attempts": attempts,
                         "flight_wall_s": float(o.get("wall_s", math.nan)) if o else math.nan,
                         "flight_dir": flight_dir, **{k: s.get(k, math.nan) for k in STATS}})
    return tidy(pd.DataFrame(rows))


def tidy(rows: pd.DataFrame) -> pd.DataFrame:
    """ROW_COLUMNS in order, integers int64, `completed` bool, text as str, the rest float64."""
    out = rows[list(ROW_COLUMNS)].copy()
    for c in ROW_COLUMNS:
        if c in TEXT_COLUMNS:
            out[c] = out[c].astype(str)
        elif c in INT_COLUMNS:
            out[c] = out[c].astype(np.int64)
        elif c == "completed":
            out[c] = out[c].astype(bool)
        else:
            out[c] = out[c].astype(np.float64)
    return out.reset_index(drop=True)


@dataclass(frozen=True)
class FlightChunk(Chunk):
    """A SITL chunk: one scenario, and the run folder its flights are written into (on the worker's machine)."""

    run_dir: str = ""


def plan_for(study: SitlStudy, out: str | Path) -> list[FlightChunk]:
    root = str(Path(out).resolve())
    return [FlightChunk(c.key, c.n_followers, c.indices, root) for c in plan_flights(study)]


def part_failed(path: Path) -> bool:
    """A written scenario part with a row that did not complete (`--retry-failed` flies it again)."""
    import pyarrow.parquet as pq

    return not bool(pq.read_table(path, columns=["completed"]).column("completed").to_pandas().all())


def default_workers() -> int:
    """A simulator and its ground station keep about two cores busy at speed 5: one flight per two cores."""
    return max(1, (os.cpu_count() or 1) // 2)


# ---------------------------------------------------------------------- loading
def sitl_study_from_dict(data: dict[str, Any], where: str = "study", base_dir: str | Path = ".") -> SitlStudy:
    if isinstance(data, dict) and "base_dir" in data:
        raise ConfigError(f"{where}: unknown key 'base_dir' (it is set from the study file's folder)")
    return build(SitlStudy, {**data, "base_dir": str(base_dir)}, where)


# ---------------------------------------------------------------------- report
def summarize(rows: pd.DataFrame, study_axes: list[str] | None = None) -> pd.DataFrame:
    """Per (varied parameters..., algorithm): flights, completed share, mean events per follower, mean and
    fan-zone consensus error (completed flights only)."""
    axes = study_axes if study_axes is not None else varied_columns(rows)
    keys = [*axes, "algorithm"]
    flights = rows.groupby(keys, sort=True)["scenario"].nunique().rename("flights")
    whole = rows.groupby(["scenario", "algorithm"])["completed"].transform("all")   # every follower completed
    done = rows[whole]
    completed = done.groupby(keys, sort=True)["scenario"].nunique().rename("completed")
    g = done.groupby(keys, sort=True)
    out = pd.concat([flights, completed, g["events"].mean().rename("events_per_follower"),
                     g["mean_consensus_error_m"].mean().rename("mean_consensus_error_m"),
                     g["fan_zone_mean_error_m"].mean().rename("fan_zone_mean_error_m"),
                     g["max_consensus_error_m"].max().rename("max_consensus_error_m")], axis=1).reset_index()
    out["completed"] = out["completed"].fillna(0).astype(int)
    return out


def varied_columns(rows: pd.DataFrame) -> list[str]:
    cols = ("wind", "alg37_D", "rate_hz", "tau", "loss", "latency_ms")
    return [c for c in cols if c in rows and rows[c].nunique(dropna=False) > 1]


def completed_flights(rows: pd.DataFrame) -> int:
    """(scenario, algorithm) flights in which every follower's row is completed."""
    return int(rows.groupby(["scenario", "algorithm"])["completed"].all().sum())


def write_sitl_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """summary.csv and report.md of a SITL sweep's run folder (per cell of the varied parameters)."""
    from etasmc_sitl.sweep.dataset import read_manifest, read_rows

    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    manifest = read_manifest(run_dir)
    rows = read_rows(run_dir)
    table = summarize(rows)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "summary.csv", index=False, float_format="%.5g")
    failed = rows[~rows["completed"]].drop_duplicates(["scenario", "algorithm", "reason"])
    flown = completed_flights(rows)
    n_failed = rows.drop_duplicates(["scenario", "algorithm"]).shape[0] - flown
    head = (f"{rows['scenario'].nunique()} scenarios x {len(manifest.get('algorithms', []))} algorithms, "
            f"{flown} flights completed, {n_failed} failed or incomplete. Statistics over completed flights, means over "
            "followers and scenarios.")
    lines = [f"# SITL sweep `{manifest.get('name')}`", "", head, "",
             "| " + " | ".join(table.columns) + " |", "|" + "|".join("---" for _ in table.columns) + "|"]
    for r in table.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    if len(failed):
        lines += ["", "## Failed flights", ""]
        lines += [f"- scenario {r.scenario} ({r.flight_dir}), {r.algorithm}, follower {r.follower}: {r.reason}"
                  for r in failed.itertuples()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


__all__ = ["FORMS", "SitlStudy", "SitlVary", "default_workers", "make_flight", "plan_flights", "plan_for",
           "reserve_port_block", "run_flight", "sitl_study_from_dict", "write_sitl_report"]
