"""Fly a mission: connect, check, take off, form up under the event-triggered law, follow the leader, land.

The sequence, each step keyed to what PX4 reports (never to a sleep):
  connect    every wanted system id found, no other vehicle on the links
  preflight  telemetry rates set (ODOMETRY at `links.telemetry_rate_hz`: twice the law's rate when every
             link carries it); every vehicle healthy, with local and home position and a battery
             report; the local frames put into the paper frame; MIS_TAKEOFF_ALT set
  gate       `preflight.py`: slot distance, battery, health, PX4 parameters, link budget; nothing arms
             unless every vehicle passes (`--dry-run` stops here and prints the table)
  takeoff    ground height read before arming; per vehicle (all at once) arm, armed reported, take
             off; until every vehicle is in the air at 90 % of the take-off altitude above its ground
  offboard   per vehicle: a zero-velocity setpoint stream at 20 Hz for OFFBOARD_PRESTREAM_S of
             vehicle time, then offboard start (repeated while PX4 refuses: TEMPORARILY_REJECTED or
             a lost answer) until its heartbeat reports OFFBOARD
  law        one law task per follower on its vehicle's clock (the ticks below); the geofence and the divergence
             watchdog end the phase (reason in the outcome); a vehicle that leaves OFFBOARD without
             our command is taken over by its pilot: it gets no further command, and the others
             follow `[safety] takeover_policy`
  landing    whatever ended the flight (its end, a signal, a watchdog, an error): every vehicle we
             still command and that answers stops offboard (Hold) and lands; the flight waits for
             every one to report landed and disarmed, under `[safety] land_timeout_s`

Signals come in through `interrupts.Stopper`: the first ends the phase that is running and lands; a
second one during the landing stops waiting for touchdown (the vehicles were told to land).

Lifetimes: one TaskGroup for the flight (telemetry pumps of every vehicle), one for the law tasks.
Run records are written while flying; the outcome always says how and in which phase the flight ended.

Ticks (`TickSchedule`, pure), the design: follower i's law ticks at t_k = t0 + k / rate_hz of its own clock,
its vehicle's ODOMETRY stamps (time since boot; with motion capture the mocap clock), t0 the newest stamp
when the law starts; the law's dt is the time between the ticks served, records and events carry t_k as
`vehicle_time_s` and k / rate_hz as `t_s`.
  - Tick k is served as soon as a sample stamped t_k or later has arrived (less a quarter of a sample
    period: the stamps are whole microseconds, and a real PX4's jitter).
  - A sample that does not come is not waited for: when the clock, estimated as the newest stamp plus the
    wall time since its arrival x the clock's rate (measured over its last samples, at most the speed
    factor), is half a sample period past t_k, the tick is served on the newest sample, if that is at most
    one sample period old: one late or lost sample costs no tick. Two missing: the tick waits for data, and
    without any for `[safety] vehicle_timeout_s` LinkError ends the flight, as before.
  - ODOMETRY runs at twice the law's rate where the links and the ground station's budget allow
    (`links.telemetry_rate_hz`; SITL at speed 5: the law's rate), so a sample stamped at t_k is there
    however the stream is phased, and a late one is replaced by one half a period older.
  - Every follower's newest sample (its own and its neighbours') is moved to t_k by that follower's measured
    velocity (ODOMETRY's), at most two sample periods either way (`extrapolate`); a neighbour's stamp is put
    on follower i's clock by the difference of the two `VehicleClock` leads (real vehicles boot at different
    times). A stale sample (a neighbour's the silence check counts; with mocap also a body unseen as long)
    is used as it is, never extrapolated; the silence hold and every other safety check are unchanged.
  - A ground station that fell behind (a sample of a later tick's time is already in when a tick is served:
    the machine stalled it, or MAVSDK handed over a burst) serves every tick in order, each on the samples of
    its own time from the vehicles' ODOMETRY history (`Latest.sample_at`), as long as it is at most
    CATCH_UP_PERIODS law periods behind its newest sample (with motion capture, whose bodies keep only their
    newest pose: within the extrapolation horizon, that pose moved back by the velocity). The law's
    integrators, adaptive gains and trigger so see the period they were designed for. The catch-up ticks run
    without yielding to the event loop and the sender keeps only the newest setpoint: one setpoint goes out,
    the newest tick's, never a late one after it; so a caught-up tick's observer is driven by the command the
    vehicle flies on meanwhile (the last on-time tick's), not by its own, which the vehicle never got. Further behind, the newest tick due is served and the ones
    between are skipped. In the law phase the GIL switch interval is 1 ms, not Python's 5 ms (`law_phase`): a
    period is 4 ms of wall time at speed 5. A tick's `ground_latency_wall_s` runs from its own sample's
    arrival in the event loop (the pump's time): a tick caught up behind other work shows how late it was; a
    stall of the whole loop, which delays the pump as well, does not.
The outcome counts, per follower, the ticks served, skipped, served before their own sample and caught up
(`ticks`).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import sys
import time
from collections.abc import Awaitable
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from etasmc_sitl.errors import ConfigError, EtasmcError, LinkError
from etasmc_sitl.fleet import logs as ulogs
from etasmc_sitl.fleet import mocap
from etasmc_sitl.fleet import preflight as pf
from etasmc_sitl.fleet import vehicles as vh
from etasmc_sitl.fleet.capture import TlogCapture
from etasmc_sitl.fleet.interrupts import Interrupts, Stopper, StopRequested
from etasmc_sitl.fleet.law import FollowerLaw
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.mocap import MocapSource
from etasmc_sitl.fleet.links import (GROUND_ODOMETRY_BUDGET_HZ, TELEMETRY_PER_LAW_TICK, ground_station_ok, link_budgets,
                                     telemetry_rate_hz)
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.laws import registry
from etasmc_sitl import geodesy, rotations
from etasmc_sitl.frames import ned_to_paper, paper_to_ned
from etasmc_sitl.runlog.flight import FlightRecorder
from etasmc_sitl.runlog.records import K_COLUMNS

log = logging.getLogger(__name__)

SAFETY_TIMEOUT_S = 5.0
MAVSDK_SETPOINT_RATE_HZ = 20.0   # MAVSDK repeats the last offboard setpoint at this wall rate
# PX4 enters OFFBOARD only with a setpoint stream of at least 2 Hz already arriving; PX4's own ROS 2
# offboard example (px4_ros_com offboard_control.cpp) streams for 1 s (10 setpoints at 10 Hz) first.
OFFBOARD_PRESTREAM_S = 1.0
PRESTREAM_PERIOD_S = 1.0 / MAVSDK_SETPOINT_RATE_HZ
# offboard start is repeated while PX4 refuses it for now (MAVSDK reads TEMPORARILY_REJECTED as
# UNKNOWN or COMMAND_DENIED) or its answer was lost
OFFBOARD_RETRY = frozenset({"TIMEOUT", "BUSY", "COMMAND_DENIED", "UNKNOWN"})
OFFBOARD_ATTEMPTS = 8
HEALTH_WAIT_S = 5.0              # wall: for every vehicle to report armable before the gate judges it
MANUAL_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "RATTITUDE"})
LANDING_MODES = frozenset({"LAND"})   # MAVSDK's name for PX4's Land and its Descend failsafe
LAW_SWITCH_INTERVAL_S = 0.001    # the GIL switch interval in the law phase (Python's default: 5 ms)
CATCH_UP_PERIODS = 8             # a ground station this many law periods behind its samples serves each tick


class SafetyStop(EtasmcError):
    """The geofence, the divergence watchdog or the takeover policy ended the law phase."""


@dataclass
class FlightOutcome:
    algorithm: str
    completed: bool
    reason: str
    events: dict[int, int] = field(default_factory=dict)
    setpoint_messages: dict[int, int] = field(default_factory=dict)
    landed: dict[int, bool] = field(default_factory=dict)        # follower -> landed and disarmed at the end
    wall_s: float = 0.0
    sysids: dict[int, int] = field(default_factory=dict)         # follower -> MAVLink system id
    phase: str = ""                       # the phase the flight was in when it ended
    interrupted: str = ""                 # the signal that stopped it ("" = none)
    refused: bool = False                 # refused before anything armed (the set-up is wrong)
    taken_over: list[int] = field(default_factory=list)          # followers whose pilot took over
    time_to_land_s: float = math.nan      # wall s from the start of the landing to every vehicle down
    final: dict[int, dict] = field(default_factory=dict)         # follower -> armed, in_air, mode at the end
    preflight_table: str = ""
    # follower -> its ULog after the flight (fleet/logs.py): {"sysid", "path" (run-folder relative), "bytes",
    # ...} or {"sysid", "path": None, "reason"}
    logs: dict[int, dict] = field(default_factory=dict)
    tlog: dict = field(default_factory=dict)                     # the ground tlog: {"path", "packets"}
    telemetry_rate_hz: float = math.nan   # ODOMETRY's rate asked of every vehicle (Hz of vehicle time)
    # follower -> the law's ticks: {"served" (the records' ticks, plus the one a geofence or divergence stop
    # ended the flight in), "skipped", "extrapolated" (served before their own sample arrived), "caught_up"
    # (served after a later tick's sample was in: the ground station late)}
    ticks: dict[int, dict] = field(default_factory=dict)
    # a decentralized flight (onboard.py, decentral.py): follower -> states sent to its neighbours in the law
    # phase; -> its middleware counters (messages and payload bytes sent, received, dropped per kind; latency);
    # -> its process ({"pid", "returncode", "signal", "log"})
    broadcasts: dict[int, int] = field(default_factory=dict)
    mesh: dict[int, dict] = field(default_factory=dict)
    processes: dict[int, dict] = field(default_factory=dict)

    def as_json(self) -> dict:
        """Plain data for outcome.json: NaN written as null."""
        return _finite(dataclasses.asdict(self))


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _yaw_deg(q_wxyz: tuple[float, float, float, float]) -> float:
    yaw = math.degrees(rotations.yaw_from_quat(q_wxyz))
    return yaw if math.isfinite(yaw) else 0.0


@dataclass
class TickSchedule:
    """The law's ticks on one clock (a vehicle's ODOMETRY stamps, or the mocap clock), seconds: tick k is for
    t_k = t0_s + k * period_s (no accumulated sum), and which one to serve (module docstring). Pure: it is
    told the newest sample's stamp and arrival and reads no clock. `sample_period_s` is the clock's samples'
    (the telemetry's); from it the tolerance on a stamp, how long a tick waits for its own sample past
    t_k, how old a sample may be to stand in for a missing one, and the extrapolation horizon."""

    t0_s: float
    period_s: float
    sample_period_s: float
    catch_up_s: float = math.nan    # how far behind the newest sample a tick is still served (NaN: horizon_s)
    k: int = 0                      # the next tick to serve
    last_k: int | None = None       # the last one served
    served: int = 0
    skipped: int = 0
    extrapolated: int = 0           # served before their own sample arrived
    caught_up: int = 0              # served after a sample of a later tick's time was in (the ground station late)

    @property
    def tolerance_s(self) -> float:
        """A sample stamped this little before t_k is t_k's."""
        return 0.25 * self.sample_period_s

    @property
    def grace_s(self) -> float:
        """How far past t_k (estimated) the tick waits for its own sample."""
        return 0.5 * self.sample_period_s

    @property
    def horizon_s(self) -> float:
        """The furthest a sample is moved in time (either way)."""
        return 2.0 * self.sample_period_s

    @property
    def behind_s(self) -> float:
        """How far behind the newest sample a tick may be and still be served (`catch_up_s`, else the horizon)."""
        return self.catch_up_s if math.isfinite(self.catch_up_s) else self.horizon_s

    @property
    def stand_in_s(self) -> float:
        """How far before t_k the newest sample may be to serve tick k without its own: one sample missing."""
        return self.sample_period_s + self.tolerance_s

    def target_s(self, k: int | None = None) -> float:
        return self.t0_s + (self.k if k is None else k) * self.period_s

    def due(self, newest_s: float) -> bool:
        """Tick k's own sample (or a newer one) is in."""
        return newest_s >= self.target_s() - self.tolerance_s

    def wake_wall_s(self, newest_s: float, newest_wall_s: float, rate: float) -> float | None:
        """When (wall, the arrival's clock) to stop waiting for tick k's own sample and serve it on the newest
        one: the clock, estimated as the newest stamp plus the wall time since its arrival x `rate` (vehicle s
        per wall s, as measured: a simulator may run slower than its speed factor), reaches t_k + grace. None
        when more than one sample is missing (t_k more than `stand_in_s` past the newest): the tick waits for
        data (and is skipped if the next tick's sample is in by then)."""
        t = self.target_s()
        if t - newest_s > self.stand_in_s:
            return None
        return newest_wall_s + (t + self.grace_s - newest_s) / rate

    def newest_due(self, newest_s: float) -> int:
        """The newest tick whose sample (stamped `newest_s` or earlier) is in."""
        return math.floor((newest_s + self.tolerance_s - self.t0_s) / self.period_s)

    def next_k(self, newest_s: float) -> int:
        """The tick to serve now, the newest sample stamped `newest_s`: tick k, also when samples of later ticks
        are already in (the ground station fell behind) as long as t_k is at most `behind_s` before the newest
        sample; further behind, the newest tick due (the ones between are skipped)."""
        if newest_s - self.target_s() <= self.behind_s + self.tolerance_s:
            return self.k
        return max(self.k, self.newest_due(newest_s))

    def take(self, newest_s: float, extrapolated: bool = False) -> tuple[int, float, float]:
        """Serve `next_k(newest_s)` (the ticks skipped, and a tick served late, counted): (k, t_k, dt_s since
        the last tick served)."""
        k = self.next_k(newest_s)
        self.skipped += k - self.k
        self.caught_up += self.newest_due(newest_s) > k
        dt = self.period_s if self.last_k is None else (k - self.last_k) * self.period_s
        self.last_k, self.k = k, k + 1
        self.served += 1
        self.extrapolated += bool(extrapolated)
        return k, self.target_s(k), dt

    def counts(self) -> dict[str, int]:
        return {"served": self.served, "skipped": self.skipped, "extrapolated": self.extrapolated,
                "caught_up": self.caught_up}


def extrapolate(pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s, horizon_s: float) -> np.ndarray:
    """Samples' positions (3,) or (M, 3) moved by `dt_s` (one per sample, clipped to +- horizon_s) at their
    measured velocities (the same shape); a sample whose velocity or dt is not finite (none measured yet)
    unmoved. Plain floats inside: a tick moves two or three samples, where numpy's per-call cost dominates."""
    pos = np.asarray(pos_m, float)
    rows = pos.reshape(-1, 3).tolist()
    vels = np.asarray(vel_m_s, float).reshape(-1, 3).tolist()
    dts = np.asarray(dt_s, float).reshape(-1).tolist()
    for row, (vx, vy, vz), dt in zip(rows, vels, dts, strict=True):
        dt = min(max(dt, -horizon_s), horizon_s)
        if math.isfinite(dt) and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz):
            row[0] += vx * dt
            row[1] += vy * dt
            row[2] += vz * dt
    return np.array(rows).reshape(pos.shape)


def _first_leaf(eg: BaseExceptionGroup) -> BaseException:
    e: BaseException = eg
    while isinstance(e, BaseExceptionGroup):
        e = e.exceptions[0]
    return e


async def _all(coros: list[Awaitable]) -> None:
    """Run every coroutine at once; the first EtasmcError is raised, the others are cancelled."""
    try:
        async with asyncio.TaskGroup() as tg:
            for c in coros:
                tg.create_task(c)
    except* EtasmcError as eg:
        raise _first_leaf(eg) from None


class Fleet:
    """The vehicles a flight commands, by follower index (0-based): every follower's (the centralized ground
    station) or one (a decentralized follower's on-board computer, `onboard.py`). `fleet[i]` is follower
    i + 1's vehicle; iterating gives the vehicles in follower order, `items()` (follower, vehicle)."""

    def __init__(self, links: list[vh.VehicleLink] | dict[int, vh.VehicleLink]) -> None:
        self._by = dict(sorted(links.items())) if isinstance(links, dict) else dict(enumerate(links))

    def __getitem__(self, i: int) -> vh.VehicleLink:
        return self._by[i]

    def __iter__(self):
        return iter(self._by.values())

    def __len__(self) -> int:
        return len(self._by)

    def items(self):
        return self._by.items()

    def __contains__(self, i: int) -> bool:
        return i in self._by

    @property
    def followers(self) -> list[int]:
        return list(self._by)


class Flight:
    """One algorithm flown once on connected vehicles; `links[i]` is follower i + 1's vehicle (`Fleet`)."""

    def __init__(self, mission: Mission, algorithm: str, links: list[vh.VehicleLink] | dict[int, vh.VehicleLink],
                 recorder: FlightRecorder,
                 *, speed: float = 1.0, progress: bool = True, stopper: Stopper | None = None,
                 urls: list[str] | None = None, mocap: MocapSource | None = None) -> None:
        self.m = mission
        self.algorithm = algorithm
        self.links = Fleet(links)
        self.rec = recorder
        self.speed = speed
        self.progress = progress
        self.stopper = stopper
        self.urls = list(urls or [])
        self.mocap = mocap
        self.bodies = [mission.positions.mocap.body(i, v.sysid) for i, v in self.links.items()]
        self.leader = VirtualLeader(mission.sequence)
        self.delta = np.asarray(mission.formation.delta, float)
        n = mission.n_followers
        self.offsets_ned = np.zeros((n, 3))
        self.events = {i: 0 for i in self.links.followers}
        self.offboard_wall: dict[int, list[float]] = {i: [] for i in self.links.followers}  # [start, stop]
        self.held: set[int] = set()
        self.taken_over: dict[int, str] = {}        # follower index -> the mode it was found in
        self.t0_vehicle: list[float] = [0.0] * n
        self.yaw_deg = [0.0] * n
        self.neighbours = [[int(j) for j in np.flatnonzero(row)] for row in mission.graph.graph.adjacency]
        self.phase = "preflight"
        self.phase_before_landing = ""
        self.armed_any = False
        self._frozen = False
        self.checks: list[pf.VehicleCheck] = []
        self.logs = True                  # download every vehicle's ULog once it is down (logs.py)
        self.logs_timeout_s = 60.0
        self.telemetry_rate_hz = telemetry_rate_hz(self.urls, len(self.links), mission.law.rate_hz,
                                                   mission.safety.link_bytes_per_s, speed=speed)
        self.schedules: dict[int, TickSchedule] = {}
        for v in self.links:
            v.latest.clock_track = vh.VehicleClock(speed)

    # ------------------------------------------------------------------ frames
    def wall(self, vehicle_s: float, slack_s: float = 5.0) -> float:
        """A vehicle-time deadline as wall seconds (plus slack for start-up and the link)."""
        return vehicle_s / self.speed + slack_s

    async def wait_vehicle_s(self, predicate, vehicle_s: float, what: str) -> None:
        """`predicate()` within `vehicle_s` of the vehicles' own time (vh.wait_until_vehicle_time): the
        take-off and landing deadlines, which a simulator slower than its speed factor must not cut short.
        Silence for `[safety] vehicle_timeout_s` (as wall time at the speed factor, plus slack) or four times
        the deadline's wall estimate ends the wait anyway."""
        await vh.wait_until_vehicle_time(predicate, self.links, vehicle_s, what,
                                         silence_wall_s=self.wall(self.m.safety.vehicle_timeout_s, slack_s=1.0),
                                         max_wall_s=4.0 * self.wall(vehicle_s))

    def _ned_positions(self) -> np.ndarray:
        """Every follower's latest position in the paper frame's NED, (N, 3); NaN for a follower not in the fleet."""
        ned = np.full((self.m.n_followers, 3), np.nan)
        for i, v in self.links.items():
            ned[i] = v.latest.pos_ned_m
        return ned + self.offsets_ned

    def paper_positions(self) -> np.ndarray:
        """Every vehicle's latest position in the common paper frame, (N, 3) (NaN for one not in the fleet)."""
        return ned_to_paper(self._ned_positions())

    def compute_offsets(self) -> None:
        """Each vehicle's local frame -> the paper frame (as NED offsets), from its home (FrameSpec)."""
        f = self.m.frame
        if f.mode == "shared_local":
            return
        homes = {}
        for i, v in self.links.items():
            home = v.latest.home_lat_lon_alt
            if home is None:
                raise LinkError(f"vehicle {v.sysid}: no home position, cannot place its local frame "
                                f"(frame.mode = 'home_offsets'); use 'shared_local' for motion capture")
            homes[i] = home
        if f.reference is not None:
            ref, base = f.reference, np.zeros(3)
        else:                      # follower k's home is its slot at the leader's start, on the ground
            k = f.reference_follower - 1
            if k not in homes:
                raise ConfigError(f"frame.reference_follower = {k + 1}: that follower's vehicle is not flown here; "
                                  "give [frame] reference (lat, lon, alt) instead")
            ref = homes[k]
            slot = np.asarray(self.m.sequence.leader_start, float) - self.delta[k]
            base = paper_to_ned(np.array((slot[0], slot[1], 0.0)))
        for i, v in self.links.items():
            # the vehicle's home in the paper frame's NED, by PX4's own projection and Earth radius (the same
            # as the vehicle's: both ends of the link put the frames together the same way)
            home_ned = np.asarray(geodesy.ned_offset_m(homes[i], ref))
            self.offsets_ned[i] = base + home_ned - np.asarray(v.latest.home_local_ned_m)

    # ------------------------------------------------------------------ sequence
    async def preflight(self) -> None:
        rate = self.telemetry_rate_hz
        if rate < TELEMETRY_PER_LAW_TICK * self.m.law.rate_hz:
            high = TELEMETRY_PER_LAW_TICK * self.m.law.rate_hz
            if not ground_station_ok(len(self.links), high, self.speed):
                why = (f"{len(self.links)} vehicles x {high:g} Hz at speed {self.speed:g} would be more than the "
                       f"ground station's {GROUND_ODOMETRY_BUDGET_HZ:g} samples per wall second")
            else:
                budgets = link_budgets(self.urls, len(self.links), high, self.m.safety.link_bytes_per_s)
                why = "the links cannot carry it: " + "; ".join(b.describe() for b in budgets)
            log.warning("ODOMETRY at %g Hz, the law's rate, not %g Hz (%s): a late or lost sample costs no tick, it is "
                        "extrapolated by its velocity for up to %.0f ms", rate, high, why, 2e3 / rate)
        for v in self.links:
            await vh.set_rates(v, rate)
        need_home = self.m.frame.mode == "home_offsets"

        bodies = dict(zip((v.sysid for v in self.links), self.bodies))

        def missing(v: vh.VehicleLink) -> list[str]:
            lt = v.latest
            seen = self.mocap is None or self.mocap.bodies[bodies[v.sysid]].pos_m is not None
            return [what for what, ok in (
                ("a health report", lt.health_detail != vh.NO_HEALTH_REPORT),
                ("ODOMETRY (position and clock)", lt.time_s is not None),
                ("BATTERY_STATUS", math.isfinite(lt.battery_percent)),
                ("HOME_POSITION", lt.home_lat_lon_alt is not None or not need_home),
                (f"its motion-capture body {bodies[v.sysid]!r} in the mocap frames", seen)) if not ok]

        try:
            await vh.wait_until(lambda: not any(missing(v) for v in self.links), self.m.safety.connect_timeout_s,
                                "every vehicle's health report, position, clock, battery and home"
                                + (" and its mocap body" if self.mocap is not None else ""))
        except LinkError as exc:
            raise LinkError(f"{exc}: " + "; ".join(f"vehicle {v.sysid} lacks {', '.join(missing(v))}"
                                                    for v in self.links if missing(v))) from None
        # PX4 reports armable once its own checks pass (a few seconds after boot on a real vehicle); one
        # that stays unhealthy is refused by the gate, which names why
        with contextlib.suppress(LinkError):
            await vh.wait_until(lambda: all(v.latest.health_ok for v in self.links), HEALTH_WAIT_S, "health")
        self.compute_offsets()
        alt = self.m.sequence.takeoff_alt_m
        for v in self.links:
            await vh.command(lambda v=v: v.action.set_takeoff_altitude(alt), SAFETY_TIMEOUT_S,
                             f"vehicle {v.sysid}: set takeoff altitude")

    async def gate(self) -> list[pf.VehicleCheck]:
        """Every pre-arm check of every vehicle; PreflightRefused (nothing armed) when any fails."""
        budgets = link_budgets(self.urls, len(self.links), self.telemetry_rate_hz, self.m.safety.link_bytes_per_s) \
            if self.urls else []
        pos = self.positions()
        own = self.paper_positions()
        forwarding = self.mocap is not None and self.m.positions.mocap.forward != "none"
        checks = []
        for p, (i, v) in enumerate(self.links.items()):
            params, problems = await pf.read_params(v, mocap=forwarding)
            if self.mocap is not None:
                problems += pf.body_problems(self.bodies[i], pos[i], own[i])
            if forwarding:
                problems += pf.shared_link_problems(v, self.links)
            link = budgets[min(p * len(budgets) // len(self.links), len(budgets) - 1)] if budgets else None
            checks.append(pf.check_vehicle(self.m, i, v, pos[i], params, problems, link))
        self.checks = checks
        pf.write_csv(checks, self.rec.out / f"preflight-{self.algorithm}.csv")
        table = pf.format_table(checks)
        problems = [f"follower {c.follower} (sysid {c.sysid}): {p}" for c in checks for p in c.problems]
        if problems:
            raise pf.PreflightRefused(problems, table)
        return checks

    async def take_off(self) -> None:
        alt = self.m.sequence.takeoff_alt_m
        ground = {i: float(v.latest.pos_ned_m[2]) for i, v in self.links.items()}     # before anything arms
        self.armed_any = True                                            # from here on, land on the way out

        async def one(v: vh.VehicleLink) -> None:
            await vh.command(v.action.arm, 10.0, f"vehicle {v.sysid}: arm")
            await vh.wait_until(lambda: v.latest.armed, self.wall(3.0), f"vehicle {v.sysid} to report armed")
            await vh.command(v.action.takeoff, 10.0, f"vehicle {v.sysid}: takeoff")

        await _all([one(v) for v in self.links])
        await self.wait_vehicle_s(lambda: all(v.latest.in_air and ground[i] - v.latest.pos_ned_m[2] >= 0.9 * alt
                                              for i, v in self.links.items()),
                                  self.m.safety.takeoff_timeout_s,
                                  f"every vehicle in the air at {0.9 * alt:.2f} m or more above its ground: "
                            + ", ".join(f"{v.sysid}: {ground[i] - v.latest.pos_ned_m[2]:.2f} m, "
                                        f"in_air={v.latest.in_air}" for i, v in self.links.items()))

    async def take_off_offboard(self) -> None:
        """Indoor take-off without PX4's Takeoff mode, the vehicles already in OFFBOARD on the ground
        (`start_offboard`): arm in OFFBOARD, climb at `climb_m_s` until 95 % of the take-off altitude above
        the vehicle's own ground, then hold (zero velocity). Needs only a local position (the mocap's)."""
        seq = self.m.sequence
        alt = seq.takeoff_alt_m
        ground = {i: float(v.latest.pos_ned_m[2]) for i, v in self.links.items()}     # before anything arms
        self.phase = "takeoff"
        self.armed_any = True

        async def one(i: int, v: vh.VehicleLink) -> None:
            await vh.command(v.action.arm, 10.0, f"vehicle {v.sysid}: arm")
            await vh.wait_until(lambda: v.latest.armed, self.wall(3.0), f"vehicle {v.sysid} to report armed")
            v.sender.send(0.0, 0.0, -seq.climb_m_s, self.yaw_deg[i])
            await self.wait_vehicle_s(lambda: ground[i] - v.latest.pos_ned_m[2] >= 0.95 * alt,
                                      self.m.safety.takeoff_timeout_s,
                                      f"vehicle {v.sysid} at {0.95 * alt:.2f} m above its ground (climbing in OFFBOARD)")
            v.sender.send(0.0, 0.0, 0.0, self.yaw_deg[i])

        await _all([one(i, v) for i, v in self.links.items()])

    async def land_offboard(self) -> None:
        """Indoor landing without PX4's Land mode: descend in OFFBOARD at `descent_m_s` until PX4's land detector
        reports the vehicle landed and PX4 disarms it (COM_DISARM_LAND)."""
        seq = self.m.sequence
        mine = [i for i in self.links.followers if i not in self.taken_over]
        for i in mine:
            self.links[i].sender.send(0.0, 0.0, seq.descent_m_s, self.yaw_deg[i])
        await self.wait_vehicle_s(lambda: all(not self.links[i].latest.armed and not self.links[i].latest.in_air
                                              for i in mine),
                                  self.m.safety.land_timeout_s,
                                  f"every vehicle landed and disarmed (descending at {seq.descent_m_s:g} m/s in OFFBOARD)")

    async def start_offboard(self) -> None:
        async def stream(i: int, v: vh.VehicleLink) -> None:
            # MAVSDK stops its own repetition at the first heartbeat without OFFBOARD (OffboardImpl::
            # process_heartbeat), so until PX4 reports OFFBOARD the stream is ours
            while True:
                v.sender.send(0.0, 0.0, 0.0, self.yaw_deg[i])
                await asyncio.sleep(PRESTREAM_PERIOD_S)

        async def one(i: int, v: vh.VehicleLink) -> None:
            self.yaw_deg[i] = _yaw_deg(v.latest.q_wxyz)
            async with asyncio.TaskGroup() as tg:
                streaming = tg.create_task(stream(i, v), name=f"prestream-{v.sysid}")
                try:
                    t_start = v.latest.pos_time_s
                    await vh.wait_vehicle_time(v, t_start + OFFBOARD_PRESTREAM_S,
                                               self.wall(self.m.safety.vehicle_timeout_s + OFFBOARD_PRESTREAM_S))
                    await vh.command(v.offboard.start, 5.0, f"vehicle {v.sysid}: offboard start",
                                     attempts=OFFBOARD_ATTEMPTS, retry_on=OFFBOARD_RETRY, pause_s=0.2)
                    await vh.wait_until(lambda: v.latest.flight_mode == "OFFBOARD", self.wall(3.0),
                                        f"vehicle {v.sysid} to report OFFBOARD (it reports {v.latest.flight_mode})")
                finally:
                    streaming.cancel()
            self.offboard_wall[i] = [time.monotonic(), math.nan]

        await _all([one(i, v) for i, v in self.links.items()])

    # ------------------------------------------------------------------ landing
    async def land_everyone(self) -> tuple[bool, str]:
        """Stop offboard and land every vehicle we still command (all but the taken-over ones); wait until
        each reports landed and disarmed, and for any taken-over vehicle PX4 is landing on its own. Returns
        (all of ours down, what was skipped)."""
        self.phase_before_landing, self.phase = self.phase, "landing"
        mine = [i for i in self.links.followers if i not in self.taken_over]

        log.warning("%s flight ends in phase %s: landing every vehicle still under our command (system ids %s)",
                    self.algorithm, self.phase_before_landing, [self.links[i].sysid for i in mine])

        silent_s = self.m.safety.vehicle_timeout_s / self.speed + 1.0

        def down(i: int) -> bool:
            lt = self.links[i].latest
            if lt.flight_mode in MANUAL_MODES:
                return True                      # a pilot flies it now (noted below)
            return not lt.armed and not lt.in_air

        def silent(i: int) -> bool:
            return time.monotonic() - self.links[i].latest.wall_s > silent_s

        async def one(i: int) -> None:
            v = self.links[i]
            if v.latest.flight_mode in MANUAL_MODES:
                self._take_over(i, v.latest.flight_mode)
                return
            if down(i):
                return                           # landed and disarmed already (the indoor landing, a failsafe)
            if self.m.sequence.landing == "offboard" and v.latest.flight_mode == "OFFBOARD":
                # indoors: descend in OFFBOARD (PX4's Hold, which `offboard stop` asks for, needs a global
                # position); PX4's land detector disarms it on the ground
                v.sender.send(0.0, 0.0, self.m.sequence.descent_m_s, self.yaw_deg[i])
                return
            # a vehicle heard from is asked until it answers; a silent one once (its radio may hear)
            attempts, timeout_s = (1, 2.0) if silent(i) else (3, SAFETY_TIMEOUT_S)
            try:
                if v.latest.flight_mode == "OFFBOARD" or self.offboard_wall[i]:
                    await vh.command(v.offboard.stop, timeout_s, f"vehicle {v.sysid}: offboard stop",
                                     attempts=attempts)
            except LinkError as exc:
                log.warning("vehicle %d: offboard stop failed: %s", v.sysid, exc)
            finally:
                if self.offboard_wall[i] and math.isnan(self.offboard_wall[i][1]):
                    self.offboard_wall[i][1] = time.monotonic()
            if v.latest.in_air or v.latest.armed:
                try:
                    await vh.command(v.action.land, timeout_s, f"vehicle {v.sysid}: land", attempts=attempts)
                except LinkError as exc:
                    log.warning("vehicle %d: land failed: %s", v.sysid, exc)

        # each vehicle under its own deadlines, all at once: one dead link does not delay the others
        await asyncio.gather(*(one(i) for i in mine), return_exceptions=True)
        mine = [i for i in mine if i not in self.taken_over]
        # a taken-over vehicle that PX4 lands on its own (a failsafe's Land or Descend) gets no command, but the
        # flight waits for it too, under the same deadline, so that its record ends with it on the ground
        landing = [i for i in sorted(self.taken_over) if self.links[i].latest.flight_mode in LANDING_MODES]

        def waiting() -> list[int]:
            return [i for i in mine + landing if not down(i) and not silent(i)]

        note = ""
        wait = self.wait_vehicle_s(lambda: not waiting(), self.m.safety.land_timeout_s,
                                   f"every vehicle landed and disarmed within [safety] land_timeout_s = "
                                   f"{self.m.safety.land_timeout_s:g} s")
        try:
            if self.stopper is not None:
                second = asyncio.ensure_future(self.stopper.second.wait())
                task = asyncio.ensure_future(wait)
                try:
                    await asyncio.wait({task, second}, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    second.cancel()
                    if not task.done():
                        task.cancel()
                        left = [self.links[i].sysid for i in waiting()]
                        note = (f"second interrupt: not waiting for vehicles {left} to touch down and disarm "
                                "(Land was sent; PX4 lands them on its own)")
                        log.warning("%s", note)
                if task.done() and not task.cancelled():
                    task.result()
            else:
                await wait
        except LinkError as exc:
            note = str(exc) + ": still up " + str([self.links[i].sysid for i in waiting()])
            log.error("%s", note)
        for i in mine:
            lt = self.links[i].latest
            if lt.flight_mode in MANUAL_MODES and i not in self.taken_over:
                self._take_over(i, lt.flight_mode)
        unconfirmed = [self.links[i].sysid for i in mine if silent(i) and not down(i)]
        if unconfirmed:
            note = (note + "; " if note else "") + f"vehicles {unconfirmed} fell silent: landing not confirmed"
        return not note and all(down(i) for i in mine if i not in self.taken_over), note

    # ------------------------------------------------------------------ the law
    def _take_over(self, i: int, mode: str) -> None:
        v = self.links[i]
        self.taken_over[i] = mode
        log.warning("vehicle %d (follower %d) left OFFBOARD for %s without our command: taken over by its pilot; "
                    "it gets no further command (policy for the others: %s)", v.sysid, i + 1, mode,
                    self.m.safety.takeover_policy)

    def freeze_garbage(self) -> None:
        """A full garbage collection of this process's millions of long-lived objects (numpy, MAVSDK,
        pandas...) stalls the event loop for 0.1-0.3 s (more on a loaded machine): in the law phase at
        speed 5 that is 0.5-1.5 s of vehicle time without a tick. So collect once while every vehicle is
        still on the ground, then keep those objects out of later collections until the flight ends."""
        gc.collect()
        gc.freeze()
        self._frozen = True

    async def law_phase(self, laws: dict[int, FollowerLaw]) -> None:
        """The law tasks, with the interpreter's GIL switch interval at LAW_SWITCH_INTERVAL_S: the threads beside
        the event loop (MAVSDK's callbacks, the recorder's parquet writer) otherwise hold the GIL for up to 5 ms
        at a time, more than a law period at speed 5 (4 ms of wall time); measured at speed 5 on a loaded 2-core
        machine, 1 ms halved the ticks skipped (186 -> 86 of 1000 per follower, three flights each)."""
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, LAW_SWITCH_INTERVAL_S))
        try:
            await self._law_tasks(laws)
        finally:
            sys.setswitchinterval(switch)

    async def _law_tasks(self, laws: dict[int, FollowerLaw]) -> None:
        try:
            # every vehicle heard from since offboard began, or its neighbours would take it for silent
            fresh_after = time.monotonic()
            await vh.wait_until(lambda: all(v.latest.wall_s > fresh_after for v in self.links),
                                self.wall(1.0), "fresh telemetry from every vehicle before the law starts")
            async with asyncio.TaskGroup() as tg:
                progress = tg.create_task(self.progress_task(), name="progress")
                try:
                    async with asyncio.TaskGroup() as laws_tg:
                        for i, law in laws.items():
                            laws_tg.create_task(self.law_task(i, law), name=f"law-{i + 1}")
                finally:
                    progress.cancel()
        except* EtasmcError as eg:
            raise _first_leaf(eg) from None

    def _geofence_breach(self, pos: np.ndarray) -> str | None:
        s = self.m.safety
        if s.geofence_radius_m > 0:
            a = np.asarray(self.m.sequence.leader_start, float)[:2]
            b = np.asarray(self.m.sequence.leader_end, float)[:2]
            ab = b - a
            t = float(np.clip(np.dot(pos[:2] - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
            d = float(np.linalg.norm(pos[:2] - (a + t * ab)))
            if d > s.geofence_radius_m:
                return (f"{d:.1f} m from the leader's path (accepted: [safety] geofence_radius_m = "
                        f"{s.geofence_radius_m:g})")
        if s.geofence_max_alt_m > 0 and pos[2] > s.geofence_max_alt_m:
            return f"{pos[2]:.1f} m high (accepted: [safety] geofence_max_alt_m = {s.geofence_max_alt_m:g})"
        if s.geofence_box:
            box = np.asarray(s.geofence_box, float)
            if np.any(pos < box[:, 0]) or np.any(pos > box[:, 1]):
                return f"outside [safety] geofence_box = {s.geofence_box}"
        return None

    # ------------------------------------------------------------------ the law's clock and positions
    def _sample_period_s(self) -> float:
        """The period of the samples follower i's law ticks on: ODOMETRY's, or with motion capture the
        mocap frames', taken as half the law's period (a mocap system streams at 100 Hz or more)."""
        if self.mocap is not None:
            return 0.5 / self.m.law.rate_hz
        return 1.0 / self.telemetry_rate_hz

    def _newest(self, i: int) -> tuple[float | None, float]:
        """The newest sample of the clock follower i's law ticks on: (stamp, arrival time.monotonic())."""
        if self.mocap is not None:
            t = self.mocap.time_s
            return (t if math.isfinite(t) else None), self.mocap.wall_s
        lt = self.links[i].latest
        return lt.pos_time_s, lt.wall_s

    def _clock_rate(self, i: int) -> float:
        """How fast follower i's clock runs (its s per wall s): the mocap clock at the speed factor by its
        making; a vehicle's as measured over its last samples, at most the speed factor (a simulator that
        cannot keep up runs slower; a burst after a stall must not make the estimate run ahead)."""
        if self.mocap is not None:
            return self.speed
        rate = self.links[i].latest.clock_track.rate
        return min(rate, self.speed) if math.isfinite(rate) and rate > 0 else self.speed

    async def _wait_tick(self, i: int, sched: TickSchedule, timeout_s: float) -> bool:
        """Until follower i's next tick is to be served: its own sample is in (False), or it did not come in
        time and the newest one is extrapolated (True). LinkError after `timeout_s` of wall time without either
        (the vehicle, or the mocap system, fell silent)."""
        event = self.mocap.new_frame if self.mocap is not None else self.links[i].latest.clock
        deadline = time.monotonic() + timeout_s
        while True:
            newest_s, newest_wall = self._newest(i)
            if newest_s is not None and sched.due(newest_s):
                return False
            now = time.monotonic()
            wake = sched.wake_wall_s(newest_s, newest_wall, self._clock_rate(i)) if newest_s is not None else None
            if wake is not None and now >= wake:
                return True
            if now >= deadline:
                raise LinkError(self._silence(i, timeout_s, sched.target_s()))
            try:
                async with asyncio.timeout(min(deadline, deadline if wake is None else wake) - now):
                    event.clear()
                    await event.wait()
            except TimeoutError:
                pass

    def _silence(self, i: int, timeout_s: float, t_s: float) -> str:
        if self.mocap is not None:
            m = self.mocap
            return (f"motion capture: no frame for {timeout_s:.3g} s (wall) while waiting for mocap time {t_s:.3f} s "
                    f"(last {m.time_s:.3f})" + (f": {m.error}" if m.error else ""))
        v = self.links[i]
        return (f"vehicle {v.sysid}: no telemetry for {timeout_s:.3g} s (wall) while waiting for vehicle time "
                f"{t_s:.3f} s (last {v.latest.time_s})")

    def _position_wall_s(self, j: int) -> float:
        """When follower j's position last arrived (time.monotonic())."""
        if self.mocap is not None:
            return self.mocap.bodies[self.bodies[j]].wall_s
        return self.links[j].latest.wall_s

    def positions(self) -> np.ndarray:
        """Every follower's latest position for the law, paper frame, (N, 3)."""
        return self.mocap.positions(self.bodies) if self.mocap is not None else self.paper_positions()

    def _body_age_s(self, j: int, t_s: float) -> float:
        """How old follower j's newest mocap position is at mocap time t_s (negative: newer)."""
        return t_s - self.mocap.bodies[self.bodies[j]].time_s

    def tick_positions(self, i: int, t_s: float, horizon_s: float, stale: dict[int, float]) -> np.ndarray:
        """Every follower's position for follower i's tick at t_s of its clock, paper frame, (N, 3): its own and
        its neighbours' newest samples moved to t_s by their measured velocities (at most `horizon_s`);
        a stale one's as it is (a neighbour in `stale`; with motion capture also its own body unseen as long:
        the mocap clock runs on without it). The others' (the law does not read them) as they are; NaN for a
        follower whose vehicle this flight has not (a decentralized follower's neighbours)."""
        own_stale = self.mocap is not None and \
            (time.monotonic() - self._position_wall_s(i)) * self.speed > self._stale_limit_s()
        moved = [j for j in (i, *self.neighbours[i])
                 if j in self.links and j not in stale and not (j == i and own_stale)]
        if self.mocap is not None:
            pos = self.mocap.positions(self.bodies)
            for j in moved:
                pos[j] = extrapolate(pos[j], ned_to_paper(self.links[j].latest.vel_ned_m_s),
                                     self._body_age_s(j, t_s), horizon_s)
            return pos
        ned = self._ned_positions()
        for j in moved:                       # in the vehicles' NED (offsets are translations): one conversion
            sample, t_j = self._sample_for(i, j, t_s)
            if sample is not None:
                ned[j] = extrapolate(sample.pos_ned_m + self.offsets_ned[j], sample.vel_ned_m_s, t_j - sample.time_s,
                                     horizon_s)
        return ned_to_paper(ned)

    def _sample_for(self, i: int, j: int, t_s: float) -> tuple[vh.Sample | None, float]:
        """Follower j's ODOMETRY sample for follower i's tick at t_s of i's clock: the newest stamped at or before
        that time (a tick served late reads its own time's sample, not the newest), and that time on j's clock
        (the two clocks differ by the difference of their leads)."""
        lj = self.links[j].latest
        t_j = t_s if j == i else t_s + lj.clock_track.lead_s - self.links[i].latest.clock_track.lead_s
        return lj.sample_at(t_j, 0.25 * self._sample_period_s()), t_j

    async def law_task(self, i: int, law: FollowerLaw) -> None:
        v = self.links[i]
        period = 1.0 / self.m.law.rate_hz
        sm = self.m.safety
        t0, _ = self._newest(i)
        # behind its samples, a tick reads its own time's sample from the ODOMETRY history; the mocap bodies keep
        # only their newest pose, moved back by the velocity within the extrapolation horizon
        catch_up_s = math.nan if self.mocap is not None else CATCH_UP_PERIODS * period
        sched = self.schedules[i] = TickSchedule(t0, period, self._sample_period_s(), catch_up_s)
        self.t0_vehicle[i] = t0
        silent_s = self.wall(sm.vehicle_timeout_s, slack_s=0.5)
        over_error_since = saturated_since = math.nan
        flying_rel = None          # the relative control of the last tick served on time (law.tick's input_rel)
        while True:
            late = await self._wait_tick(i, sched, silent_s)
            newest_s = self._newest(i)[0]
            tick_wall = time.monotonic()
            t_m = sched.next_k(newest_s) * period            # mission time: k periods
            if self.mocap is not None and not self.mocap.bodies[self.bodies[i]].seen_within(
                    sm.vehicle_timeout_s / self.speed, tick_wall):
                raise LinkError(f"motion capture: body {self.bodies[i]} (follower {i + 1}) unseen for more than "
                                f"{sm.vehicle_timeout_s:g} s at mission time {t_m:.2f} s")
            if t_m > self.leader.duration_s:
                return
            if v.latest.flight_mode != "OFFBOARD":
                self._take_over(i, v.latest.flight_mode)
                if sm.takeover_policy == "continue":
                    return
                cause = "its pilot, or a PX4 failsafe"
                if self.mocap is not None and self.mocap.bodies[self.bodies[i]].lost:
                    cause = (f"PX4's failsafe, most likely: its mocap body {self.bodies[i]} was lost, its external "
                             "vision stopped")
                raise SafetyStop(f"vehicle {v.sysid} (follower {i + 1}) left OFFBOARD for {v.latest.flight_mode} "
                                 f"without our command at mission time {t_m:.2f} s: taken over ({cause}); "
                                 "takeover_policy = 'hold': the others hold and land")
            # own telemetry freshness is checked by the tick's wait; neighbours by their last position
            stale = self._stale_neighbours(i)
            if stale and max(stale.values()) > sm.neighbour_timeout_s:
                log.warning("follower %d: neighbours %s silent for more than %.2f s: holding", i + 1,
                            sorted(j + 1 for j in stale), sm.neighbour_timeout_s)
                if self.m.sequence.takeoff == "offboard":
                    # indoors PX4's Hold needs a global position and is refused: hold in OFFBOARD instead
                    v.sender.send(0.0, 0.0, 0.0, self.yaw_deg[i])
                else:
                    await vh.command(v.action.hold, SAFETY_TIMEOUT_S, f"vehicle {v.sysid}: hold")
                self.held.add(i)
                return
            caught_before = sched.caught_up
            k, now_v, dt = sched.take(newest_s, extrapolated=late)
            # a tick served late with later ticks already due (the schedule counted it): its command reaches the
            # vehicle only after the catch-up, so its observer is driven by what the vehicle flies on meanwhile
            catching_up = sched.caught_up > caught_before
            x0, u0 = self.leader_state(t_m)
            pos, xt = self.relative_states(i, now_v, sched.horizon_s, stale, x0)
            own = None if self.mocap is not None else self._sample_for(i, i, now_v)[0]
            data_age_wall = tick_wall - (self._position_wall_s(i) if own is None else own.wall_s)
            breach = self._geofence_breach(pos[i])
            if breach:
                raise SafetyStop(f"geofence: follower {i + 1} (sysid {v.sysid}) at ({pos[i][0]:.1f}, {pos[i][1]:.1f}, "
                                 f"{pos[i][2]:.1f}) is {breach} at mission time {t_m:.2f} s")
            tick = law.tick(xt, dt, u0, sm.max_speed_m_s, flying_rel=flying_rel if catching_up else None)
            if not catching_up:
                flying_rel = tick.input_rel
            err = float(np.linalg.norm(xt[i]))
            over_error_since = (over_error_since if math.isfinite(over_error_since) else t_m) \
                if err > sm.max_error_m else math.nan
            saturated_since = (saturated_since if math.isfinite(saturated_since) else t_m) \
                if tick.saturated else math.nan
            if t_m - over_error_since >= sm.divergence_time_s:
                raise SafetyStop(f"divergence: follower {i + 1} (sysid {v.sysid}) has been more than "
                                 f"{sm.max_error_m:g} m from its slot for {sm.divergence_time_s:g} s (now {err:.2f} m "
                                 f"at mission time {t_m:.2f} s; [safety] max_error_m, divergence_time_s)")
            if t_m - saturated_since >= sm.max_saturation_s:
                raise SafetyStop(f"divergence: follower {i + 1} (sysid {v.sysid}) has been commanded at the speed "
                                 f"limit {sm.max_speed_m_s:g} m/s for {sm.max_saturation_s:g} s (mission time "
                                 f"{t_m:.2f} s; [safety] max_saturation_s)")
            cmd = tick.cmd
            cmd_ned = paper_to_ned(cmd)
            if tick.event:
                v.sender.send(*cmd_ned, self.yaw_deg[i])
                self.events[i] += 1
                self.rec.event({"algorithm": self.algorithm, "follower": i + 1, "sysid": v.sysid, "t_s": t_m,
                                "vehicle_time_s": now_v, "cmd_x_m_s": cmd[0], "cmd_y_m_s": cmd[1],
                                "cmd_z_m_s": cmd[2], "cmd_north_m_s": cmd_ned[0], "cmd_east_m_s": cmd_ned[1],
                                "cmd_down_m_s": cmd_ned[2]})
            latency_wall = time.monotonic() - tick_wall + data_age_wall
            vel = ned_to_paper(v.latest.vel_ned_m_s if own is None else own.vel_ned_m_s)
            row = _row(self.algorithm, i + 1, v.sysid, t_m, now_v, pos[i], vel, x0, u0, xt[i], tick, cmd, stale,
                       latency_wall, self.m.positions.source)
            row.update(self.after_tick(i, t_m, xt[i]))
            self.rec.tick(row)

    # the law's inputs and what follows a tick: read from every vehicle here, from the middleware by a
    # decentralized follower (onboard.py)
    def leader_state(self, t_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The virtual leader's position and velocity at mission time t_m."""
        return self.leader.state(t_m)

    def relative_states(self, i: int, t_s: float, horizon_s: float, stale: dict[int, float],
                        x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Follower i's tick at t_s of its clock: every follower's position (`tick_positions`) and relative state
        xt = x - x0 + delta, paper frame, (N, 3) each."""
        pos = self.tick_positions(i, t_s, horizon_s, stale)
        return pos, pos - x0 + self.delta

    def after_tick(self, i: int, t_m: float, xt_i: np.ndarray) -> dict:
        """Called after each of follower i's ticks; the record's extra columns."""
        return {}

    def _stale_limit_s(self) -> float:
        """A position older than this (vehicle s) is stale: two sample periods plus 0.2 s of wall time for the
        link's jitter."""
        return 2.0 * self._sample_period_s() + 0.2 * self.speed

    def _stale_neighbours(self, i: int) -> dict[int, float]:
        """Neighbours of i whose last position is stale (`_stale_limit_s`), with the age (vehicle s)."""
        now = time.monotonic()
        limit = self._stale_limit_s()
        out = {}
        for j in self.neighbours[i]:
            age = (now - self._position_wall_s(j)) * self.speed
            if age > limit:
                out[j] = age
        return out

    async def progress_task(self) -> None:
        """The law phase's progress on stderr: a tqdm bar on a terminal; otherwise (a pipe, a CI log) one plain
        line per tenth of the mission, and never a carriage return."""
        if not self.progress:
            return
        total = self.leader.duration_s
        tty = sys.stderr.isatty()
        bar = None
        if tty:
            from tqdm import tqdm

            bar = tqdm(total=round(total, 1), desc=f"{self.algorithm:>8}", unit="s", file=sys.stderr, leave=True,
                       bar_format="{desc} {bar} {n:.1f}/{total:.1f} s {postfix}", dynamic_ncols=True)
        next_line = 0.0
        try:
            while True:
                await asyncio.sleep(0.5)
                first = self.links.followers[0]
                v = self.links[first]
                if v.latest.time_s is None:
                    continue
                t_m = min(total, max(0.0, v.latest.time_s - self.t0_vehicle[first]))
                status = f"{self.leader.phase(t_m)} events {sum(self.events.values())}"
                if bar is not None:
                    bar.n = round(t_m, 1)
                    bar.set_postfix_str(status, refresh=False)
                    bar.refresh()
                elif t_m >= next_line:
                    sys.stderr.write(f"{self.algorithm}: {t_m:5.1f}/{total:.1f} s {status}\n")
                    sys.stderr.flush()
                    next_line = t_m + total / 10.0
        finally:
            if bar is not None:
                bar.close()

    # ------------------------------------------------------------------ the whole flight
    async def _sequence(self, laws: dict[int, FollowerLaw], dry_run: bool) -> str:
        self.phase = "preflight"
        await self.preflight()
        indoor = self.m.sequence.takeoff == "offboard"
        if indoor:
            # OFFBOARD on the ground first: PX4 judges arming in the current mode, and its boot mode (Hold)
            # needs a global position that an indoor vehicle has not got
            self.phase = "offboard"
            await self.start_offboard()
            with contextlib.suppress(LinkError):    # PX4's health follows the mode within a report or two
                await vh.wait_until(lambda: all(v.latest.health_ok for v in self.links), self.wall(3.0),
                                    "every vehicle armable in OFFBOARD")
        self.phase = "gate"
        await self.gate()
        if dry_run:
            return ("dry run: connected, every check passed, nothing armed"
                    + (" (the vehicles were switched to OFFBOARD on the ground for it)" if indoor else ""))
        self.freeze_garbage()
        if indoor:
            await self.take_off_offboard()
        else:
            self.phase = "takeoff"
            await self.take_off()
            self.phase = "offboard"
            await self.start_offboard()
        self.phase = "law"
        await self.law_phase(laws)
        if self.m.sequence.landing == "offboard" and not self.taken_over and not self.held:
            self.phase = "landing"
            await self.land_offboard()
        return "completed"

    async def fly(self, *, dry_run: bool = False, run: FlightRun | None = None) -> FlightOutcome:
        """The whole sequence; lands every vehicle it armed before returning, whatever ended it."""
        outcome = FlightOutcome(self.algorithm, False, "not started",
                                sysids={i + 1: v.sysid for i, v in self.links.items()})
        if run is not None:
            run.outcome = outcome
        t_wall = time.monotonic()
        law = registry.law(self.algorithm)
        laws = {i: FollowerLaw(law, self.m.params(self.algorithm), self.m.graph.graph, i) for i in self.links.followers}
        stopper = self.stopper
        try:
            async with asyncio.TaskGroup() as tg:
                pumps = [tg.create_task(vh.pump(v, w), name=f"pump-{v.sysid}-{w}")
                         for v in self.links for w in vh.PUMPS]
                pumps += [tg.create_task(v.sender.run(), name=f"setpoints-{v.sysid}") for v in self.links]
                mc = self.m.positions.mocap
                if self.mocap is not None and mc.forward != "none":
                    pumps += [tg.create_task(mocap.forward(self.mocap, self.bodies[i], v.mocap, mc.forward,
                                                           mc.forward_rate_hz, mc.lost_timeout_s / self.speed),
                                             name=f"mocap-{v.sysid}") for i, v in self.links.items()]
                cancelled = False
                try:
                    seq = self._sequence(laws, dry_run)
                    reason = await (stopper.run(seq, lambda: self.phase) if stopper else seq)
                    outcome.completed, outcome.reason = True, reason
                except StopRequested as exc:
                    outcome.interrupted, outcome.reason = exc.signame, str(exc)
                except pf.PreflightRefused as exc:
                    outcome.refused, outcome.reason = True, str(exc)
                except EtasmcError as exc:
                    outcome.reason = str(exc)
                except asyncio.CancelledError:
                    outcome.reason = f"cancelled during {self.phase}"
                    cancelled = True
                    raise
                finally:
                    outcome.phase = self.phase      # before the landing: where the flight ended
                    outcome.preflight_table = pf.format_table(self.checks) if self.checks else ""
                    if self.armed_any:
                        t_land = time.monotonic()
                        landing = asyncio.ensure_future(self.land_everyone())
                        try:
                            _, note = await asyncio.shield(landing)
                        except asyncio.CancelledError:      # cancelled from outside: still land first
                            await landing
                            raise
                        outcome.time_to_land_s = time.monotonic() - t_land
                        if note:
                            outcome.completed = False
                            outcome.reason += f"; landing: {note}"
                        # the vehicles are down: their logs, while telemetry (and mocap forwarding) still run
                        if not cancelled:
                            outcome.logs = await _download_logs(self, outcome, stopper, self.logs,
                                                                self.logs_timeout_s)
                    for p in pumps:
                        p.cancel()
            if self.held and outcome.completed:
                outcome.completed = False
                outcome.reason = (f"followers {sorted(i + 1 for i in self.held)} held (a neighbour fell silent for "
                                  f"more than {self.m.safety.neighbour_timeout_s:g} s); every vehicle landed")
            if self.taken_over:
                outcome.completed = False
                outcome.reason += "; taken over: " + ", ".join(
                    f"follower {i + 1} (sysid {self.links[i].sysid}, {mode})" for i, mode in self.taken_over.items())
            if stopper is not None and stopper.first.is_set() and not outcome.interrupted:
                outcome.interrupted = stopper.signame   # a signal during the landing of a finished flight
        finally:
            if self._frozen:
                gc.unfreeze()
                self._frozen = False
            outcome.wall_s = time.monotonic() - t_wall
            outcome.events = {i + 1: n for i, n in self.events.items()}
            outcome.telemetry_rate_hz = self.telemetry_rate_hz
            outcome.ticks = {i + 1: s.counts() for i, s in sorted(self.schedules.items())}
            outcome.setpoint_messages = self.setpoint_messages()
            outcome.taken_over = sorted(i + 1 for i in self.taken_over)
            outcome.landed = {i + 1: not v.latest.armed and not v.latest.in_air for i, v in self.links.items()}
            outcome.final = {i + 1: {"sysid": v.sysid, "armed": v.latest.armed, "in_air": v.latest.in_air,
                                     "mode": v.latest.flight_mode} for i, v in self.links.items()}
            self.rec.flush()
        return outcome

    def setpoint_messages(self) -> dict[int, int]:
        """Setpoint messages sent: one per set_velocity_ned call plus MAVSDK's 20 Hz (wall) repetition
        while offboard was active. An estimate from the client side; the simulator counts what arrived."""
        out = {}
        for i, v in self.links.items():
            span = self.offboard_wall.get(i) or []
            dur = (span[1] if len(span) == 2 and not math.isnan(span[1]) else time.monotonic()) - span[0] if span else 0
            out[i + 1] = int(v.setpoint_calls + MAVSDK_SETPOINT_RATE_HZ * max(dur, 0.0))
        return out


def _row(alg, f, sysid, t_m, now_v, pos, vel, x0, u0, xt, tick, cmd, stale, latency_wall, source) -> dict:
    """One row of records.parquet: the columns, units and frames of runlog.dictionary (docs/records.md)."""
    # vehicle_time_s: the clock the law ticked on (the vehicle's, or the mocap system's: position_source)
    r = {"algorithm": alg, "follower": f, "sysid": int(sysid), "t_s": float(t_m), "vehicle_time_s": float(now_v),
         "position_source": source}
    for stem, unit, vec in (("pos", "m", pos), ("vel", "m_s", vel), ("leader_pos", "m", x0),
                            ("leader_vel", "m_s", u0), ("xt", "m", xt), ("S", "m", tick.S), ("dh", "m_s", tick.dh),
                            ("q", "m_s", tick.q), ("ideal", "m_s", tick.ideal), ("applied", "m_s", tick.applied),
                            ("cmd", "m_s", cmd)):
        for axis, val in zip("xyz", vec):
            r[f"{stem}_{axis}_{unit}"] = float(val)
    for name, val in zip(K_COLUMNS, tick.K):
        r[name] = float(val)
    r["rho_m_s"] = tick.rho
    r["event"] = tick.event
    r["e_norm_m_s"] = tick.e_norm
    r["threshold_m_s"] = float(tick.threshold)
    r["saturated"] = tick.saturated
    r["stale_neighbours"] = len(stale)
    r["ground_latency_wall_s"] = float(latency_wall)   # position arrival -> setpoint handed to MAVSDK
    return r


async def _download_logs(flight: Flight, outcome: FlightOutcome, stopper: Stopper | None, wanted: bool,
                         timeout_s: float) -> dict[int, dict]:
    """Every vehicle's ULog after the landing, or the reason why not; never raises (bar cancellation)."""
    def none(reason: str) -> dict[int, dict]:
        return {i + 1: {"sysid": v.sysid, "path": None, "reason": reason} for i, v in flight.links.items()}

    if not wanted:
        return none("not downloaded: --no-logs")
    if stopper is not None and stopper.first.is_set():
        return none(f"not downloaded: interrupted by {stopper.signame}")
    landed = {i + 1: not v.latest.armed and not v.latest.in_air for i, v in flight.links.items()}
    coro = ulogs.download_all(dict(flight.links.items()), flight.rec.out, flight.algorithm, timeout_s, landed)
    try:
        return await (stopper.run(coro, "log download") if stopper is not None else coro)
    except StopRequested as exc:
        return none(f"not downloaded: interrupted by {exc.signame} during the download")


@dataclass
class FlightRun:
    """What a flight has produced so far: its outcome, kept up to date while it flies, so that whoever ran
    it reads a complete outcome whatever ended it (even a cancellation from outside, as when the
    simulator died)."""

    outcome: FlightOutcome


async def fly_mission(mission: Mission, algorithm: str, urls: list[str], recorder: FlightRecorder, *,
                      speed: float = 1.0, sysids: list[int] | None = None, dry_run: bool = False,
                      progress: bool = True, interrupts: Interrupts | None = None, stopper: Stopper | None = None,
                      run: FlightRun | None = None, logs: bool = True, logs_timeout_s: float = 60.0,
                      tlog: bool = True, followers: list[int] | None = None, flight_type: type[Flight] | None = None,
                      flight_options: dict | None = None) -> FlightOutcome:
    """Connect to the vehicles at `urls`, fly `algorithm` once (follower i = the i-th of `sysids`),
    record into `recorder`. Always returns an outcome for the project's own errors; `run.outcome` is the
    same outcome, up to date, if the flight is cancelled from outside. Stop requests come from `stopper`
    (or one made here from `interrupts`). With `[positions] source = "mocap"` the mocap system of
    `positions.mocap` is connected to first (nothing is armed when it does not answer).

    With `tlog`, everything MAVSDK receives is written to `ground-ALG.tlog` in the run folder (`capture.py`).
    With `logs`, once the flight has ended and the vehicles are down, each vehicle's latest ULog is downloaded
    to `logs/ALG-sysidN.ulg` (`logs.py`, each under `logs_timeout_s`); `outcome.logs` says what became of each.

    `followers` (0-based, default all) are the followers these vehicles fly, `urls` and `sysids` theirs in that
    order: one for a decentralized follower's on-board computer, which flies a `flight_type` (onboard.py,
    given `flight_options`)."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    followers = list(range(mission.n_followers) if followers is None else followers)
    n = len(followers)
    sysids = list(sysids or (f + 1 for f in followers))
    if len(sysids) != n:
        raise ConfigError(f"{len(sysids)} system ids given for {n} followers")
    own_stopper = stopper is None
    stopper = stopper or Stopper(interrupts)
    base = FlightOutcome(algorithm, False, "", sysids={f + 1: s for f, s in zip(followers, sysids)}, phase="connect")
    run = run or FlightRun(base)
    run.outcome = base
    try:
        vh.route_mavsdk_logs()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with contextlib.AsyncExitStack() as links:
            capture = None
            if tlog:     # closed last (entered first): after the MAVSDK instances stop forwarding
                name = f"ground-{algorithm}" if n == mission.n_followers else \
                    f"onboard-{algorithm}-" + "-".join(f"f{f + 1}" for f in followers)
                capture = links.enter_context(TlogCapture(recorder.out / f"{name}.tlog"))
                # run.outcome is the outcome returned, whichever way this ends
                links.callback(lambda: setattr(run.outcome, "tlog", {"path": capture.path.name,
                                                                     "packets": capture.writer.packets}))
            mavsdks = [await links.enter_async_context(Mavsdk(cfg)) for _ in urls]   # one per link: vh.connect
            try:
                found = await stopper.run(vh.connect(mavsdks, urls, sysids, mission.safety.connect_timeout_s,
                                                     forward_to=capture.url if capture else None), "connect")
                # give every other vehicle on these links one heartbeat period (1 s) to show itself
                await stopper.run(asyncio.sleep(1.2), "connect")
                extra = sorted(set(await vh.count_systems(mavsdks)) - set(sysids))
            except StopRequested as exc:
                base.interrupted, base.reason = exc.signame, str(exc)
                return base
            except LinkError as exc:
                base.reason = str(exc)
                return base
            if extra:
                base.refused = True
                base.reason = (f"{n} followers are flown here (system ids {sysids}) but vehicles {extra} also "
                               "answer: refusing to fly with a follower count that does not match the vehicles")
                return base
            async with contextlib.AsyncExitStack() as stack:
                mocap_source = None
                if mission.positions.source == "mocap":
                    mc = mission.positions.mocap
                    try:
                        mocap_source = await stack.enter_async_context(MocapSource(
                            mc.type, mc.client_config(), [mc.body(i, s) for i, s in enumerate(sysids)], mc.frame,
                            speed=speed, connect_timeout_s=mc.connect_timeout_s))
                    except LinkError as exc:           # the mocap system did not answer: nothing armed
                        base.reason, base.phase = str(exc), "motion capture"
                        return base
                flight = (flight_type or Flight)(mission, algorithm, {f: found[s] for f, s in zip(followers, sysids)},
                                                 recorder, speed=speed, progress=progress, stopper=stopper, urls=urls,
                                                 mocap=mocap_source, **(flight_options or {}))
                flight.logs, flight.logs_timeout_s = logs, logs_timeout_s
                return await flight.fly(dry_run=dry_run, run=run)
    finally:
        if own_stopper:
            stopper.close()
