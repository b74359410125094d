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

import dataclasses
import enum
import ipaddress
import math
from dataclasses import dataclass, field
from pathlib import Path

from etasmc_sitl import validate
from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import MocapFrame, paper_to_ned
from etasmc_sitl.plant import AIRCRAFT as PLANT_AIRCRAFT
from etasmc_sitl.plant import DEFAULT_VELOCITY_LOOP, VELOCITY_LOOPS
from etasmc_sitl.plant.kinematic import PARAM_NAMES as KINEMATIC_PARAM_NAMES
from etasmc_sitl.plant.params import velocity_loop_params
from etasmc_sitl.shim.geo import GeoReference

AIRCRAFT = (*PLANT_AIRCRAFT, "kinematic")
DEFAULT_SPACING_M = 2.0          # default spawn: a row along the paper frame's x (east)
MAX_VEHICLES = 200
DEFAULT_MOCAP_GROUP = "239.255.42.99"      # Motive's default multicast group
MOCAP_BODY_PREFIX = "uav"                  # rigid body of sysid i: "uav{i}"


class Transmission(enum.Enum):
    """Where the NatNet server sends frames (`etasmc_sitl.sim.mocap` states the rule).

    MULTICAST and UNICAST are Motive's two transmission types (a server setting that its NAT_SERVERINFO
    reports; a client must be set to match). BOTH, the simulator's default, reports multicast and also
    unicasts to every client that sends NAT_KEEPALIVE, which is what a NatNet client in unicast mode does."""

    BOTH = "both"
    MULTICAST = "multicast"
    UNICAST = "unicast"


TRANSMISSIONS = tuple(t.value for t in Transmission)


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


def check_params(params: tuple[tuple[str, float], ...]) -> None:
    """Initial parameter values: each name once, each value finite (the vehicle checks names and ranges)."""
    names = [name for name, _ in params]
    for name, value in params:
        if not name or names.count(name) > 1:
            raise ConfigError(f"--param {name!r}: every parameter once, by its PX4 name")
        validate.finite(f"--param {name}", value)


def initial_params(aircraft: str, velocity_loop: str | None,
                   params: tuple[tuple[str, float], ...] = ()) -> tuple[tuple[str, float], ...]:
    """Every vehicle's initial parameters: the velocity-loop profile's values (`etasmc_sitl.plant.VELOCITY_LOOPS`;
    None: none, the vehicles keep their defaults, the profile `DEFAULT_VELOCITY_LOOP`), then `params` (--param),
    each of which wins over the profile's value, as a PX4 airframe file's `param set-default` lines and a
    later `param set`. The kinematic stand-in has no velocity loop: of a profile it takes the position
    gains it has (MPC_XY_P, MPC_Z_P). An unknown profile is a ConfigError naming the accepted ones."""
    check_params(params)
    validate.choice("--aircraft", aircraft, AIRCRAFT)
    if velocity_loop is None:
        return tuple(params)
    profile = dict(velocity_loop_params(validate.choice("--velocity-loop", velocity_loop, VELOCITY_LOOPS)))
    if aircraft == "kinematic":
        profile = {k: v for k, v in profile.items() if k in KINEMATIC_PARAM_NAMES}
    explicit = dict(params)
    return tuple((k, float(v)) for k, v in profile.items() if k not in explicit) + tuple(params)


def _port(name: str, value: int) -> int:
    return validate.integer(name, value, 1024, 65535)


@dataclass(frozen=True, slots=True)
class Dropout:
    """A scheduled loss of one rigid body: untracked from vehicle time `start_s` for `duration_s` seconds,
    or, with `after_takeoff`, from `start_s` after the vehicle first left the ground (a phase a test can
    count on, whatever the connection took)."""

    sysid: int
    start_s: float
    duration_s: float
    after_takeoff: bool = False

    def __post_init__(self) -> None:
        validate.integer("--mocap-dropout body", self.sysid, 1, MAX_VEHICLES)
        validate.positive("--mocap-dropout start", self.start_s, allow_zero=True)
        validate.positive("--mocap-dropout duration", self.duration_s)

    @property
    def body(self) -> str:
        return f"{MOCAP_BODY_PREFIX}{self.sysid}"

    def covers(self, t_s: float, airborne_since_s: float | None = None) -> bool:
        """Is the body untracked at vehicle time `t_s`? (`airborne_since_s`: when the vehicle first left
        the ground, None while it has not.)"""
        if self.after_takeoff:
            if airborne_since_s is None:
                return False
            t_s -= airborne_since_s
        return self.start_s <= t_s < self.start_s + self.duration_s


def parse_dropout(text: str) -> Dropout:
    """`BODY:START_S:DURATION_S`, BODY `uav{sysid}` or the sysid: `uav2:3.0:1.5`, `2:3:1.5`; START_S as
    `takeoff+S`: S seconds after the vehicle first left the ground (`uav2:takeoff+5:30`)."""
    what = (f"--mocap-dropout = {text!r}: expected BODY:START_S:DURATION_S with BODY {MOCAP_BODY_PREFIX}N or N "
            "(a sysid), START_S >= 0 (vehicle time, or takeoff+S: S after it left the ground) and DURATION_S > 0 "
            "seconds, e.g. uav2:3.0:1.5 or uav2:takeoff+5:30")
    parts = text.strip().split(":")
    after = False
    if len(parts) == 3 and parts[1].strip().lower().startswith("takeoff+"):
        after, parts[1] = True, parts[1].strip()[len("takeoff+"):]
    if len(parts) != 3:
        raise ConfigError(what)
    body = parts[0].strip()
    if body.lower().startswith(MOCAP_BODY_PREFIX):
        body = body[len(MOCAP_BODY_PREFIX):]
    try:
        return Dropout(sysid=int(body), start_s=float(parts[1]), duration_s=float(parts[2]), after_takeoff=after)
    except (ValueError, ConfigError):
        raise ConfigError(what) from None


def _ipv4(name: str, value: str) -> ipaddress.IPv4Address:
    try:
        return ipaddress.IPv4Address(value)
    except (ipaddress.AddressValueError, ValueError):
        raise ConfigError(f"{name} = {value!r}: expected a dotted IPv4 address") from None


@dataclass(frozen=True, slots=True)
class MocapOptions:
    """The simulator's motion-capture server (`etasmc_sitl.sim.mocap`): NatNet commands on `port`, frames to
    the multicast `group` on `data_port` (default port + 1), sent from `interface`, and/or to each unicast
    client (`transmission`, a `Transmission` value); one rigid body per vehicle. `origin_m`/`yaw_deg` place
    the room frame in the paper frame (frames.MocapFrame). Impairments are in vehicle time: Gaussian
    position noise, a latency between exposure and sending, scheduled dropouts and a per-frame probability
    that a body goes untracked."""

    port: int
    data_port: int | None = None
    group: str = DEFAULT_MOCAP_GROUP
    interface: str = "127.0.0.1"
    rate_hz: float = 100.0
    noise_m: float = 0.0               # standard deviation of each position coordinate, metres
    latency_ms: float = 0.0            # exposure -> sending, ms of vehicle time
    dropouts: tuple[Dropout, ...] = ()
    dropout_rate: float = 0.0          # probability that a body is untracked in one frame
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    transmission: str = Transmission.BOTH.value

    def __post_init__(self) -> None:
        validate.choice("--mocap-transmission", self.transmission, TRANSMISSIONS)
        _port("--mocap-port", self.port)
        _port("--mocap-data-port", self.data_port_resolved)
        if self.data_port_resolved == self.port:
            raise ConfigError(f"--mocap-data-port = {self.data_port}: must differ from --mocap-port")
        if not _ipv4("--mocap-group", self.group).is_multicast:
            raise ConfigError(f"--mocap-group = {self.group!r}: expected an IPv4 multicast address "
                              "(224.0.0.0 to 239.255.255.255), e.g. 239.255.42.99")
        _ipv4("--mocap-interface", self.interface)
        validate.in_range("--mocap-rate-hz", self.rate_hz, 1.0, 1000.0, lo_open=False, hi_open=False)
        validate.in_range("--mocap-noise-m", self.noise_m, 0.0, 10.0, lo_open=False, hi_open=False)
        validate.in_range("--mocap-latency-ms", self.latency_ms, 0.0, 10_000.0, lo_open=False, hi_open=False)
        validate.in_range("--mocap-dropout-rate", self.dropout_rate, 0.0, 1.0, lo_open=False, hi_open=True)
        if len(self.origin_m) != 3:
            raise ConfigError(f"--mocap-origin = {self.origin_m!r}: expected X,Y,Z")
        for axis, v in zip("XYZ", self.origin_m):
            validate.finite(f"--mocap-origin {axis}", v)
        validate.finite("--mocap-yaw-deg", self.yaw_deg)

    @property
    def data_port_resolved(self) -> int:
        return self.data_port if self.data_port is not None else self.port + 1

    @property
    def frame(self) -> MocapFrame:
        return MocapFrame(origin_m=tuple(float(v) for v in self.origin_m), yaw_deg=float(self.yaw_deg))

    def to_argv(self) -> list[str]:
        """The `etasmc-sitl sim` flags of this server (the defaults left out); `SimOptions.to_argv` uses it."""
        out = ["--mocap-port", str(self.port)]
        default = _Defaults(MocapOptions)
        for flag, key in _MOCAP_ARGV:
            value = getattr(self, key)
            if value != getattr(default, key):
                out += [flag, value if isinstance(value, str) else repr(value)]
        for d in self.dropouts:
            start = f"takeoff+{d.start_s!r}" if d.after_takeoff else repr(d.start_s)
            out += ["--mocap-dropout", f"{d.sysid}:{start}:{d.duration_s!r}"]
        if self.origin_m != default.origin_m:
            out += ["--mocap-origin", ",".join(repr(float(v)) for v in self.origin_m)]
        return out


_MOCAP_ARGV = (("--mocap-data-port", "data_port"), ("--mocap-group", "group"), ("--mocap-interface", "interface"),
               ("--mocap-rate-hz", "rate_hz"), ("--mocap-noise-m", "noise_m"), ("--mocap-latency-ms", "latency_ms"),
               ("--mocap-dropout-rate", "dropout_rate"), ("--mocap-yaw-deg", "yaw_deg"),
               ("--mocap-transmission", "transmission"))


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
    latency_ms: float = 0.0            # one-way, each direction (wall clock: the network's; in lockstep vehicle time)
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
    mocap: MocapOptions | None = None  # the NatNet motion-capture server, or None (off)
    # every vehicle's initial PX4 parameter values (--param; the CLI puts --velocity-loop's in first:
    # `initial_params`)
    params: tuple[tuple[str, float], ...] = ()
    tlog_dir: Path | None = None       # DIR/vehicle-{sysid}.tlog: every datagram each vehicle sent and got
    log_dir: Path | None = None        # DIR/vehicle-{sysid}/: its ULogs (None: a temporary directory)
    # lockstep (etasmc_sitl.lockstep): vehicle time waits for this many participants' grants; the side channel's
    # port (0: any free one, in the ready record); a participant silent this long (wall s) is left behind
    lockstep: bool = False
    lockstep_participants: int = 1
    lockstep_port: int = 0
    lockstep_silence_s: float = 5.0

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
        check_params(self.params)
        if self.lockstep:
            validate.integer("--lockstep participants", self.lockstep_participants, 1, MAX_VEHICLES + 1)
            if self.lockstep_port:
                _port("--lockstep-port", self.lockstep_port)
            validate.in_range("--lockstep-silence-s", self.lockstep_silence_s, 0.1, 600.0, lo_open=False,
                              hi_open=False)
        for flag, d in (("--tlog-dir", self.tlog_dir), ("--log-dir", self.log_dir)):
            if d is not None and Path(d).exists() and not Path(d).is_dir():
                raise ConfigError(f"{flag} {d}: exists and is not a directory; accepted a directory (created "
                                  "if missing)")
        if self.mocap is not None:
            m = self.mocap
            taken = api | local | {self.gcs_port}
            for flag, port in (("--mocap-port", m.port), ("--mocap-data-port", m.data_port_resolved)):
                if port in taken:
                    raise ConfigError(f"{flag} {port} collides with a vehicle port or --gcs-port")
            for d in m.dropouts:
                if d.sysid > n:
                    raise ConfigError(f"--mocap-dropout {d.body}: no such body with {n} vehicle(s); "
                                      f"accepted {MOCAP_BODY_PREFIX}1..{MOCAP_BODY_PREFIX}{n}")

    def to_argv(self, *, ports: bool = True) -> list[str]:
        """The `etasmc-sitl sim` flags that give exactly these options (the defaults left out): the one bridge
        from a program that starts the simulator (`fly`) to its command line; `sim.cli.options_from_args` reads
        them back to an equal SimOptions (tests/sim/test_sim_cli.py). `ports=False` leaves out --vehicles,
        --base-port, --gcs-port and --vehicle-port-base, for a starter that picks its free block of ports when it
        starts the process (fleet/simproc.py). Options without a flag (tick_s, truth_rate_hz) must keep their defaults."""
        default = _Defaults(SimOptions)      # not an instance: the defaults need not make a valid fleet of this size
        for key in ("tick_s", "truth_rate_hz"):
            if getattr(self, key) != getattr(default, key):
                raise ConfigError(f"{key} = {getattr(self, key)!r}: the simulator's command line has no flag for it")
        out = ["--vehicles", str(self.vehicles), "--base-port", str(self.base_port),
               "--gcs-port", str(self.gcs_port)] if ports else []
        for flag, key in _SIM_ARGV:
            value = getattr(self, key)
            if value is None or value == getattr(default, key) or (key == "vehicle_port_base" and not ports):
                continue
            out += [flag, "max" if value == math.inf else value if isinstance(value, str) else
                    str(value) if isinstance(value, (int, Path)) else repr(value)]
        if self.home is not None:
            out += ["--home", f"{self.home.lat_deg!r},{self.home.lon_deg!r},{self.home.alt_amsl_m!r}"]
        for name, value in self.params:
            out += ["--param", f"{name}={float(value)!r}"]
        if self.lockstep:
            out += ["--lockstep", str(self.lockstep_participants)]
            if self.lockstep_port:
                out += ["--lockstep-port", str(self.lockstep_port)]
            if self.lockstep_silence_s != default.lockstep_silence_s:
                out += ["--lockstep-silence-s", repr(float(self.lockstep_silence_s))]
        if self.mocap is not None:
            out += self.mocap.to_argv()
        return out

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


# SimOptions fields with a flag of their own that takes the value as it is
_SIM_ARGV = (("--aircraft", "aircraft"), ("--wind", "wind"), ("--spawn", "spawn"), ("--speed", "speed"),
             ("--loss", "loss"), ("--latency-ms", "latency_ms"), ("--jitter-ms", "jitter_ms"),
             ("--vehicle-port-base", "vehicle_port_base"), ("--host", "host"), ("--seed", "seed"),
             ("--duration", "duration_s"), ("--truth", "truth"), ("--tlog-dir", "tlog_dir"), ("--log-dir", "log_dir"))


class _Defaults:
    """A dataclass's field defaults as attributes (`to_argv` leaves out what equals them)."""

    def __init__(self, cls: type) -> None:
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                setattr(self, f.name, f.default)

