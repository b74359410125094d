"""`fly` for one or several algorithms: each on a fresh simulator (SITL) or on the given vehicles.

Everything lands in one run folder: records.parquet/ (all algorithms), events.csv, summary.csv,
mission.toml (as resolved), outcome.json, preflight-ALG.csv, and per SITL flight the simulator's log
and stop record. A failed or interrupted flight still leaves its records, its outcome and a summary
of what was flown. SIGINT, SIGTERM and SIGHUP land the vehicles first (`interrupts`); the simulator
is stopped after the landing, and never outlives this process.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from etasmc_sitl.errors import ConfigError, EtasmcError, LinkError
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper, StopRequested
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.flight import fly_mission
from etasmc_sitl.fleet.lockstep import run as run_loop
from etasmc_sitl.fleet.outcome import Ending, FlightOutcome, FlightRun, Phase, conclude
from etasmc_sitl.fleet.simproc import Simulator, SimulatorExited
from etasmc_sitl.ports import free_pair
from etasmc_sitl.runlog import windmap
from etasmc_sitl.runlog.flight import (FlightRecorder, add_followers_to_truth, flight_summary, read_records,
                                      truth_path, write_summary)

if TYPE_CHECKING:
    from etasmc_sitl.sim.config import SimOptions

log = logging.getLogger(__name__)

# the simulator's own reference when the mission places its frame by a follower (reference_follower):
# PX4 SITL's default home
SIM_DEFAULT_REFERENCE = (47.397742, 8.545594, 488.0)
SIM_MOCAP_INTERFACE = "127.0.0.1"     # the simulator's NatNet multicast goes out on loopback; the client joins there


@dataclass
class FlyResult:
    outcomes: list[FlightOutcome] = field(default_factory=list)
    summary: pd.DataFrame | None = None
    interrupted: str = ""                 # the first signal received, if any
    exit_code: int | None = None          # 128 + that signal


def write_spawn(mission: Mission, path: Path, sysids: list[int] | None = None) -> Path:
    """The simulator's spawn file: instance j (system id j + 1) stands where the follower flown by
    system id j + 1 starts (follower i = the i-th of `sysids`)."""
    f = mission.frame
    lat, lon, alt = f.reference or SIM_DEFAULT_REFERENCE
    lines = ["# spawn points written by etasmc-sitl fly (paper frame)", "[reference]",
             f"lat_deg = {lat!r}", f"lon_deg = {lon!r}", f"alt_amsl_m = {alt!r}", ""]
    order = list(range(mission.n_followers))
    if sysids:
        order = [sysids.index(j + 1) for j in range(mission.n_followers)]
    for follower in order:
        x, y = mission.sim.spawn[follower]
        lines += ["[[vehicle]]", f"x_m = {float(x)!r}", f"y_m = {float(y)!r}", ""]
    path.write_text("\n".join(lines))
    return path


def sim_options(mission: Mission, out: Path, speed: float, algorithm: str, *, spawn: Path | None = None,
                mocap_port: int = 0, lockstep: bool = False, participants: int = 1) -> SimOptions:
    """The simulator's settings for one flight of the mission (`sim.config.SimOptions`, validated as the
    simulator validates them, so what it would refuse is refused here before it starts); `spawn`: the spawn file
    `write_spawn` wrote. Its ports are the starter's to pick (fleet/simproc.py): here a block of the layout it
    picks, so that the check holds for any block it finds."""
    from etasmc_sitl.fleet.simproc import gcs_offset, vehicle_offset
    from etasmc_sitl.sim.config import MocapOptions, SimOptions, initial_params, parse_dropout

    s = mission.sim
    mocap = None
    if mission.positions.source == "mocap" and mocap_port:
        mc, sm = mission.positions.mocap, s.mocap
        dropouts = tuple(parse_dropout(f"{body}:{start}:{float(duration)!r}") for body, start, duration in sm.dropouts)
        mocap = MocapOptions(port=mocap_port, interface=SIM_MOCAP_INTERFACE, rate_hz=float(sm.rate_hz),
                             noise_m=float(sm.noise_m), latency_ms=float(sm.latency_ms), dropouts=dropouts,
                             origin_m=tuple(float(v) for v in mc.origin_m), yaw_deg=float(mc.yaw_deg))
    n, base = mission.n_followers, 20000
    return SimOptions(
        vehicles=n, base_port=base, gcs_port=base + gcs_offset(n, False), vehicle_port_base=base + vehicle_offset(n),
        aircraft=s.aircraft, wind=mission.resolve(s.wind), spawn=spawn, speed=speed,
        loss=float(s.loss), latency_ms=float(s.latency_ms), jitter_ms=float(s.jitter_ms), seed=s.seed,
        truth=truth_path(out, algorithm), mocap=mocap,
        params=initial_params(s.aircraft, s.velocity_loop, tuple((k, float(v)) for k, v in sorted(s.params.items()))),
        lockstep=lockstep, lockstep_participants=participants, lockstep_silence_s=float(s.lockstep_silence_s))


def sim_args(mission: Mission, out: Path, speed: float, algorithm: str, sysids: list[int] | None = None,
             mocap_port: int = 0, lockstep: bool = False, participants: int = 1) -> list[str]:
    """`etasmc-sitl sim`'s command line for one flight (without --vehicles and the ports: simproc adds them):
    `sim_options` as flags, and what belongs to the process: its stop record in the run folder, its exit with
    fly's, the wind map of the flight's area."""
    spawn = write_spawn(mission, out / "spawn.toml", sysids) if mission.sim.spawn else None
    options = sim_options(mission, out, speed, algorithm, spawn=spawn, mocap_port=mocap_port, lockstep=lockstep,
                          participants=participants)
    args = [*options.to_argv(ports=False), "--exit-with-parent", "--stop-record", str(out / f"sim-{algorithm}.json")]
    if options.wind is not None:
        # the wind over the flight's area at the leader's height, for the reports (runlog.windmap): the slots along
        # the leader's path, the spawn points and the fan zone
        sq = mission.sequence
        area = [(p[0] - d[0], p[1] - d[1]) for p in (sq.leader_start, sq.leader_end) for d in mission.formation.delta]
        zone = mission.fan_zone
        area += [tuple(p) for p in mission.sim.spawn] + ([(x, y) for x in zone[0] for y in zone[1]] if zone else [])
        grid = windmap.grid_around(area, (sq.leader_start[2], sq.leader_end[2]))
        args += ["--wind-map", str(windmap.wind_map_path(out, algorithm)), *grid.flags()]
    return args


def sitl_mocap(mission: Mission, port: int) -> Mission:
    """The mission with its mocap system replaced by the simulator's NatNet server (libmotioncapture's
    `optitrack` backend on loopback); the room frame and the bodies stay the mission's."""
    positions = mission.positions
    mc = dataclasses.replace(positions.mocap, type="optitrack", hostname="127.0.0.1", port=port,
                             interface_ip=SIM_MOCAP_INTERFACE)
    return dataclasses.replace(mission, positions=dataclasses.replace(positions, mocap=mc))


def check_sitl(mission: Mission, sysids: list[int] | None) -> None:
    """What the simulator would refuse, refused before it starts (its error would only reach its log)."""
    from etasmc_sitl.sim.config import AIRCRAFT, MAX_VEHICLES

    if mission.n_followers > MAX_VEHICLES:
        raise ConfigError(f"the mission has {mission.n_followers} followers: the simulator flies at most {MAX_VEHICLES} "
                          "vehicles (one UDP port block each); fly fewer, or --connect to vehicles of your own")
    if mission.sim.aircraft not in AIRCRAFT:
        raise ConfigError(f"aircraft {mission.sim.aircraft!r} is not known; accepted: {', '.join(AIRCRAFT)}")
    wind = mission.resolve(mission.sim.wind)
    if wind is not None and not wind.is_file():
        raise ConfigError(f"[sim] wind = {mission.sim.wind!r}: no such file {wind}")
    if wind is not None and mission.sim.aircraft == "kinematic":
        raise ConfigError("the kinematic stand-in has no drag: a wind table needs aircraft qav250 or F450")
    sim_options(mission, Path("."), 1.0, "check", mocap_port=10000 if mission.positions.source == "mocap" else 0)
    n = mission.n_followers
    if sysids and sorted(sysids) != list(range(1, n + 1)):
        raise ConfigError(f"--sysids {','.join(map(str, sysids))}: in SITL the simulator's vehicles have system ids "
                          f"1..{n}; give an order of those (or --connect to other vehicles)")


def fly_all(mission: Mission, algorithms: list[str], out: Path, *, speed: float = 1.0,
            connect: list[str] | None = None, sysids: list[int] | None = None, dry_run: bool = False,
            base_port: int | None = None, progress: bool = True, interrupts: Interrupts | None = None,
            logs: bool = True, logs_timeout_s: float = 60.0, tlog: bool = True,
            decentralized: bool = False, lockstep: bool | None = None, vehicle_tlogs: bool = False) -> FlyResult:
    """Fly each algorithm in turn (stopping at the first that does not complete). Signals are caught for
    the whole call (main thread only), unless the caller passes its own `interrupts`. `logs`: download every
    vehicle's ULog after each flight (`logs/ALG-sysidN.ulg`); `tlog`: write `ground-ALG.tlog`. `decentralized`:
    one process per follower on the middleware (decentral.py), the ground station starting and watching them.
    `vehicle_tlogs` (SITL): each vehicle's own tlog in `vehicle-tlogs-ALG/vehicle-SYSID.tlog`.

    `lockstep` (default: in SITL yes, with --connect never): the simulator's vehicle time waits for the ground
    station (`clock_of` says which clock a flight gets, and why); `speed` may then be math.inf ('max')."""
    lockstep = clock_of(mission, connect, decentralized, lockstep) == "lockstep"
    if math.isinf(speed) and not lockstep:
        raise ConfigError("--speed max needs lockstep (in real time the ground station could not keep up): drop "
                          "--realtime, or give a number")
    if not connect:
        check_sitl(mission, sysids)
    elif mission.positions.source == "mocap" and not mission.positions.mocap.hostname:
        raise ConfigError("[positions.mocap] hostname is empty: with --connect the ground station reads the real "
                          f"motion-capture system ({mission.positions.mocap.type}); set its address (in SITL the "
                          "simulator's own server is used)")
    out.mkdir(parents=True, exist_ok=True)
    (out / "mission.toml").write_text(mission.to_toml())
    result = FlyResult()
    messages: dict[tuple[str, int], int] = {}
    with Interrupts() if interrupts is None else contextlib.nullcontext(interrupts) as intr:
        try:
            with FlightRecorder(out) as recorder:
                for alg in algorithms:
                    if intr.requested:
                        break
                    flown = list(result.outcomes)
                    run = FlightRun(FlightOutcome(alg, False, "not started"),
                                    on_change=lambda o, flown=flown: _write_outcomes(out, [*flown, o]))
                    outcome = _fly_one(mission, alg, out, recorder, run, speed=speed, connect=connect, sysids=sysids,
                                       dry_run=dry_run, base_port=base_port, progress=progress, interrupts=intr,
                                       logs=dict(logs=logs, logs_timeout_s=logs_timeout_s, tlog=tlog),
                                       decentralized=decentralized, lockstep=lockstep, vehicle_tlogs=vehicle_tlogs)
                    result.outcomes.append(outcome)
                    messages |= {(alg, f): n for f, n in outcome.setpoint_messages.items()}
                    _write_outcomes(out, result.outcomes)
                    if not outcome.completed:
                        break
        finally:
            _write_outcomes(out, result.outcomes)
            records = read_records(out)
            if not records.empty:
                result.summary = flight_summary(records, messages, mission.fan_zone or None)
                write_summary(result.summary, out)
            if intr.requested:
                result.interrupted = intr.first.name
                result.exit_code = intr.exit_code
    return result


def _write_outcomes(out: Path, outcomes: list[FlightOutcome]) -> None:
    """outcome.json, replaced whole (a reader never sees half a file); NaN written as null."""
    tmp = out / ".outcome.json.tmp"
    tmp.write_text(json.dumps([o.as_json() for o in outcomes], indent=2))
    tmp.replace(out / "outcome.json")


def _truth_followers(out: Path, alg: str, order: list[int]) -> None:
    """The simulator's truth CSV knows system ids only: give it the follower of each (follower i flies the
    i-th of `order`), once the simulator has stopped. A truth file that cannot be rewritten stays as it is."""
    try:
        add_followers_to_truth(truth_path(out, alg), {s: i + 1 for i, s in enumerate(order)})
    except (OSError, ValueError) as exc:     # pandas' ParserError and EmptyDataError are ValueErrors
        log.warning("truth-%s.csv kept without its follower column: %s", alg, exc)


def _failed(alg: str, ending: Ending, detail: str, phase: Phase, **kw) -> FlightOutcome:
    o = FlightOutcome(alg, False, "", phase=phase, **kw)
    conclude(o, ending, detail)
    return o


def clock_of(mission: Mission, connect: list[str] | None, decentralized: bool, asked: bool | None) -> str:
    """Which clock a flight gets: "realtime" with --connect (real vehicles have no other) or when asked; else
    "lockstep" (a link's latency, jitter and loss included: drawn in vehicle time; motion capture included: its
    frames and forwarded poses; a decentralized flight included: every follower process and the ground station
    are participants, the middleware's messages counted and delivered in vehicle time)."""
    if connect or asked is False:
        return "realtime"
    return "lockstep"


def _fly_one(mission: Mission, alg: str, out: Path, recorder: FlightRecorder, run: FlightRun, *, speed, connect,
             sysids, dry_run, base_port, progress, interrupts: Interrupts, logs: dict,
             decentralized: bool = False, lockstep: bool = False, vehicle_tlogs: bool = False) -> FlightOutcome:
    if connect and decentralized:
        from etasmc_sitl.fleet.decentral import fly_decentralized

        async def decentral() -> FlightOutcome:
            stopper = Stopper(interrupts)
            try:
                return await fly_decentralized(mission, alg, list(connect), out, speed=1.0, stopper=stopper, run=run,
                                               logs=logs, sysids=sysids, connected=True)
            finally:
                stopper.close()

        return asyncio.run(decentral())
    if connect:
        try:
            return asyncio.run(fly_mission(mission, alg, list(connect), recorder, speed=1.0, sysids=sysids,
                                           dry_run=dry_run, progress=progress, interrupts=interrupts, run=run, **logs))
        except EtasmcError as exc:
            return _failed(alg, Ending.REFUSED if isinstance(exc, ConfigError) else Ending.ERROR, str(exc),
                           Phase.CONNECT)
    return run_loop(_fly_sitl(mission, alg, out, recorder, run, speed=speed, sysids=sysids, dry_run=dry_run,
                              base_port=base_port, progress=progress, interrupts=interrupts, logs=logs,
                              decentralized=decentralized, lockstep=lockstep, vehicle_tlogs=vehicle_tlogs),
                    lockstep_on=lockstep)


async def _fly_sitl(mission: Mission, alg: str, out: Path, recorder: FlightRecorder, run: FlightRun, *, speed, sysids,
                    dry_run, base_port, progress, interrupts: Interrupts, logs: dict,
                    decentralized: bool = False, lockstep: bool = False, vehicle_tlogs: bool = False) -> FlightOutcome:
    """One SITL flight: the simulator is a child process and `watch()` of it a task of the flight's TaskGroup,
    so its death ends the flight at once (with the outcome so far and the reason); the flight knows its vehicles
    are gone then, and asks nothing more of them."""
    stopper = Stopper(interrupts)
    run.outcome = _failed(alg, Ending.SIMULATOR_EXITED, "the simulator did not start", Phase.SIMULATOR)
    mocap_port = 0
    if mission.positions.source == "mocap":
        try:
            mocap_port = free_pair()
        except LinkError as exc:
            return _failed(alg, Ending.ERROR, str(exc), Phase.SIMULATOR)
        mission = sitl_mocap(mission, mocap_port)
    # decentralized: the ground station and every follower process are participants
    args = sim_args(mission, out, speed, alg, sysids, mocap_port, lockstep,
                    participants=mission.n_followers + 1 if decentralized else 1)
    if vehicle_tlogs:
        args += ["--tlog-dir", str(out / f"vehicle-tlogs-{alg}")]
    sim = Simulator(args, mission.n_followers,
                    out / f"sim-{alg}.log", base_port=base_port, gcs_port=mission.sim.gcs_port or None,
                    stopper=stopper)
    try:
        async with sim:
            try:
                async with asyncio.TaskGroup() as tg:
                    watch = tg.create_task(sim.watch(), name="simulator")
                    side = ("127.0.0.1", sim.ready["lockstep_port"]) if lockstep else None
                    if decentralized:
                        from etasmc_sitl.fleet.decentral import fly_decentralized

                        await fly_decentralized(mission, alg, sim.urls, out, speed=speed, stopper=stopper, run=run,
                                                logs=logs, sysids=sysids, lockstep=side)
                    else:
                        await fly_mission(mission, alg, sim.urls, recorder, speed=speed, sysids=sysids,
                                          dry_run=dry_run, progress=progress, stopper=stopper, run=run,
                                          simulated=True, gone=lambda: not sim.alive(), lockstep=side, **logs)
                    watch.cancel()
            except* SimulatorExited as eg:
                o = run.outcome
                o.completed, o.ending = False, Ending.SIMULATOR_EXITED
                o.reason = f"{eg.exceptions[0]}: {o.reason}"
    except StopRequested as exc:
        return _failed(alg, Ending.INTERRUPTED, str(exc), exc.phase, interrupted=exc.signame)
    except EtasmcError as exc:           # the simulator did not start
        return _failed(alg, Ending.SIMULATOR_EXITED, str(exc), Phase.SIMULATOR)
    finally:
        stopper.close()
        _truth_followers(out, alg, sysids or list(range(1, mission.n_followers + 1)))
    outcome = run.outcome
    if sim.stopped:                       # the simulator wrote sim-ALG.json itself (--stop-record)
        # the setpoint messages that reached each vehicle, counted by the vehicle (the client's count
        # is an estimate: MAVSDK repeats setpoints on its own clock)
        measured = {v["sysid"]: v["setpoints"] for v in sim.stopped.get("per_vehicle", [])}
        order = sysids or list(range(1, mission.n_followers + 1))
        if sorted(measured) == sorted(order):
            outcome.setpoint_messages = {i + 1: measured[s] for i, s in enumerate(order)}
    return outcome
