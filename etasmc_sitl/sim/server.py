"""The simulator process: N vehicles (plant + PX4 shim each) in one process, one UDP socket each.

Ports follow PX4 SITL's multi-vehicle scheme (px4-rc.mavlink: `mavlink start -u 14580+i -o 14540+i`):
instance i (sysid i+1) binds `vehicle_port_base + i` (default 14580 + i) and sends everything to
`host:base_port + i`, where MAVSDK listens (`udpin://0.0.0.0:14540+i`) and from where it replies.
Every instance also sends its heartbeats to `host:gcs_port` (14550), so a ground station listening
there finds all vehicles; whoever sends a valid MAVLink datagram to a vehicle's port becomes one of
its peers and gets its full telemetry too (QGroundControl, mavutil, MAVProxy), until it is silent
for `PEER_TIMEOUT_S`.

Time: one loop, single-threaded. Every `tick_s` of vehicle time each shim steps its vehicle and
runs its commander and telemetry; ticks are paced to `tick_s / speed` of wall time. When the
machine cannot keep up the loop falls behind by at most `MAX_LAG_S` of wall time and at most
`MAX_LAG_VEHICLE_S` of vehicle time, then gives up catching up (the run is slower than asked;
`lag_resets` counts it). It catches up at most `CATCHUP_SPEEDUP` times faster than asked, one tick a pass,
never in a burst: a stall of a few ms (a shared machine's CPU steal, measured: 7.5 % of ticks at speed 5 took
over 2 ms of wall time for 1.2 ms of CPU) used to come out as several ticks back to back, i.e. two or three
ODOMETRY samples at once, and a ground station cannot tick on a sample that another one overtook before it
arrived (a skipped tick; with this bound, samples come at least half a sample period apart). The
vehicle-time bound matters at high speed factors: a simulator starved for 0.2 s at speed 5 would otherwise
run a whole second of vehicle time on the setpoints it read before the stall, and PX4's offboard failsafe
(COM_OF_LOSS_T, 1 s) would fire for a stall of its own. Outgoing messages of one tick to one peer share a
datagram (PX4 does the same), at most `MAX_DATAGRAM_BYTES` long.

Motion capture (`options.mocap`, `etasmc_sitl.sim.mocap`): a NatNet server whose command socket shares the
loop's selector and whose cameras expose on the tick's vehicle time (ticks x tick_s, the vehicles' time
since boot), each vehicle a rigid body posed from its world NED truth.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import selectors
import shutil
import socket
import tempfile
import time
from pathlib import Path
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from etasmc_sitl.errors import ConfigError, EtasmcError, LinkError
from etasmc_sitl.plant import make_vehicle
from etasmc_sitl.plant.identify import wind_response
from etasmc_sitl.plant.interface import Vehicle
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.plant.params import DEFAULT_VELOCITY_LOOP
from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
from etasmc_sitl.plant.wind import CALM, WindField, load_wind, sample_paper_grid
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.windmap import WindMapGrid, write_wind_map
from etasmc_sitl.shim import GeoReference, Px4Shim
from etasmc_sitl.sim.config import SimOptions, SpawnFile, SpawnPoint
from etasmc_sitl.impairment import DelayLine, Impairment
from etasmc_sitl.sim.mocap import BodyTruth, MocapServer
from etasmc_sitl.runlog.tlog import TlogWriter

_log = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 1400
MAX_CATCHUP_TICKS = 8            # ticks a pass of the loop at speed 'max'
CATCHUP_SPEEDUP = 2.0            # behind schedule, ticks at most this much faster than the speed asked
MAX_LAG_S = 0.2
MAX_LAG_VEHICLE_S = 0.25         # a quarter of PX4's default COM_OF_LOSS_T
PEER_TIMEOUT_S = 30.0
RECV_BYTES = 65535


def build_vehicle(options: SimOptions, index: int, spawn: SpawnPoint, wind: WindField | None) -> Vehicle:
    """The plant for one instance: the kinematic stand-in, or the JSBSim plant's `make_vehicle`."""
    if options.aircraft == "kinematic":
        return KinematicVehicle(spawn_ned_m=spawn.ned_m, yaw_rad=spawn.yaw_rad)
    return make_vehicle(options.aircraft, spawn_ned_m=spawn.ned_m, yaw_rad=spawn.yaw_rad, wind=wind,
                        seed=options.seed * 1000 + index)


def load_wind_file(options: SimOptions) -> WindField | None:
    return None if options.wind is None else load_wind(options.wind)


@dataclass(slots=True)
class SimVehicle:
    """One instance: its shim (with the plant inside), its socket and its peers."""

    instance: int
    shim: Px4Shim
    sock: socket.socket
    api_addr: tuple[str, int]
    gcs_addr: tuple[str, int]
    spawn_ned_m: tuple[float, float, float]
    rx_link: Impairment
    tx_link: Impairment
    world_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # plant coordinates -> world NED
    peers: dict[tuple[str, int], float] = field(default_factory=dict)   # learned addr -> last wall s
    send_errors: int = 0
    failed: str | None = None          # why its plant stopped, if it did
    tlog: TlogWriter | None = None     # every packet it sent and received (--tlog-dir)
    log_dir: Path | None = None        # where its ULogs are

    @property
    def sysid(self) -> int:
        return self.shim.sysid

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def world_pos_ned_m(self, st: Any) -> tuple[float, float, float]:
        """The vehicle's true position in the common (world) NED frame."""
        return tuple(p + w for p, w in zip(st.pos_ned_m, self.world_offset_ned_m))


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
        self.vehicles: list[SimVehicle] = []
        self.stats = SimStats()
        self._selector: selectors.BaseSelector | None = None
        self._inbound = DelayLine()
        self._outbound = DelayLine()
        self._impaired = options.loss > 0 or options.latency_ms > 0 or options.jitter_ms > 0
        self._truth_fh: Any = None
        self._truth_next_s = 0.0
        self._wind_response_record: dict | None = None
        self.mocap: MocapServer | None = None
        self._ticks_done = 0             # ticks run since open(): vehicle time since boot = ticks * tick_s
        self._tmp_log_root: Path | None = None   # the logs' directory when --log-dir is not given (removed)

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
        spawn: SpawnFile = o.spawn_file()
        wind = load_wind_file(o)
        if self.wind_map is not None:
            path, points = self.wind_map[0], self.wind_map[1].points()
            write_wind_map(path, points, sample_paper_grid(wind or CALM, points).tolist())
        reference: GeoReference = spawn.reference
        self._selector = selectors.DefaultSelector()
        self._open_truth()
        self._wind_response()            # flown before any vehicle clock starts (None without truth or wind)
        now = self.clock()
        epoch_s = time.time()        # one UNIX epoch for every vehicle clock (SYSTEM_TIME)
        if o.log_dir is None:
            self._tmp_log_root = Path(tempfile.mkdtemp(prefix="etasmc-sim-logs-"))
        log_root = o.log_dir if o.log_dir is not None else self._tmp_log_root
        for d in (log_root, o.tlog_dir):
            if d is not None:
                try:
                    Path(d).mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise ConfigError(f"cannot create directory {d}: {exc.strerror}") from None
        for i in range(o.vehicles):
            point = spawn.vehicle[i]
            vehicle = build_vehicle(o, i, point, wind)
            st0 = vehicle.state()
            world_offset = tuple(s - p for s, p in zip(point.ned_m, st0.pos_ned_m))
            log_dir = Path(log_root) / f"vehicle-{i + 1}"
            try:
                shim = Px4Shim(vehicle, sysid=i + 1, reference=reference, world_offset_ned_m=world_offset,
                               epoch_s=epoch_s, log_dir=log_dir,
                               **({"params": dict(o.params)} if o.params else {}))
            except BaseException:
                vehicle.close()
                raise
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                sock.bind((o.host, o.local_port_base + i))
            except OSError as exc:
                sock.close()
                vehicle.close()
                raise LinkError(f"vehicle {i}: cannot bind UDP {o.host}:{o.local_port_base + i}: {exc}") from None
            sock.setblocking(False)
            lat_s, jit_s = o.latency_ms / 1000.0, o.jitter_ms / 1000.0
            sv = SimVehicle(
                instance=i, shim=shim, sock=sock,
                api_addr=(o.host, o.base_port + i), gcs_addr=(o.host, o.gcs_port),
                spawn_ned_m=point.ned_m,
                rx_link=Impairment(o.loss, lat_s, jit_s, seed=(o.seed * 1_000_003 + 2 * i) & 0xFFFFFFFF),
                tx_link=Impairment(o.loss, lat_s, jit_s, seed=(o.seed * 1_000_003 + 2 * i + 1) & 0xFFFFFFFF),
                world_offset_ned_m=world_offset, log_dir=log_dir,
            )
            self.vehicles.append(sv)
            if o.tlog_dir is not None:
                sv.tlog = TlogWriter(Path(o.tlog_dir) / f"vehicle-{sv.sysid}.tlog")
            self._selector.register(sock, selectors.EVENT_READ, sv)
            shim.update(now)
            self._flush(sv, now)
        if o.mocap is not None:
            self.mocap = MocapServer(o.mocap, [sv.sysid for sv in self.vehicles], seed=o.seed, clock=self.clock)
            self.mocap.open()
            self._selector.register(self.mocap.command_socket, selectors.EVENT_READ, self.mocap)

    def close(self) -> None:
        if self.mocap is not None:
            self.mocap.close()
        if self._truth_fh is not None:
            self._truth_fh.close()
            self._truth_fh = None
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        for sv in self.vehicles:
            sv.sock.close()
            sv.shim.close()
            sv.shim.vehicle.close()
            if sv.tlog is not None:
                sv.tlog.close()
        if self._tmp_log_root is not None:
            shutil.rmtree(self._tmp_log_root, ignore_errors=True)
            self._tmp_log_root = None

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
        }

    # ------------------------------------------------------------------ ground truth
    # vehicle_time_s: the MAVLink clock (time since boot), as in the ground station's records; the names,
    # units and frames are the data dictionary's (runlog.dictionary, docs/records.md): world NED, keyed on
    # sysid (the simulator knows no followers: `fly` adds that column once the simulator has stopped)
    TRUTH_COLUMNS = tuple(c for c in dictionary.columns(dictionary.TRUTH) if c != "follower")

    def _open_truth(self) -> None:
        """What the ground station cannot know: each vehicle's true state, the wind at it and the drag
        force it felt, in the common NED frame, one line per vehicle every 1/truth_rate_hz (flushed)."""
        if self.options.truth is None:
            return
        self._truth_fh = open(self.options.truth, "w", buffering=1)
        self._truth_fh.write(",".join(self.TRUTH_COLUMNS) + "\n")

    def _write_truth(self) -> None:
        fh = self._truth_fh
        if fh is None or not self.vehicles:
            return
        t = self.vehicles[0].shim.time_since_boot_s()
        if t + 1e-9 < self._truth_next_s:
            return
        self._truth_next_s = t + 1.0 / self.options.truth_rate_hz
        for sv in self.vehicles:
            if sv.failed is not None:
                continue
            st = sv.shim.vehicle.state()
            vals = [sv.shim.time_since_boot_s(st), sv.instance, sv.sysid, *sv.world_pos_ned_m(st), *st.vel_ned_m_s,
                    *st.wind_ned_m_s,
                    *st.wind_force_ned_n]
            fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in vals)
                     + f",{sv.shim.mode.name}\n")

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
            "ignored_types": _merge(sv.shim.ignored_types for sv in self.vehicles),
            "per_vehicle": [self._vehicle_record(sv) for sv in self.vehicles],
            "mocap": self.mocap.stopped_record() if self.mocap is not None else None,
            "wind_response": self._wind_response(),
        }

    def _wind_response(self) -> dict | None:
        """With a truth file, a wind table and a physical airframe: how the vehicles' loop answers a wind
        step (plant.identify.WindResponse, flown on the side for the PX4 parameters they started with,
        before the simulator reports ready: about a second), from which the flight observer's diagnostics
        compute the wind-induced disturbance (runlog.observer). Cached: the stop record reads it."""
        o = self.options
        if o.truth is None or o.wind is None or o.aircraft == "kinematic":
            return None
        if self._wind_response_record is None:
            plant_params = {k: v for k, v in o.params if k in PLANT_PARAMS}
            self._wind_response_record = wind_response(o.aircraft, DEFAULT_VELOCITY_LOOP, plant_params).as_dict()
        return self._wind_response_record

    def _body_truths(self) -> list[BodyTruth]:
        """Every vehicle's true pose for the mocap cameras (world NED, FRD attitude)."""
        out = []
        for sv in self.vehicles:
            st = sv.shim.vehicle.state()
            out.append(BodyTruth(sv.sysid, sv.world_pos_ned_m(st), st.vel_ned_m_s, st.quat_wxyz, st.landed))
        return out

    @staticmethod
    def _vehicle_record(sv: SimVehicle) -> dict[str, Any]:
        """One vehicle at the stop: counts, where it is and what it was doing (landed and disarmed?), the
        commands it handled (the last 256, with their sender) and who sent it setpoints."""
        shim = sv.shim
        st = shim.vehicle.state()
        return {"instance": sv.instance, "sysid": sv.sysid, "setpoints": shim.counters.setpoints,
                "commands": shim.counters.commands, "armed": bool(st.armed), "landed": bool(st.landed),
                "mode": shim.mode.name, "position_ned_m": [round(float(x), 4) for x in st.pos_ned_m],
                "vehicle_time_s": round(shim.time_since_boot_s(st), 6), "failed": sv.failed,
                "nav_state": shim.commander.nav_state, "external_vision": shim.vision_mode,
                "vision_samples": shim.counters.vision_samples,
                "local_position_valid": shim.vision.local_position_valid(),
                # the airframe's mass (null for a model without one): with the truth's drag force, the
                # acceleration the wind put on it
                "mass_kg": _float_or_none(getattr(shim.vehicle, "mass_kg", None)),
                **shim.input_record()}

    # ------------------------------------------------------------------ the loop
    def run(self, should_stop: Callable[[], bool] = lambda: False) -> SimStats:
        """Run until `should_stop()` is true or `options.duration_s` of vehicle time has passed."""
        if self._selector is None:
            raise LinkError("Simulator.run() before open()")
        o = self.options
        tick_wall_s = 0.0 if math.isinf(o.speed) else o.tick_s / o.speed
        max_lag_s = 0.0 if math.isinf(o.speed) else min(MAX_LAG_S, MAX_LAG_VEHICLE_S / o.speed)
        clock = self.clock
        self.stats = SimStats()
        t_start = clock()
        next_tick = t_start
        ticked_at = -math.inf       # wall time of the last tick run (the mocap block below has its own)
        min_gap_s = tick_wall_s / CATCHUP_SPEEDUP
        max_per_pass = MAX_CATCHUP_TICKS if tick_wall_s == 0.0 else 1     # speed 'max': as fast as it goes
        ready: list[Any] = []
        stats = self.stats
        done = False
        while not done and not should_stop():
            now = clock()
            for key, _ in ready:
                if key.data is self.mocap:
                    self.mocap.receive(now)
                else:
                    self._receive(key.data, now)
            if self._impaired:
                self._deliver_due(now)
            n = 0
            # behind its schedule the loop catches up at most CATCHUP_SPEEDUP x the speed asked (one tick a
            # pass, min_gap_s apart), never in a burst: a vehicle's clock must not jump ahead of its links
            while now >= next_tick and now >= ticked_at + min_gap_s and n < max_per_pass:
                self._tick(now)
                ticked_at = now
                stats.ticks += 1
                stats.vehicle_time_s += o.tick_s
                next_tick += tick_wall_s
                n += 1
                if o.duration_s is not None and stats.vehicle_time_s >= o.duration_s - 1e-9:
                    done = True
                    break
            if tick_wall_s > 0.0 and now - next_tick > max_lag_s:
                stats.lag_resets += 1
                next_tick = now
            wake = max(next_tick, ticked_at + min_gap_s)
            if self.mocap is not None and tick_wall_s > 0.0:
                # mocap frames leave at exposure + latency, between ticks: vehicle time runs on from the
                # last tick (at wall next_tick - tick_wall_s) at the speed factor
                last_tick_wall, last_tick_v = next_tick - tick_wall_s, self._ticks_done * o.tick_s
                self.mocap.send_due(last_tick_v + min(tick_wall_s, max(0.0, clock() - last_tick_wall)) * o.speed)
                due_v = self.mocap.next_send_s()
                if due_v is not None:
                    wake = min(wake, last_tick_wall + (due_v - last_tick_v) / o.speed)
            for line in (self._inbound, self._outbound):
                r = line.next_release_s()
                if r is not None and r < wake:
                    wake = r
            timeout = wake - clock()
            ready = self._selector.select(timeout if timeout > 0.0 else 0.0)
        stats.wall_s = clock() - t_start
        return stats

    def _tick(self, now: float) -> None:
        dt = self.options.tick_s
        for sv in self.vehicles:
            if sv.failed is not None:
                continue
            try:
                sv.shim.step(dt, now)
            except EtasmcError as exc:      # one plant failing (e.g. diverged) leaves the others flying
                sv.failed = str(exc)
                _log.error("vehicle %d (sysid %d) stopped: %s", sv.instance, sv.sysid, exc)
                continue
            self._flush(sv, now)
        self._ticks_done += 1
        if self.mocap is not None:
            self.mocap.tick(self._ticks_done * dt, now, self._body_truths)
        self._write_truth()

    def _receive(self, sv: SimVehicle, now: float) -> None:
        while True:
            try:
                data, addr = sv.sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # e.g. ICMP port unreachable surfacing as ECONNREFUSED
                continue
            if self._impaired:
                release = sv.rx_link.release_time(now)
                if release is not None:
                    self._inbound.push(release, (sv, data, addr))
            else:
                self._deliver_in(sv, data, addr, now)

    def _deliver_in(self, sv: SimVehicle, data: bytes, addr: tuple[str, int], now: float) -> None:
        before = sv.shim.counters.rx_messages
        if sv.tlog is not None:
            sv.tlog.write_datagram(data, time.time())      # wall clock: as a ground station stamps
        sv.shim.receive(data, now)
        if sv.shim.counters.rx_messages > before and addr != sv.api_addr:
            sv.peers[addr] = now
        self._flush(sv, now)

    def _deliver_due(self, now: float) -> None:
        for sv, data, addr in self._inbound.pop_due(now):
            self._deliver_in(sv, data, addr, now)
        for sv, data, addr in self._outbound.pop_due(now):
            self._sendto(sv, data, addr)

    def _flush(self, sv: SimVehicle, now: float) -> None:
        out = sv.shim.drain()
        if not out:
            return
        if sv.tlog is not None:
            sv.tlog.write_datagram(b"".join(b for b, _ in out), time.time())   # one record per message
        every = _chunks([b for b, _ in out])
        heartbeats = [b for b, hb in out if hb]
        peers = sv.peers
        if peers:
            for addr, seen in list(peers.items()):
                if now - seen > PEER_TIMEOUT_S:
                    del peers[addr]
        dests = [sv.api_addr, *peers]
        for addr in dests:
            for chunk in every:
                self._send(sv, chunk, addr, now)
        if heartbeats and sv.gcs_addr not in peers and sv.gcs_addr != sv.api_addr:
            for chunk in _chunks(heartbeats):
                self._send(sv, chunk, sv.gcs_addr, now)

    def _send(self, sv: SimVehicle, data: bytes, addr: tuple[str, int], now: float) -> None:
        if self._impaired:
            release = sv.tx_link.release_time(now)
            if release is not None:
                self._outbound.push(release, (sv, data, addr))
            return
        self._sendto(sv, data, addr)

    def _sendto(self, sv: SimVehicle, data: bytes, addr: tuple[str, int]) -> None:
        try:
            sv.sock.sendto(data, addr)
        except OSError:
            sv.send_errors += 1


def _merge(counts) -> dict[str, int]:
    total: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            total[k] = total.get(k, 0) + v
    return dict(sorted(total.items()))


def _chunks(messages: list[bytes]) -> list[bytes]:
    """Pack whole messages into datagrams of at most MAX_DATAGRAM_BYTES."""
    out: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for m in messages:
        if cur and size + len(m) > MAX_DATAGRAM_BYTES:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(m)
        size += len(m)
    if cur:
        out.append(b"".join(cur))
    return out


def _float_or_none(x) -> float | None:
    return None if x is None else float(x)
