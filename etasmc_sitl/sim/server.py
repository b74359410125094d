"""The simulator process: N vehicles (plant + PX4 shim each) in one process, one UDP socket each.

The pieces: `world.py` (the vehicles where the spawn file puts them, the truth CSV, the records),
`transport.py` (the sockets on PX4 SITL's ports, the link impairment), `pacing.py` (when the next tick runs: the
wall clock, or lockstep with the ground station), and here the loop that drives them, single-threaded: every
`tick_s` of vehicle time each shim steps its vehicle and runs its commander and telemetry.

Motion capture (`options.mocap`, `etasmc_sitl.sim.mocap`): a NatNet server whose command socket shares the
loop's selector and whose cameras expose on the tick's vehicle time (ticks x tick_s, the vehicles' time
since boot), each vehicle a rigid body posed from its world NED truth.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import selectors
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import EtasmcError, LinkError
from etasmc_sitl.lockstep import JOIN_WAIT_S
from etasmc_sitl.plant.wind import CALM, sample_paper_grid
from etasmc_sitl.runlog.windmap import WindMapGrid, write_wind_map
from etasmc_sitl.sim.config import SimOptions
from etasmc_sitl.sim.mocap import MocapServer
from etasmc_sitl.sim.pacing import Lockstep, RealTime
from etasmc_sitl.sim.transport import MAX_DATAGRAM_BYTES, Transport, marker_datagram
from etasmc_sitl.sim.world import SimVehicle, TruthWriter, World, load_wind_file, merge_counts, vehicle_record

_log = logging.getLogger(__name__)

KEEPALIVE_WALL_S = 0.5           # standing still (lockstep): a heartbeat this often, so no link times out
MAX_TICKS_A_PASS = 64            # lockstep at speed max: the sockets are read at least this often
AWAIT_SETPOINT_WALL_S = 1.0      # lockstep: a setpoint a grant declares comes within this (else a warning)

__all__ = ["Simulator", "SimStats", "MAX_DATAGRAM_BYTES", "SimVehicle"]


@dataclass(slots=True)
class SimStats:
    ticks: int = 0
    vehicle_time_s: float = 0.0
    wall_s: float = 0.0
    lag_resets: int = 0

    @property
    def real_time_factor(self) -> float:
        return self.vehicle_time_s / self.wall_s if self.wall_s > 0 else math.nan


class Simulator:
    """`with Simulator(options) as sim: sim.run(should_stop)`; sockets open in `__enter__`."""

    def __init__(self, options: SimOptions, *, clock: Callable[[], float] = time.monotonic,
                 wind_map: tuple[Path, WindMapGrid] | None = None) -> None:
        self.options = options
        self.wind_map = wind_map         # (file, grid): the wind field written there once, at open (runlog.windmap)
        self.clock = clock
        self.world = World(options)
        self.vehicles: list[SimVehicle] = []
        self.stats = SimStats()
        self._selector: selectors.BaseSelector | None = None
        self.transport: Transport | None = None
        self.lockstep: Lockstep | None = None
        self._truth: TruthWriter | None = None
        self.mocap: MocapServer | None = None
        self._ticks_done = 0             # ticks run since open(): vehicle time since boot = ticks * tick_s
        self._unmarked: set[int] = set()  # lockstep: API ports sent something since their last marker

    # ------------------------------------------------------------------ lifetime
    def __enter__(self) -> "Simulator":
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        o = self.options
        if self.wind_map is not None:
            path, points = self.wind_map[0], self.wind_map[1].points()
            write_wind_map(path, points, sample_paper_grid(load_wind_file(o) or CALM, points).tolist())
        self._selector = selectors.DefaultSelector()
        self.transport = Transport(o, self._selector)
        if o.truth is not None:
            self._truth = TruthWriter(o.truth, o.truth_rate_hz)
        self.world.wind_response()        # flown before any vehicle clock starts (None without truth or wind)
        now = self.clock()
        self.vehicles = self.world.open(epoch_s=time.time())   # one UNIX epoch for every vehicle clock (SYSTEM_TIME)
        for sv in self.vehicles:
            self.transport.bind(sv, o.local_port_base + sv.instance)
            sv.shim.update(now)
            self.transport.flush(sv, now, 0.0 if o.lockstep else now)   # the link's clock: vehicle time in lockstep
        if o.mocap is not None:
            self.mocap = MocapServer(o.mocap, [sv.sysid for sv in self.vehicles], seed=o.seed, clock=self.clock)
            self.mocap.open()
            self._selector.register(self.mocap.command_socket, selectors.EVENT_READ, self.mocap)
        if o.lockstep:
            self.lockstep = Lockstep(o.lockstep_participants, o.host, o.lockstep_port, o.lockstep_silence_s)
            self._selector.register(self.lockstep.sock, selectors.EVENT_READ, self.lockstep)
            self.transport.lockstep = True

    def close(self) -> None:
        if self.mocap is not None:
            self.mocap.close()
        if self._truth is not None:
            self._truth.close()
            self._truth = None
        if self.lockstep is not None:
            self.lockstep.close()
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        if self.transport is not None:
            self.transport.close(self.vehicles)
        self.world.close()

    @property
    def vehicle_time_s(self) -> float:
        return self._ticks_done * self.options.tick_s

    # ------------------------------------------------------------------ records
    def ready_record(self) -> dict[str, Any]:
        """The machine-readable ready line's content."""
        o = self.options
        vehicles = []
        for sv in self.vehicles:
            lat, lon, alt = sv.shim.reference.to_global(sv.shim.local_origin_world_ned_m)
            vehicles.append({
                "instance": sv.instance, "sysid": sv.sysid, "port": sv.api_addr[1], "vehicle_port": sv.port,
                "spawn_ned_m": [round(v, 6) for v in sv.spawn_ned_m],
                "home": {"lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt},
                "log_dir": str(sv.log_dir), "tlog": str(sv.tlog.path) if sv.tlog is not None else None,
            })
        return {
            "event": "ready", "vehicles": vehicles, "speed": "max" if math.isinf(o.speed) else o.speed,
            "aircraft": o.aircraft, "gcs_port": o.gcs_port, "host": o.host,
            "loss": o.loss, "latency_ms": o.latency_ms, "jitter_ms": o.jitter_ms, "seed": o.seed,
            "params": dict(o.params),
            "mocap": self.mocap.ready_record() if self.mocap is not None else None,
            "clock": "lockstep" if self.lockstep is not None else "realtime",
            "lockstep_port": self.lockstep.port if self.lockstep is not None else None,
        }

    def stopped_record(self) -> dict[str, Any]:
        totals: dict[str, int] = {}
        for sv in self.vehicles:
            for name, value in dataclasses.asdict(sv.shim.counters).items():
                totals[name] = totals.get(name, 0) + value
        s = self.stats
        return {
            "event": "stopped", "vehicle_time_s": round(s.vehicle_time_s, 6), "wall_s": round(s.wall_s, 6),
            "real_time_factor": round(s.real_time_factor, 4) if s.wall_s > 0 else None, "ticks": s.ticks,
            "lag_resets": s.lag_resets, "counters": totals,
            "dropped": sum(sv.rx_link.dropped + sv.tx_link.dropped for sv in self.vehicles),
            "send_errors": sum(sv.send_errors for sv in self.vehicles),
            "failed_vehicles": {sv.instance: sv.failed for sv in self.vehicles if sv.failed is not None},
            "ignored_types": merge_counts(sv.shim.ignored_types for sv in self.vehicles),
            "per_vehicle": [vehicle_record(sv) for sv in self.vehicles],
            "mocap": self.mocap.stopped_record() if self.mocap is not None else None,
            "wind_response": self.world.wind_response(),
            "clock": "lockstep" if self.lockstep is not None else "realtime",
            "lockstep": (self.lockstep.record() | {"dropped_setpoints": self.transport.dropped_setpoints})
            if self.lockstep is not None else None,
        }

    # ------------------------------------------------------------------ the loop
    def run(self, should_stop: Callable[[], bool] = lambda: False) -> SimStats:
        """Run until `should_stop()` is true or `options.duration_s` of vehicle time has passed."""
        if self._selector is None:
            raise LinkError("Simulator.run() before open()")
        o = self.options
        clock = self.clock
        self.stats = stats = SimStats()
        t_start = clock()
        pace = RealTime(o.tick_s, o.speed, t_start)
        ls, tr = self.lockstep, self.transport
        ready: list[Any] = []
        done = False
        last_keepalive = t_start
        standing_since: float | None = None
        while not done and not should_stop():
            now = clock()
            in_lockstep = ls is not None and ls.active
            link_now = self.vehicle_time_s if in_lockstep else now
            for key, _ in ready:
                if key.data is self.mocap:
                    self.mocap.receive(now)
                elif key.data is ls:
                    pass
                else:
                    tr.receive(key.data, now, link_now)
            if ls is not None:
                for p, _msg in ls.receive(self.vehicle_time_s, now):
                    if ls.active:
                        tr.release_held(p.setpoints, p.awaited, now, link_now,
                                        [sv for sv in self.vehicles if sv.api_addr[1] in p.ports])
                if tr.awaiting:
                    tr.awaiting_since = now if tr.awaiting_since is None else tr.awaiting_since
                    if now - tr.awaiting_since > AWAIT_SETPOINT_WALL_S:
                        _log.warning("lockstep: setpoints %s declared but not received within %g s (wall): time goes "
                                     "on without them", tr.awaiting, AWAIT_SETPOINT_WALL_S)
                        tr.awaiting.clear()
                else:
                    tr.awaiting_since = None
                in_lockstep = ls.active
                if not in_lockstep and tr.lockstep:
                    # lockstep is over: real time at speed 1 from here (its participants' clocks are the wall's
                    # now, whatever the speed was: a ceiling in lockstep)
                    tr.lockstep = tr.hold_setpoints = False
                    tr.held.clear()
                    tr.offers.clear()
                    pace = RealTime(o.tick_s, 1.0, now)
            if tr.impaired:
                tr.deliver_due(now, link_now)
            if in_lockstep:
                self._answered(now)           # what the vehicles answered while standing still
                ls.alive(self.vehicle_time_s, now)
            n = 0
            while True:
                if in_lockstep:
                    ok = (ls.may_tick(self.vehicle_time_s) and not tr.awaiting and n < MAX_TICKS_A_PASS
                          and (math.isinf(o.speed) or pace.due(now, n)))
                else:
                    ok = pace.due(now, n)
                if not ok:
                    break
                if in_lockstep:
                    ls.snap_mesh()
                self._tick(now)
                pace.ticked(now)
                stats.ticks += 1
                stats.vehicle_time_s += o.tick_s
                n += 1
                if tr.impaired:
                    tr.deliver_due(now, self.vehicle_time_s if in_lockstep else now)
                if o.duration_s is not None and stats.vehicle_time_s >= o.duration_s - 1e-9:
                    done = True
                    break
                if in_lockstep and self._stop_after_tick(now):
                    break
            if in_lockstep:
                moving = ls.may_tick(self.vehicle_time_s) and not tr.awaiting
                tr.hold_setpoints = not moving
                if moving:
                    if standing_since is not None:
                        ls.waits_s += now - standing_since
                        pace.restart(now)
                    standing_since = None
                elif standing_since is None:
                    standing_since = now
                if not moving:
                    if now - last_keepalive >= KEEPALIVE_WALL_S:
                        last_keepalive = now
                        self._keepalive(now)
                    p = ls.silent(now) if ls.ready() else None
                    if p is not None:
                        ls.leave(self.vehicle_time_s, f"{p.name} silent for more than {ls.silence_s:g} s of "
                                                      "wall time")
                    elif not ls.ready() and now - t_start > JOIN_WAIT_S:
                        ls.leave(self.vehicle_time_s, f"{ls.joined_ever} of {ls.expect} participants joined "
                                                      f"within {JOIN_WAIT_S:g} s")
                wake = now if moving and math.isinf(o.speed) else (pace.settle(now) if moving else now + 0.05)
            else:
                wake = pace.settle(now)
                stats.lag_resets = pace.lag_resets
            if self.mocap is not None and pace.tick_wall_s > 0.0 and not in_lockstep:
                # mocap frames leave at exposure + latency, between ticks: vehicle time runs on from the
                # last tick (at wall next_tick - tick_wall_s) at the speed factor
                last_tick_wall, last_tick_v = pace.next_tick - pace.tick_wall_s, self.vehicle_time_s
                self.mocap.send_due(last_tick_v + min(pace.tick_wall_s, max(0.0, clock() - last_tick_wall)) * o.speed)
                due_v = self.mocap.next_send_s()
                if due_v is not None:
                    wake = min(wake, last_tick_wall + (due_v - last_tick_v) / o.speed)
            r = tr.next_release_s() if tr.impaired and not in_lockstep else None
            if r is not None and r < wake:
                wake = r
            if tr.outgoing:
                tr.send_held()
            timeout = wake - clock()
            ready = self._selector.select(timeout if timeout > 0.0 else 0.0)
        stats.wall_s = clock() - t_start
        return stats

    def _tick(self, now: float) -> None:
        dt = self.options.tick_s
        tr = self.transport
        in_lockstep = self.lockstep is not None and self.lockstep.active
        for sv in self.vehicles:
            if sv.failed is not None:
                continue
            try:
                sv.shim.step(dt, now)
            except EtasmcError as exc:      # one plant failing (e.g. diverged) leaves the others flying
                sv.failed = str(exc)
                _log.error("vehicle %d (sysid %d) stopped: %s", sv.instance, sv.sysid, exc)
                continue
            tr.flush(sv, now, (self._ticks_done + 1) * dt if in_lockstep else now)
        self._ticks_done += 1
        if self.mocap is not None:
            self.mocap.tick(self._ticks_done * dt, now, self.world.body_truths)
        if self._truth is not None:
            self._truth.write(self.vehicles)

    # ------------------------------------------------------------------ lockstep
    def _stop_after_tick(self, now: float) -> bool:
        """After a tick in lockstep: stand still for every participant sent anything or whose grant is reached."""
        ls, t = self.lockstep, self.vehicle_time_s
        sent, answered = self.transport.take_sent()
        self._unmarked |= sent
        stopped = False
        for p in list(ls.participants.values()):
            if p.ports & answered or (p.data and p.ports & sent) or ls.reached(p, t) or ls.mesh_news(p):
                self._notify(p, self._unmarked, now)
                stopped = True
        return stopped

    def _answered(self, now: float) -> None:
        """Standing still: a participant whose vehicles answered it, or that sent a tracked operation, is told."""
        ls = self.lockstep
        sent, _ = self.transport.take_sent()
        self._unmarked |= sent
        sent = self._unmarked
        got = {r[0] for r in self.transport.received}
        for p in list(ls.participants.values()):
            mine = {sv.sysid for sv in self.vehicles if sv.api_addr[1] in p.ports}
            if p.ports & sent or mine & got:
                self._notify(p, sent, now, stop=False)

    def _notify(self, p, sent: set[int], now: float, stop: bool = True) -> None:
        ls, t, tr = self.lockstep, self.vehicle_time_s, self.transport
        markers = {}
        seq = ls.seq + 1
        for sv in self.vehicles:
            if sv.api_addr[1] in p.ports & sent:
                tr.send_held(sv, marker_datagram(sv.sysid, t, seq))
                markers[sv.sysid] = seq
        self._unmarked -= p.ports
        tr.take_sent()                    # the markers themselves are no news
        mine = {sv.sysid for sv in self.vehicles if sv.api_addr[1] in p.ports}
        received = [list(r) for r in tr.received if r[0] in mine]
        tr.received = [r for r in tr.received if r[0] not in mine]
        if stop:                          # its grant is used up (an update while standing still leaves it)
            ls.stop_for(p, now, t)
        ls.notify(p, t, markers, received, stop,
                  mocap=self.mocap.newest_digest() if self.mocap is not None else None)

    def _keepalive(self, now: float) -> None:
        """Standing still: a heartbeat on every link (the state has not changed: nobody need wait for it)."""
        tr = self.transport
        for sv in self.vehicles:
            sv.shim.send_message(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
            for data, _ in sv.shim.drain():
                for addr in (sv.api_addr, *sv.peers, sv.gcs_addr):
                    tr.sendto(sv, data, addr)
        tr.take_sent()
