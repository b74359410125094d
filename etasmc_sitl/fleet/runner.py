"""Fly a mission: connect, take off, form up under the event-triggered law, follow the leader, land.

Lifetimes: one TaskGroup for the flight (telemetry pumps of every vehicle, one law task per follower);
the sequence itself runs in the parent task. Safety actions (stop offboard, land) run in `finally`
under their own short deadlines, whatever ended the flight: normal end, Ctrl-C (CancelledError), an
exception, or a vehicle that dropped out. Run records are written while flying.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet import vehicles as vh
from etasmc_sitl.fleet.law import FollowerLaw
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.frames import ned_to_paper, paper_to_ned
from etasmc_sitl.runlog.flight import FlightRecorder

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6_378_137.0
SAFETY_TIMEOUT_S = 5.0
MAVSDK_SETPOINT_RATE_HZ = 20.0   # MAVSDK repeats the last offboard setpoint at this wall rate


@dataclass
class FlightOutcome:
    algorithm: str
    completed: bool
    reason: str
    events: dict[int, int] = field(default_factory=dict)
    setpoint_messages: dict[int, int] = field(default_factory=dict)
    landed: dict[int, bool] = field(default_factory=dict)
    wall_s: float = 0.0


class FollowerLost(LinkError):
    pass


def geo_offset_ned(home: tuple[float, float, float], ref: tuple[float, float, float]) -> np.ndarray:
    """NED of `home` (lat, lon, alt) relative to `ref`, flat-earth (metres apart)."""
    n = math.radians(home[0] - ref[0]) * EARTH_RADIUS_M
    e = math.radians(home[1] - ref[1]) * EARTH_RADIUS_M * math.cos(math.radians(ref[0]))
    return np.array((n, e, ref[2] - home[2]))


class Flight:
    """One algorithm flown once on connected vehicles."""

    def __init__(self, mission: Mission, algorithm: str, links: dict[int, vh.VehicleLink], recorder: FlightRecorder,
                 *, speed: float = 1.0, progress: bool = True) -> None:
        self.m = mission
        self.algorithm = algorithm
        self.links = [links[s] for s in sorted(links)]       # follower i <-> i-th smallest sysid
        self.rec = recorder
        self.speed = speed
        self.progress = progress
        self.leader = VirtualLeader(mission.sequence)
        self.delta = np.asarray(mission.formation.delta, float)
        self.offsets_ned = np.zeros((len(self.links), 3))
        self.events = {i: 0 for i in range(len(self.links))}
        self.offboard_wall: dict[int, list[float]] = {i: [] for i in range(len(self.links))}  # [start, stop]
        self.held: set[int] = set()
        self.t0_vehicle: list[float] = [0.0] * len(self.links)
        self.neighbours = [[int(j) for j in np.flatnonzero(row)] for row in mission.graph.graph.adjacency]

    # ------------------------------------------------------------------ frames
    def wall(self, vehicle_s: float, slack_s: float = 5.0) -> float:
        """A vehicle-time deadline as wall seconds (plus slack for start-up and the link)."""
        return vehicle_s / self.speed + slack_s

    def paper_positions(self) -> np.ndarray:
        """Every vehicle's latest position in the common paper frame, (N, 3)."""
        return ned_to_paper(np.array([v.latest.pos_ned_m for v in self.links]) + self.offsets_ned)

    def compute_offsets(self) -> None:
        if self.m.frame.mode == "shared_local":
            return
        ref = (self.m.frame.reference_lat_deg, self.m.frame.reference_lon_deg, self.m.frame.reference_alt_m)
        for i, v in enumerate(self.links):
            home = v.latest.home_lat_lon_alt
            if home is None:
                raise LinkError(f"vehicle {v.sysid}: no home position, cannot place its local frame "
                                f"(frame.mode = 'home_offsets'); use 'shared_local' for motion capture")
            self.offsets_ned[i] = geo_offset_ned(home, ref) - np.asarray(v.latest.home_local_ned_m)

    # ------------------------------------------------------------------ sequence
    async def preflight(self) -> None:
        for v in self.links:
            await vh.set_rates(v)
        await vh.wait_until(lambda: all(v.latest.health_ok and v.latest.pos_ned_m is not None
                                        and v.latest.time_s is not None and v.latest.home_lat_lon_alt is not None
                                        for v in self.links),
                            self.m.safety.connect_timeout_s,
                            "every vehicle healthy (armable, local and home position ok): "
                            + "; ".join(f"{v.sysid}: {v.latest.health_detail}" for v in self.links))
        self.compute_offsets()

    async def take_off(self) -> None:
        alt = self.m.sequence.takeoff_alt_m
        for v in self.links:
            await vh.command(lambda: v.action.set_takeoff_altitude(alt), 5.0, f"vehicle {v.sysid}: set takeoff altitude")
        for v in self.links:
            await vh.command(v.action.arm, 10.0, f"vehicle {v.sysid}: arm")
        for v in self.links:
            await vh.command(v.action.takeoff, 10.0, f"vehicle {v.sysid}: takeoff")
        target = [v.latest.pos_ned_m[2] - 0.9 * alt for v in self.links]
        await vh.wait_until(lambda: all(v.latest.in_air and v.latest.pos_ned_m[2] <= t for v, t in zip(self.links, target)),
                            self.wall(self.m.safety.takeoff_timeout_s),
                            f"every vehicle in the air at {0.9 * alt:.2f} m or more")

    async def start_offboard(self) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        for i, v in enumerate(self.links):
            await vh.bounded(v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)), 5.0,
                             f"vehicle {v.sysid}: first setpoint")
            v.setpoint_calls += 1
            await vh.command(v.offboard.start, 10.0, f"vehicle {v.sysid}: offboard start")
            self.offboard_wall[i] = [time.monotonic(), math.nan]

    async def stop_offboard_and_land(self, *, best_effort: bool) -> None:
        async def one(i: int, v: vh.VehicleLink) -> None:
            try:
                if v.latest.flight_mode == "OFFBOARD" or i not in self.held:
                    await vh.command(v.offboard.stop, SAFETY_TIMEOUT_S, f"vehicle {v.sysid}: offboard stop",
                                     attempts=2 if best_effort else 3)
            except Exception as exc:
                log.warning("vehicle %d: offboard stop failed: %s", v.sysid, exc)
            finally:
                if self.offboard_wall[i] and math.isnan(self.offboard_wall[i][1]):
                    self.offboard_wall[i][1] = time.monotonic()
            try:
                if v.latest.in_air or v.latest.armed:
                    await vh.command(v.action.land, SAFETY_TIMEOUT_S, f"vehicle {v.sysid}: land",
                                     attempts=2 if best_effort else 3)
            except Exception as exc:
                if not best_effort:
                    raise
                log.warning("vehicle %d: land failed: %s", v.sysid, exc)

        # each vehicle under its own deadline, all at once, so one dead link does not delay the others
        results = await asyncio.gather(*(one(i, v) for i, v in enumerate(self.links)), return_exceptions=True)
        errors = [r for r in results if isinstance(r, BaseException)]
        if errors and not best_effort:
            raise errors[0]

    async def wait_landed(self) -> None:
        await vh.wait_until(lambda: all(not v.latest.armed for v in self.links),
                            self.wall(self.m.safety.land_timeout_s), "every vehicle landed and disarmed")

    # ------------------------------------------------------------------ the law
    async def law_task(self, i: int, law: FollowerLaw) -> None:
        v = self.links[i]
        period = 1.0 / self.m.law.rate_hz
        t0 = v.latest.pos_time_s
        self.t0_vehicle[i] = t0
        k = 0
        last_t = t0
        sm = self.m.safety
        while True:
            # the next tick, and strictly newer telemetry than the last one (no tick twice on one sample)
            t_target = max(t0 + k * period, last_t + 0.5 * period) if k else t0
            await vh.wait_vehicle_time(v, t_target, self.wall(sm.vehicle_timeout_s, slack_s=0.5))
            now_v = v.latest.pos_time_s
            tick_wall = time.monotonic()
            data_age_wall = tick_wall - v.latest.wall_s
            t_m = now_v - t0
            if t_m > self.leader.duration_s:
                return
            if v.latest.flight_mode != "OFFBOARD":
                raise LinkError(f"vehicle {v.sysid} (follower {i + 1}) left OFFBOARD for {v.latest.flight_mode} at "
                                f"mission time {t_m:.2f} s: a failsafe took it (setpoints lost for COM_OF_LOSS_T?)")
            # own telemetry freshness is checked by the clock wait; neighbours by their last position
            stale = self._stale_neighbours(i)
            if stale and max(stale.values()) > sm.neighbour_timeout_s:
                log.warning("follower %d: neighbours %s silent for more than %.2f s: holding", i + 1,
                            sorted(j + 1 for j in stale), sm.neighbour_timeout_s)
                await vh.command(v.action.hold, SAFETY_TIMEOUT_S, f"vehicle {v.sysid}: hold")
                self.held.add(i)
                return
            x0, u0 = self.leader.state(t_m)
            pos = self.paper_positions()
            xt = pos - x0 + self.delta
            dt = max(now_v - last_t, 1e-6) if k else period
            tick = law.tick(xt, dt, u0, sm.max_speed_m_s)
            last_t = now_v
            cmd = tick.cmd
            cmd_ned = paper_to_ned(cmd)
            if tick.event:
                await vh.send_velocity_ned(v, *cmd_ned)
                self.events[i] += 1
                self.rec.event({"algorithm": self.algorithm, "follower": i + 1, "t_s": t_m, "vehicle_time_s": now_v,
                                "cmd_vx": cmd[0], "cmd_vy": cmd[1], "cmd_vz": cmd[2], "cmd_north_m_s": cmd_ned[0],
                                "cmd_east_m_s": cmd_ned[1], "cmd_down_m_s": cmd_ned[2]})
            latency_wall = time.monotonic() - tick_wall + data_age_wall
            vel = ned_to_paper(v.latest.vel_ned_m_s)
            self.rec.tick(_row(self.algorithm, i + 1, t_m, now_v, pos[i], vel, x0, u0, xt[i], tick, cmd, stale,
                               latency_wall))
            k = max(k + 1, int(math.floor((now_v - t0) / period)) + 1)   # skip ticks missed under load

    def _stale_neighbours(self, i: int) -> dict[int, float]:
        """Neighbours of i whose last position is older than two telemetry periods, with the age (vehicle s)."""
        now = time.monotonic()
        limit = 2.0 / vh.TELEMETRY_RATE_HZ + 0.2 * self.speed
        out = {}
        for j in self.neighbours[i]:
            age = (now - self.links[j].latest.wall_s) * self.speed
            if age > limit:
                out[j] = age
        return out

    async def progress_task(self) -> None:
        if not self.progress:
            return
        total = self.leader.duration_s
        while True:
            await asyncio.sleep(0.5)
            v = self.links[0]
            if v.latest.time_s is None:
                continue
            t_m = max(0.0, v.latest.time_s - self.t0_vehicle[0])
            frac = min(1.0, t_m / total)
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.algorithm:>8} [{bar:<30}] {t_m:5.1f}/{total:.1f} s  "
                             f"{self.leader.phase(t_m):8s} events {sum(self.events.values()):4d}")
            sys.stderr.flush()

    async def fly(self) -> FlightOutcome:
        """The whole sequence; always tries to land every vehicle before returning or raising."""
        outcome = FlightOutcome(self.algorithm, False, "not started")
        t_wall = time.monotonic()
        laws = [FollowerLaw(self.algorithm, self.m.params(self.algorithm), self.m.graph.graph, i)
                for i in range(len(self.links))]
        landed = False
        try:
            async with asyncio.TaskGroup() as tg:
                pumps = [tg.create_task(vh.pump(v, w), name=f"pump-{v.sysid}-{w}")
                         for v in self.links for w in vh.PUMPS]
                try:
                    await self.preflight()
                    await self.take_off()
                    await self.start_offboard()
                    # a full garbage collection of this process's millions of long-lived objects (numpy,
                    # MAVSDK, pandas...) stalls the loop for ~0.1 s, which a simulator at speed 10 turns
                    # into a 1 s hole in the control: collect now, then keep them out of later collections
                    gc.collect()
                    gc.freeze()
                    # the collection stalled the telemetry pumps: let every vehicle be heard again before
                    # the first tick, or its neighbours would take it for silent
                    fresh_after = time.monotonic()
                    await vh.wait_until(lambda: all(v.latest.wall_s > fresh_after for v in self.links),
                                        self.wall(1.0), "fresh telemetry from every vehicle before the law starts")
                    progress = tg.create_task(self.progress_task(), name="progress")
                    try:
                        async with asyncio.TaskGroup() as laws_tg:
                            for i, law in enumerate(laws):
                                laws_tg.create_task(self.law_task(i, law), name=f"law-{i + 1}")
                    finally:
                        gc.unfreeze()
                        progress.cancel()
                        if self.progress:
                            sys.stderr.write("\n")
                    await self.stop_offboard_and_land(best_effort=False)
                    await self.wait_landed()
                    landed = True
                    if self.held:
                        held = sorted(i + 1 for i in self.held)
                        outcome.completed = False
                        outcome.reason = (f"followers {held} held (a neighbour fell silent for more than "
                                          f"{self.m.safety.neighbour_timeout_s:g} s); every vehicle landed")
                    else:
                        outcome.completed, outcome.reason = True, "completed"
                finally:
                    if not landed:
                        await self._safety_landing()
                    for p in pumps:
                        p.cancel()
        except* LinkError as eg:
            outcome.reason = "; ".join(str(e) for e in eg.exceptions)
            raise
        finally:
            outcome.wall_s = time.monotonic() - t_wall
            outcome.events = {i + 1: n for i, n in self.events.items()}
            outcome.setpoint_messages = self.setpoint_messages()
            outcome.landed = {i + 1: not v.latest.armed for i, v in enumerate(self.links)}
            self.rec.flush()
        return outcome

    async def _safety_landing(self) -> None:
        log.warning("%s flight did not complete: stopping offboard and landing every vehicle", self.algorithm)
        try:
            await asyncio.shield(self.stop_offboard_and_land(best_effort=True))
        except BaseException as exc:  # noqa: BLE001 - already unwinding; report, keep the original error
            log.error("safety landing: %s", exc)

    def setpoint_messages(self) -> dict[int, int]:
        """Setpoint messages sent: one per set_velocity_ned call plus MAVSDK's 20 Hz (wall) repetition
        while offboard was active. An estimate from the client side; the simulator counts what arrived."""
        out = {}
        for i, v in enumerate(self.links):
            span = self.offboard_wall.get(i) or []
            dur = (span[1] if len(span) == 2 and not math.isnan(span[1]) else time.monotonic()) - span[0] if span else 0
            out[i + 1] = int(v.setpoint_calls + MAVSDK_SETPOINT_RATE_HZ * max(dur, 0.0))
        return out


def _row(alg, f, t_m, now_v, pos, vel, x0, u0, xt, tick, cmd, stale, latency_wall) -> dict:
    r = {"algorithm": alg, "follower": f, "t_s": float(t_m), "vehicle_time_s": float(now_v)}
    for name, vec in (("", pos), ("v", vel), ("leader_", x0), ("leader_v", u0), ("xt_", xt), ("S_", tick.S),
                      ("K", tick.K), ("dh_", tick.dh), ("q_", tick.q), ("ideal_", tick.ideal),
                      ("applied_", tick.applied), ("cmd_", cmd)):
        keys = ("0", "1", "2") if name == "K" else ("x", "y", "z")
        for kk, val in zip(keys, vec):
            r[f"{name}{kk}"] = float(val)
    r["rho"] = tick.rho
    r["event"] = tick.event
    r["e_norm"] = tick.e_norm
    r["stale_neighbours"] = len(stale)
    r["ground_latency_wall_s"] = float(latency_wall)   # position arrival -> setpoint handed to MAVSDK
    return r


async def fly_mission(mission: Mission, algorithm: str, urls: list[str], recorder: FlightRecorder, *,
                      speed: float = 1.0, sysids: list[int] | None = None, dry_run: bool = False,
                      progress: bool = True) -> FlightOutcome:
    """Connect to the vehicles at `urls`, fly `algorithm` once, record into `recorder`."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    n = mission.n_followers
    sysids = sysids or list(range(1, n + 1))
    if len(sysids) != n:
        raise ConfigError(f"{len(sysids)} system ids given for {n} followers")
    vh.route_mavsdk_logs()
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        links = await vh.connect(mavsdk, urls, sysids, mission.safety.connect_timeout_s)
        # give every other vehicle on these links one heartbeat period (1 s) to show itself
        await asyncio.sleep(1.2)
        extra = sorted(set(await vh.count_systems(mavsdk)) - set(sysids))
        if extra:
            raise ConfigError(f"the mission has {n} followers (system ids {sysids}) but vehicles {extra} also "
                              "answer: refusing to fly with a follower count that does not match the vehicles")
        flight = Flight(mission, algorithm, links, recorder, speed=speed, progress=progress)
        if dry_run:
            async with asyncio.TaskGroup() as tg:
                pumps = [tg.create_task(vh.pump(v, w)) for v in flight.links for w in vh.PUMPS]
                try:
                    await flight.preflight()
                finally:
                    for p in pumps:
                        p.cancel()
            return FlightOutcome(algorithm, True, "dry run: connected and healthy, nothing armed")
        return await flight.fly()
