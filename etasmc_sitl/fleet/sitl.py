"""`fly` for one or several algorithms: each on a fresh simulator (SITL) or on the given vehicles.

Everything lands in one run folder: records.parquet/ (all algorithms), events.csv, summary.csv,
mission.toml (as resolved), outcome.json, and per SITL flight the simulator's log and stop record.
A failed or interrupted flight still leaves its records and a summary of what was flown.
"""

from __future__ import annotations

import asyncio
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.runner import FlightOutcome, fly_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.runlog.flight import FlightRecorder, flight_summary, read_records

log = logging.getLogger(__name__)


@dataclass
class FlyResult:
    outcomes: list[FlightOutcome] = field(default_factory=list)
    summary: pd.DataFrame | None = None


def write_spawn(mission: Mission, path: Path) -> Path:
    f = mission.frame
    lines = ["# spawn points written by etasmc-sitl fly (paper frame)", "[reference]",
             f"lat_deg = {f.reference_lat_deg!r}", f"lon_deg = {f.reference_lon_deg!r}",
             f"alt_amsl_m = {f.reference_alt_m!r}", ""]
    for x, y in mission.sim.spawn:
        lines += ["[[vehicle]]", f"x_m = {float(x)!r}", f"y_m = {float(y)!r}", ""]
    path.write_text("\n".join(lines))
    return path


def sim_args(mission: Mission, out: Path, speed: float, algorithm: str) -> list[str]:
    s = mission.sim
    args = ["--aircraft", s.aircraft, "--speed", repr(speed), "--truth", str(out / f"truth-{algorithm}.csv")]
    wind = mission.resolve(s.wind)
    if wind is not None:
        args += ["--wind", str(wind)]
    if s.spawn:
        args += ["--spawn", str(write_spawn(mission, out / "spawn.toml"))]
    if s.loss or s.latency_ms or s.jitter_ms:
        args += ["--loss", repr(s.loss), "--latency-ms", repr(s.latency_ms), "--jitter-ms", repr(s.jitter_ms)]
    return args


def fly_all(mission: Mission, algorithms: list[str], out: Path, *, speed: float = 1.0,
            connect: list[str] | None = None, sysids: list[int] | None = None, dry_run: bool = False,
            base_port: int | None = None, progress: bool = True) -> FlyResult:
    out.mkdir(parents=True, exist_ok=True)
    (out / "mission.toml").write_text(mission.to_toml())
    result = FlyResult()
    messages: dict[tuple[str, int], int] = {}
    try:
        with FlightRecorder(out) as recorder:
            for alg in algorithms:
                outcome = _fly_one(mission, alg, out, recorder, speed=speed, connect=connect, sysids=sysids,
                                   dry_run=dry_run, base_port=base_port, progress=progress)
                result.outcomes.append(outcome)
                messages |= {(alg, f): n for f, n in outcome.setpoint_messages.items()}
                if not outcome.completed:
                    break
    finally:
        (out / "outcome.json").write_text(json.dumps([asdict(o) for o in result.outcomes], indent=2))
        records = read_records(out)
        if not records.empty:
            result.summary = flight_summary(records, messages, mission.fan_zone or None)
            result.summary.to_csv(out / "summary.csv", index=False)
    return result


def _fly_one(mission: Mission, alg: str, out: Path, recorder: FlightRecorder, *, speed, connect, sysids, dry_run,
             base_port, progress) -> FlightOutcome:
    def go(urls: list[str], sp: float) -> FlightOutcome:
        return asyncio.run(fly_mission(mission, alg, urls, recorder, speed=sp, sysids=sysids, dry_run=dry_run,
                                       progress=progress))

    outcome = None
    if connect:
        try:
            outcome = go(list(connect), 1.0)
        except* EtasmcError as eg:
            outcome = FlightOutcome(alg, False, "; ".join(str(e) for e in _leaves(eg)))
        return outcome
    with running_sim(sim_args(mission, out, speed, alg), mission.n_followers, out / f"sim-{alg}.log",
                     base_port=base_port) as sim:
        try:
            outcome = go(sim.urls, speed)
        except* EtasmcError as eg:
            reason = "; ".join(str(e) for e in _leaves(eg))
            if not sim.alive():
                reason = f"the simulator stopped (exit code {sim.proc.poll()}) mid-flight: {reason}"
            outcome = FlightOutcome(alg, False, reason)
    if sim.stopped:
        (out / f"sim-{alg}.json").write_text(json.dumps(sim.stopped, indent=2))
        # the setpoint messages that reached each vehicle, counted by the vehicle (the client's count
        # is an estimate: MAVSDK repeats setpoints on its own clock)
        measured = {v["sysid"]: v["setpoints"] for v in sim.stopped.get("per_vehicle", [])}
        sysids = sorted(measured)
        if len(sysids) == mission.n_followers:
            outcome.setpoint_messages = {i + 1: measured[s] for i, s in enumerate(sysids)}
    return outcome


def _leaves(eg: BaseExceptionGroup) -> list[BaseException]:
    out = []
    for e in eg.exceptions:
        out.extend(_leaves(e) if isinstance(e, BaseExceptionGroup) else [e])
    return out
