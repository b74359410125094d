"""The simulator's configuration: options (validated) and the spawn file.

Spawn file (TOML), positions in the paper frame (x east, y north, z up, metres), heading as a
compass heading (0 north, 90 east); the optional [reference] table is where the paper frame's
origin sits on the globe (default: PX4 SITL's Zurich home):

    [reference]
    lat_deg = 47.397742
    lon_deg = 8.545594
    alt_amsl_m = 488.0

    [[vehicle]]
    x_m = 0.0
    y_m = 0.0
    z_m = 0.0          # optional, ground height
    heading_deg = 0.0  # optional

It must list at least as many vehicles as `--vehicles`; the first N are used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from etasmc_sitl import validate
from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import paper_to_ned
from etasmc_sitl.plant import AIRCRAFT as PLANT_AIRCRAFT
from etasmc_sitl.shim.geo import GeoReference

AIRCRAFT = (*PLANT_AIRCRAFT, "kinematic")
DEFAULT_SPACING_M = 2.0          # default spawn: a row along the paper frame's x (east)
MAX_VEHICLES = 200


@dataclass(frozen=True, slots=True)
class SpawnPoint:
    """One vehicle's start, paper frame."""

    x_m: float
    y_m: float
    z_m: float = 0.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        for name, v in (("x_m", self.x_m), ("y_m", self.y_m), ("z_m", self.z_m), ("heading_deg", self.heading_deg)):
            validate.finite(name, v)

    @property
    def ned_m(self) -> tuple[float, float, float]:
        n, e, d = paper_to_ned((self.x_m, self.y_m, self.z_m))
        return float(n) + 0.0, float(e) + 0.0, float(d) + 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.heading_deg)


@dataclass(frozen=True, slots=True)
class SpawnFile:
    vehicle: tuple[SpawnPoint, ...]
    reference: GeoReference = field(default_factory=GeoReference)

    def __post_init__(self) -> None:
        if not self.vehicle:
            raise ConfigError("a spawn file needs at least one [[vehicle]]")


def load_spawn(path: str | Path) -> SpawnFile:
    """Read a spawn file; every problem is a ConfigError naming the file and the key."""
    p = Path(path)
    data = read_toml(p)
    unknown = sorted(set(data) - {"vehicle", "reference"})
    if unknown:
        raise ConfigError(f"{p}: unknown key(s) {', '.join(map(repr, unknown))}; accepted: 'reference', 'vehicle'")
    raw = data.get("vehicle")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{p}: needs at least one [[vehicle]] table")
    points = tuple(build(SpawnPoint, v, str(p), f"vehicle.{i}") for i, v in enumerate(raw))
    reference = build(GeoReference, data["reference"], str(p), "reference") if "reference" in data else GeoReference()
    return SpawnFile(vehicle=points, reference=reference)


def default_spawn(n: int) -> SpawnFile:
    return SpawnFile(vehicle=tuple(SpawnPoint(x_m=DEFAULT_SPACING_M * i, y_m=0.0) for i in range(n)))


def _port(name: str, value: int) -> int:
    return validate.integer(name, value, 1024, 65535)


@dataclass(frozen=True, slots=True)
class SimOptions:
    """Everything `etasmc-sitl sim` takes. Ports: instance i sends to `base_port + i` (MAVSDK's
    `udpin://0.0.0.0:<base_port + i>`), receives on its own `vehicle_port_base + i` (PX4 SITL's
    14580 + i), and sends heartbeats to `gcs_port` too."""

    vehicles: int
    aircraft: str = "qav250"
    wind: Path | None = None
    spawn: Path | None = None
    speed: float = 1.0                 # vehicle seconds per wall second; math.inf = as fast as possible
    loss: float = 0.0                  # probability a datagram is dropped, each direction
    latency_ms: float = 0.0            # one-way, each direction (wall clock: it is the network's)
    jitter_ms: float = 0.0             # uniform +-, order preserved
    base_port: int = 14540
    gcs_port: int = 14550
    vehicle_port_base: int | None = None   # default base_port + 40 (PX4: 14580)
    host: str = "127.0.0.1"
    seed: int = 0
    tick_s: float = 0.01               # commander / telemetry tick, vehicle time
    duration_s: float | None = None    # stop after this much vehicle time (None: run until signalled)
    truth: Path | None = None          # ground-truth CSV (per vehicle: state, wind, drag force), or None
    truth_rate_hz: float = 20.0        # its rows per second of vehicle time
    home: GeoReference | None = None   # overrides the spawn file's [reference] (default PX4's Zurich)

    def __post_init__(self) -> None:
        validate.integer("--vehicles", self.vehicles, 1, MAX_VEHICLES)
        validate.choice("--aircraft", self.aircraft, AIRCRAFT)
        if not validate.number("--speed", self.speed) > 0.0:      # math.inf = 'max'; NaN is not > 0
            raise ConfigError(f"--speed = {self.speed!r}: expected a number > 0 (or 'max')")
        validate.in_range("--loss", self.loss, 0.0, 1.0, lo_open=False, hi_open=True)
        validate.in_range("--latency-ms", self.latency_ms, 0.0, 10_000.0, lo_open=False, hi_open=False)
        validate.in_range("--jitter-ms", self.jitter_ms, 0.0, 10_000.0, lo_open=False, hi_open=False)
        validate.in_range("tick_s", self.tick_s, 1e-4, 0.1, lo_open=False, hi_open=False)
        if self.duration_s is not None:
            validate.positive("--duration", self.duration_s)
        validate.positive("truth_rate_hz", self.truth_rate_hz)
        if self.aircraft == "kinematic" and self.wind is not None:
            raise ConfigError("--wind needs a physical aircraft (qav250 or F450); the kinematic stand-in has no drag")
        _port("--base-port", self.base_port)
        _port("--gcs-port", self.gcs_port)
        _port("--vehicle-port-base", self.local_port_base)
        n = self.vehicles
        if self.base_port + n - 1 > 65535 or self.local_port_base + n - 1 > 65535:
            raise ConfigError(f"ports run past 65535 with {n} vehicles from {self.base_port}/{self.local_port_base}")
        api = set(range(self.base_port, self.base_port + n))
        local = set(range(self.local_port_base, self.local_port_base + n))
        if api & local:
            raise ConfigError(
                f"vehicle ports {self.local_port_base}..{self.local_port_base + n - 1} overlap the API ports "
                f"{self.base_port}..{self.base_port + n - 1}; set --vehicle-port-base")
        if self.gcs_port in api | local:
            raise ConfigError(f"--gcs-port {self.gcs_port} collides with a vehicle port")

    @property
    def local_port_base(self) -> int:
        return self.vehicle_port_base if self.vehicle_port_base is not None else self.base_port + 40

    def spawn_file(self) -> SpawnFile:
        if self.spawn is None:
            sf = default_spawn(self.vehicles)
        else:
            sf = load_spawn(self.spawn)
            if len(sf.vehicle) < self.vehicles:
                raise ConfigError(f"{self.spawn}: lists {len(sf.vehicle)} vehicle(s), --vehicles asks for {self.vehicles}")
        if self.home is not None:
            sf = SpawnFile(vehicle=sf.vehicle, reference=self.home)
        return sf
