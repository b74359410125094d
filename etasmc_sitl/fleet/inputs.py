"""What a follower's tick needs: its own state, its neighbours' and the leader's (`LawInputs`), from where they are.

`LawInputs` is the seam between the tick loop (`ticker.py`) and where the states come from:
  - `CentralInputs` (the ground station, and a decentralized follower for its own vehicle): every follower's
    position from its vehicle's ODOMETRY (or the motion-capture system's bodies), moved to the tick's time
    by its velocity, neighbours' samples put on the follower's clock by their clocks' leads; the leader from
    the mission's path;
  - `onboard.MeshInputs` (a decentralized follower): its own position as above, its neighbours' relative
    states as they broadcast them and the leader as the ground station publishes it, over the middleware.
Both are read on the ground station's clock (`timebase.now()`); nothing here awaits.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from etasmc_sitl import geodesy
from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.fleet.clock import extrapolate
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.link.mocap import MocapSource
from etasmc_sitl.fleet.link.telemetry import Sample
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.safety import OK, Judgement, link_loss
from etasmc_sitl.fleet.timebase import now
from etasmc_sitl.frames import ned_to_paper, paper_to_ned

# a mocap pose taken at the tick's own time (in lockstep, to the clocks' float rounding) is used as it is: moving it
# by 1e-15 s of the measured velocity would only make the tick depend on which ODOMETRY sample is the newest
SAME_TIME_S = 1e-9


class Fleet:
    """The vehicles a flight commands, by follower index (0-based): every follower's (the centralized ground
    station) or one (a decentralized follower's on-board computer, `onboard.py`). `fleet[i]` is follower
    i + 1's vehicle; iterating gives the vehicles in follower order, `items()` (follower, vehicle)."""

    def __init__(self, links: list | Mapping[int, Any]) -> None:
        self._by = dict(sorted(links.items())) if isinstance(links, Mapping) else dict(enumerate(links))

    def __getitem__(self, i: int):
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


class LawInputs(Protocol):
    """What follower i's tick reads, and what it shares after (module docstring)."""

    sample_period_s: float                   # the period of the samples its ticks run on (its clock's)

    def newest(self, i: int) -> tuple[float | None, float]:
        """The newest sample of follower i's tick clock: (stamp, arrival on the ground station's clock)."""

    def clock_rate(self, i: int) -> float:
        """How fast follower i's clock runs against the ground station's (its s per s)."""

    def new_sample(self, i: int) -> asyncio.Event:
        """Set at every new sample of follower i's clock (a waiter clears it, checks, then waits)."""

    def silence(self, i: int, timeout_s: float, t_s: float) -> str:
        """What fell silent when no sample of i's clock came for `timeout_s` while waiting for time t_s."""

    def own_loss(self, i: int, t_m: float) -> Judgement:
        """Follower i's own position lost (its mocap body unseen): the safety rule's verdict."""

    def stale_neighbours(self, i: int) -> dict[int, float]:
        """Neighbours of i whose last state is stale, with its age (vehicle s)."""

    def lost_position(self, i: int) -> str | None:
        """What follower i's vehicle lost of its position before (its mocap body, so its external vision), if any:
        why PX4 may have taken it out of OFFBOARD."""

    def leader(self, t_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The virtual leader's position and velocity at mission time t_m (paper frame)."""

    def states(self, i: int, t_s: float, horizon_s: float, stale: Mapping[int, float],
               x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Follower i's tick at t_s of its clock: every follower's position and relative state xt = x - x0 + delta
        (N, 3) each (rows the law does not read may be anything finite or NaN)."""

    def own_sample(self, i: int, t_s: float) -> Sample | None:
        """Follower i's own sample for its tick at t_s (None where its clock is not its vehicle's)."""

    def arrival(self, i: int, own: Sample | None) -> float:
        """When follower i's own position for this tick arrived (the ground station's clock)."""

    def velocity(self, i: int, own: Sample | None) -> np.ndarray:
        """Follower i's velocity for the record (paper frame)."""

    def shared(self, i: int, t_m: float, xt_i: np.ndarray) -> dict:
        """After follower i's tick: what it shares with its neighbours (nothing here; a decentralized follower
        broadcasts), as the tick record's extra columns."""


class CentralInputs:
    """Every follower's position from its vehicle (or its mocap body), the leader from the mission's path."""

    def __init__(self, mission: Mission, fleet: Fleet, *, telemetry_rate_hz: float, speed: float = 1.0,
                 mocap: MocapSource | None = None) -> None:
        self.m = mission
        self.fleet = fleet
        self.mocap = mocap
        self.speed = speed
        self.telemetry_rate_hz = telemetry_rate_hz
        self.bodies = [mission.positions.mocap.body(i, v.sysid) for i, v in fleet.items()] if mocap else []
        self.path = VirtualLeader(mission.sequence)
        self.delta = np.asarray(mission.formation.delta, float)
        self.neighbours = [[int(j) for j in np.flatnonzero(row)] for row in mission.graph.graph.adjacency]
        self.offsets_ned = np.zeros((mission.n_followers, 3))
        # the period of the samples the ticks run on: ODOMETRY's, or with motion capture the mocap frames',
        # taken as half the law's period (a mocap system streams at 100 Hz or more)
        self.sample_period_s = 0.5 / mission.law.rate_hz if mocap is not None else 1.0 / telemetry_rate_hz

    # ------------------------------------------------------------------ frames
    def place(self) -> None:
        """Each vehicle's local frame -> the paper frame (as NED offsets), from its home (`frame_offsets`)."""
        self.offsets_ned = frame_offsets(self.m, self.fleet, self.offsets_ned)

    def ned_positions(self) -> np.ndarray:
        """Every follower's latest position in the paper frame's NED, (N, 3); NaN for one not in the fleet."""
        ned = np.full((self.m.n_followers, 3), np.nan)
        for i, v in self.fleet.items():
            ned[i] = v.latest.pos_ned_m
        return ned + self.offsets_ned

    def paper_positions(self) -> np.ndarray:
        """Every vehicle's latest position in the common paper frame, (N, 3) (NaN for one not in the fleet)."""
        return ned_to_paper(self.ned_positions())

    def positions(self) -> np.ndarray:
        """Every follower's latest position for the law, paper frame, (N, 3)."""
        return self.mocap.positions(self.bodies) if self.mocap is not None else self.paper_positions()

    # ------------------------------------------------------------------ the tick clock
    def newest(self, i: int) -> tuple[float | None, float]:
        if self.mocap is not None:
            t = self.mocap.time_s
            return (t if math.isfinite(t) else None), self.mocap.wall_s
        lt = self.fleet[i].latest
        return lt.pos_time_s, lt.wall_s

    def clock_rate(self, i: int) -> float:
        """The mocap clock at the speed factor by its making; a vehicle's as measured over its last samples, at
        most the speed factor (a simulator that cannot keep up runs slower; a burst after a stall must not make
        the estimate run ahead)."""
        if self.mocap is not None:
            return self.speed
        rate = self.fleet[i].latest.clock_track.rate
        return min(rate, self.speed) if math.isfinite(rate) and rate > 0 else self.speed

    def new_sample(self, i: int) -> asyncio.Event:
        return self.mocap.new_frame if self.mocap is not None else self.fleet[i].latest.clock

    def silence(self, i: int, timeout_s: float, t_s: float) -> str:
        if self.mocap is not None:
            m = self.mocap
            return (f"motion capture: no frame for {timeout_s:.3g} s (wall) while waiting for mocap time {t_s:.3f} s "
                    f"(last {m.time_s:.3f})" + (f": {m.error}" if m.error else ""))
        v = self.fleet[i]
        return (f"vehicle {v.sysid}: no telemetry for {timeout_s:.3g} s (wall) while waiting for vehicle time "
                f"{t_s:.3f} s (last {v.latest.time_s})")

    # ------------------------------------------------------------------ ages and silences
    def position_arrival(self, j: int) -> float:
        """When follower j's position last arrived (the ground station's clock)."""
        if self.mocap is not None:
            return self.mocap.bodies[self.bodies[j]].wall_s
        return self.fleet[j].latest.wall_s

    def stale_limit_s(self) -> float:
        """A position older than this (vehicle s) is stale: two sample periods plus 0.2 s of wall time for the
        link's jitter."""
        return 2.0 * self.sample_period_s + 0.2 * self.speed

    def age_s(self, j: int) -> float:
        """How old follower j's last position is (vehicle s)."""
        return (now() - self.position_arrival(j)) * self.speed

    def stale_neighbours(self, i: int) -> dict[int, float]:
        limit = self.stale_limit_s()
        ages = {j: self.age_s(j) for j in self.neighbours[i]}
        return {j: a for j, a in ages.items() if a > limit}

    def lost_position(self, i: int) -> str | None:
        if self.mocap is not None and self.mocap.bodies[self.bodies[i]].lost:
            return f"its mocap body {self.bodies[i]} was lost, its external vision stopped"
        return None

    def own_loss(self, i: int, t_m: float) -> Judgement:
        if self.mocap is None:
            return OK           # the tick's own wait notices a silent vehicle (LinkError)
        j = link_loss(self.age_s(i), self.m.safety.vehicle_timeout_s, f"motion capture: body {self.bodies[i]} "
                                                                      f"(follower {i + 1})")
        if not j.ok:
            return type(j)(j.verdict, f"{j.detail} at mission time {t_m:.2f} s")
        return j

    # ------------------------------------------------------------------ the law's inputs
    def leader(self, t_m: float) -> tuple[np.ndarray, np.ndarray]:
        return self.path.state(t_m)

    def states(self, i: int, t_s: float, horizon_s: float, stale: Mapping[int, float],
               x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pos = self.tick_positions(i, t_s, horizon_s, stale)
        return pos, pos - x0 + self.delta

    def tick_positions(self, i: int, t_s: float, horizon_s: float, stale: Mapping[int, float]) -> np.ndarray:
        """Every follower's position for follower i's tick at t_s of its clock, paper frame, (N, 3): its own and
        its neighbours' newest samples moved to t_s by their measured velocities (at most `horizon_s`);
        a stale one's as it is (a neighbour in `stale`; with motion capture also its own body unseen as long:
        the mocap clock runs on without it). The others' (the law does not read them) as they are; NaN for a
        follower whose vehicle this flight has not (a decentralized follower's neighbours)."""
        own_stale = self.mocap is not None and self.age_s(i) > self.stale_limit_s()
        moved = [j for j in (i, *self.neighbours[i])
                 if j in self.fleet and j not in stale and not (j == i and own_stale)]
        if self.mocap is not None:
            pos = self.mocap.positions(self.bodies)
            for j in moved:
                body_age = t_s - self.mocap.bodies[self.bodies[j]].time_s
                if abs(body_age) > SAME_TIME_S:    # a pose of the tick's own time (lockstep) is not moved
                    pos[j] = extrapolate(pos[j], ned_to_paper(self.fleet[j].latest.vel_ned_m_s), body_age, horizon_s)
            return pos
        ned = self.ned_positions()
        for j in moved:                       # in the vehicles' NED (offsets are translations): one conversion
            sample, t_j = self.sample_for(i, j, t_s)
            if sample is not None:
                ned[j] = extrapolate(sample.pos_ned_m + self.offsets_ned[j], sample.vel_ned_m_s, t_j - sample.time_s,
                                     horizon_s)
        return ned_to_paper(ned)

    def sample_for(self, i: int, j: int, t_s: float) -> tuple[Sample | None, float]:
        """Follower j's ODOMETRY sample for follower i's tick at t_s of i's clock: the newest stamped at or before
        that time (a tick served late reads its own time's sample, not the newest), and that time on j's clock
        (the two clocks differ by the difference of their leads)."""
        lj = self.fleet[j].latest
        t_j = t_s if j == i else t_s + lj.clock_track.lead_s - self.fleet[i].latest.clock_track.lead_s
        return lj.sample_at(t_j, 0.25 * self.sample_period_s), t_j

    def own_sample(self, i: int, t_s: float) -> Sample | None:
        return None if self.mocap is not None else self.sample_for(i, i, t_s)[0]

    def arrival(self, i: int, own: Sample | None) -> float:
        return self.position_arrival(i) if own is None else own.wall_s

    def velocity(self, i: int, own: Sample | None) -> np.ndarray:
        return ned_to_paper(self.fleet[i].latest.vel_ned_m_s if own is None else own.vel_ned_m_s)

    def shared(self, i: int, t_m: float, xt_i: np.ndarray) -> dict:
        return {}


def frame_offsets(mission: Mission, fleet: Fleet, offsets_ned: np.ndarray) -> np.ndarray:
    """Each vehicle's local frame -> the paper frame, as NED offsets (N, 3), from its home (FrameSpec); the
    offsets as given for "shared_local" (every local frame is already the paper frame's NED)."""
    f = mission.frame
    out = np.array(offsets_ned, float)
    if f.mode == "shared_local":
        return out
    homes = {}
    for i, v in fleet.items():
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
        slot = np.asarray(mission.sequence.leader_start, float) - np.asarray(mission.formation.delta, float)[k]
        base = paper_to_ned(np.array((slot[0], slot[1], 0.0)))
    for i, v in fleet.items():
        # the vehicle's home in the paper frame's NED, by PX4's own projection and Earth radius (the same
        # as the vehicle's: both ends of the link put the frames together the same way)
        home_ned = np.asarray(geodesy.ned_offset_m(homes[i], ref))
        out[i] = base + home_ned - np.asarray(v.latest.home_local_ned_m)
    return out
