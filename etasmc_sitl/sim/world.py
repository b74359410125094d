"""The simulated world: the vehicles (plant + PX4 shim each) where the spawn file puts them, in the wind of the
wind table; what the ground station cannot know (the truth CSV, the wind response of the vehicles' loop); and
the records of it (each vehicle at the stop). No socket and no clock here: the transport and the pacing are
`transport.py` and `pacing.py`, the loop `server.py`.
"""

from __future__ import annotations

import logging
import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.impairment import Impairment
from etasmc_sitl.plant import make_vehicle
from etasmc_sitl.plant.identify import wind_response
from etasmc_sitl.plant.interface import Vehicle
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.plant.params import DEFAULT_VELOCITY_LOOP
from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
from etasmc_sitl.plant.wind import WindField, load_wind
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.tlog import TlogWriter
from etasmc_sitl.shim import GeoReference, Px4Shim
from etasmc_sitl.sim.config import SimOptions, SpawnFile, SpawnPoint

_log = logging.getLogger(__name__)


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
    """One instance: its shim (with the plant inside), and its link's ends (the transport's)."""

    instance: int
    shim: Px4Shim
    api_addr: tuple[str, int]           # where it sends everything: MAVSDK's udpin port
    gcs_addr: tuple[str, int]           # where its heartbeats also go
    spawn_ned_m: tuple[float, float, float]
    rx_link: Impairment
    tx_link: Impairment
    world_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # plant coordinates -> world NED
    sock: Any = None                    # its UDP socket (transport.py)
    peers: dict[tuple[str, int], float] = field(default_factory=dict)   # learned addr -> last wall s
    send_errors: int = 0
    failed: str | None = None           # why its plant stopped, if it did
    tlog: TlogWriter | None = None      # every packet it sent and received (--tlog-dir)
    log_dir: Path | None = None         # where its ULogs are

    @property
    def sysid(self) -> int:
        return self.shim.sysid

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def world_pos_ned_m(self, st: Any) -> tuple[float, float, float]:
        """The vehicle's true position in the common (world) NED frame."""
        return tuple(p + w for p, w in zip(st.pos_ned_m, self.world_offset_ned_m))


class World:
    """`world.open(now)` builds every vehicle (and its log directories); `close()` closes them."""

    def __init__(self, options: SimOptions) -> None:
        self.options = options
        self.vehicles: list[SimVehicle] = []
        self._tmp_log_root: Path | None = None      # the logs' directory when --log-dir is not given (removed)
        self._wind_response_record: dict | None = None

    def open(self, epoch_s: float) -> list[SimVehicle]:
        o = self.options
        spawn: SpawnFile = o.spawn_file()
        wind = load_wind_file(o)
        reference: GeoReference = spawn.reference
        if o.log_dir is None:
            self._tmp_log_root = Path(tempfile.mkdtemp(prefix="etasmc-sim-logs-"))
        log_root = o.log_dir if o.log_dir is not None else self._tmp_log_root
        for d in (log_root, o.tlog_dir):
            if d is not None:
                try:
                    Path(d).mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise ConfigError(f"cannot create directory {d}: {exc.strerror}") from None
        lat_s, jit_s = o.latency_ms / 1000.0, o.jitter_ms / 1000.0
        for i in range(o.vehicles):
            point = spawn.vehicle[i]
            vehicle = build_vehicle(o, i, point, wind)
            st0 = vehicle.state()
            world_offset = tuple(s - p for s, p in zip(point.ned_m, st0.pos_ned_m))
            log_dir = Path(log_root) / f"vehicle-{i + 1}"
            try:
                shim = Px4Shim(vehicle, sysid=i + 1, reference=reference, world_offset_ned_m=world_offset,
                               epoch_s=epoch_s, log_dir=log_dir, **({"params": dict(o.params)} if o.params else {}))
            except BaseException:
                vehicle.close()
                raise
            sv = SimVehicle(
                instance=i, shim=shim, api_addr=(o.host, o.base_port + i), gcs_addr=(o.host, o.gcs_port),
                spawn_ned_m=point.ned_m,
                rx_link=Impairment(o.loss, lat_s, jit_s, seed=(o.seed * 1_000_003 + 2 * i) & 0xFFFFFFFF),
                tx_link=Impairment(o.loss, lat_s, jit_s, seed=(o.seed * 1_000_003 + 2 * i + 1) & 0xFFFFFFFF),
                world_offset_ned_m=world_offset, log_dir=log_dir)
            self.vehicles.append(sv)
            if o.tlog_dir is not None:
                sv.tlog = TlogWriter(Path(o.tlog_dir) / f"vehicle-{sv.sysid}.tlog")
        return self.vehicles

    def close(self) -> None:
        for sv in self.vehicles:
            sv.shim.close()
            sv.shim.vehicle.close()
            if sv.tlog is not None:
                sv.tlog.close()
        if self._tmp_log_root is not None:
            shutil.rmtree(self._tmp_log_root, ignore_errors=True)
            self._tmp_log_root = None

    def body_truths(self):
        """Every vehicle's true pose for the mocap cameras (world NED, FRD attitude)."""
        from etasmc_sitl.sim.mocap import BodyTruth

        out = []
        for sv in self.vehicles:
            st = sv.shim.vehicle.state()
            out.append(BodyTruth(sv.sysid, sv.world_pos_ned_m(st), st.vel_ned_m_s, st.quat_wxyz, st.landed))
        return out

    def wind_response(self) -> dict | None:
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


class TruthWriter:
    """What the ground station cannot know: each vehicle's true state, the wind at it and the drag force it felt,
    in the common NED frame, one line per vehicle every 1/rate_hz of vehicle time (line-flushed). vehicle_time_s
    is the MAVLink clock (time since boot), as in the ground station's records; the names, units and frames are
    the data dictionary's (runlog.dictionary, docs/records.md): world NED, keyed on sysid (the simulator knows no
    followers: `fly` adds that column once the simulator has stopped)."""

    COLUMNS = tuple(c for c in dictionary.columns(dictionary.TRUTH) if c != "follower")

    def __init__(self, path: Path, rate_hz: float) -> None:
        self._fh = open(path, "w", buffering=1)
        self._fh.write(",".join(self.COLUMNS) + "\n")
        self._period_s = 1.0 / rate_hz
        self._next_s = 0.0

    def write(self, vehicles: list[SimVehicle]) -> None:
        if not vehicles:
            return
        t = vehicles[0].shim.time_since_boot_s()
        if t + 1e-9 < self._next_s:
            return
        self._next_s = t + self._period_s
        for sv in vehicles:
            if sv.failed is not None:
                continue
            st = sv.shim.vehicle.state()
            vals = [sv.shim.time_since_boot_s(st), sv.instance, sv.sysid, *sv.world_pos_ned_m(st), *st.vel_ned_m_s,
                    *st.wind_ned_m_s, *st.wind_force_ned_n]
            self._fh.write(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in vals)
                           + f",{sv.shim.mode.name}\n")

    def close(self) -> None:
        self._fh.close()


def vehicle_record(sv: SimVehicle) -> dict[str, Any]:
    """One vehicle at the stop: counts, where it is and what it was doing (landed and disarmed?), the commands
    it handled (the last 256, with their sender) and who sent it setpoints."""
    shim = sv.shim
    st = shim.vehicle.state()
    mass = getattr(shim.vehicle, "mass_kg", None)
    return {"instance": sv.instance, "sysid": sv.sysid, "setpoints": shim.counters.setpoints,
            "commands": shim.counters.commands, "armed": bool(st.armed), "landed": bool(st.landed),
            "mode": shim.mode.name, "position_ned_m": [round(float(x), 4) for x in st.pos_ned_m],
            "vehicle_time_s": round(shim.time_since_boot_s(st), 6), "failed": sv.failed,
            "nav_state": shim.commander.nav_state, "external_vision": shim.vision_mode,
            "vision_samples": shim.counters.vision_samples,
            "local_position_valid": shim.vision.local_position_valid(),
            # the airframe's mass (null for a model without one): with the truth's drag force, the
            # acceleration the wind put on it
            "mass_kg": None if mass is None or not math.isfinite(float(mass)) else float(mass),
            **shim.input_record()}


def merge_counts(counts) -> dict[str, int]:
    total: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            total[k] = total.get(k, 0) + v
    return dict(sorted(total.items()))
