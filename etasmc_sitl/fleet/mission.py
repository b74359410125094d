"""Mission files of the flight experiment: TOML -> frozen, self-validating dataclasses.

A mission says which vehicles fly (one per follower), the graph and offsets, the law's rate and the
parameters of the registry's algorithms (a table each), the virtual leader's sequence, the simulator's
set-up for SITL runs (airframe, wind table, spawn points), and the safety limits. Positions are in the paper frame
(x east, y north, z up, metres); `etasmc_sitl.frames` converts at the MAVLink boundary.
See missions/paper_experiment.toml.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etasmc_sitl.config import build, dump_toml, read_toml, to_plain
from etasmc_sitl.validate import array, choice, in_range, integer, positive
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import MocapFrame
from etasmc_sitl.laws import registry
from etasmc_sitl.numerics.scenario import CommunicationSpec, GraphSpec

FRAME_MODES = ("home_offsets", "shared_local")
SEQUENCE_MODES = ("auto", "offboard")
POSITION_SOURCES = ("px4", "mocap")
FORWARD_KINDS = ("vision_position_estimate", "odometry", "none")
MOCAP_TYPES = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "vrpn", "nokov", "fzmotion")


@dataclass(frozen=True)
class FormationSpec:
    delta: list[list[float]]            # desired deviation: in formation x_i = x0 - delta_i

    def __post_init__(self) -> None:
        array("delta", self.delta, (None, 3))


@dataclass(frozen=True)
class SequenceSpec:
    """Take off to `takeoff_alt_m`, start the law with the leader hovering at `leader_start` for
    `form_up_s`, then the leader moves in a straight line to `leader_end` at `leader_speed_m_s`, hovers
    `hover_s`, and every vehicle lands.

    `takeoff` / `landing`: "auto" uses PX4's Takeoff and Land modes; "offboard" flies them as offboard
    velocity setpoints (climb at `climb_m_s` from the ground in OFFBOARD, descend at `descent_m_s` until PX4's
    land detector reports landed and it disarms), for indoor flight where a mode that needs more than a
    local position is not wanted (docs/mocap.md)."""

    takeoff_alt_m: float = 0.5
    takeoff: str = "auto"
    landing: str = "auto"
    climb_m_s: float = 0.5
    descent_m_s: float = 0.3
    form_up_s: float = 8.0
    leader_start: list[float] = field(default_factory=lambda: [-2.5, 0.0, 0.5])
    leader_end: list[float] = field(default_factory=lambda: [1.5, 0.0, 0.5])
    leader_speed_m_s: float = 2.0
    leader_accel_m_s2: float = 1.0      # the leader's speed ramps up and down at this rate (a real path has one)
    hover_s: float = 6.0

    def __post_init__(self) -> None:
        positive("takeoff_alt_m", self.takeoff_alt_m)
        positive("form_up_s", self.form_up_s, allow_zero=True)
        a = array("leader_start", self.leader_start, (3,))
        b = array("leader_end", self.leader_end, (3,))
        positive("leader_speed_m_s", self.leader_speed_m_s)
        positive("leader_accel_m_s2", self.leader_accel_m_s2)
        positive("hover_s", self.hover_s, allow_zero=True)
        choice("takeoff", self.takeoff, SEQUENCE_MODES)
        choice("landing", self.landing, SEQUENCE_MODES)
        in_range("climb_m_s", self.climb_m_s, 0.0, 3.0, hi_open=False)
        in_range("descent_m_s", self.descent_m_s, 0.0, 1.5, hi_open=False)
        if a[2] <= 0 or b[2] <= 0:
            raise ConfigError(f"leader_start / leader_end: heights {a[2]}, {b[2]} must be > 0 (z is up)")

    @property
    def move_distance_m(self) -> float:
        return float(np.linalg.norm(np.subtract(self.leader_end, self.leader_start)))

    @property
    def move_s(self) -> float:
        """Duration of the move: a trapezoidal speed profile (triangular when the distance is short)."""
        d, v, a = self.move_distance_m, self.leader_speed_m_s, self.leader_accel_m_s2
        if d <= v * v / a:
            return 2.0 * float(np.sqrt(d / a))
        return d / v + v / a

    @property
    def law_duration_s(self) -> float:
        return self.form_up_s + self.move_s + self.hover_s


@dataclass(frozen=True)
class LawSpec:
    rate_hz: float = 20.0               # law ticks per second of vehicle time

    def __post_init__(self) -> None:
        v = positive("rate_hz", self.rate_hz)
        if v > 200:
            raise ConfigError(f"rate_hz = {self.rate_hz!r}: at most 200 (MAVLink telemetry rates)")


@dataclass(frozen=True)
class SimMocapSpec:
    """The simulator's motion-capture server (OptiTrack NatNet, read by the `motioncapture` library), used in
    SITL when `[positions] source = "mocap"`: `rate_hz` frames per simulated second, Gaussian position noise
    `noise_m` (standard deviation), `latency_ms` from exposure to sending, and `dropouts`: rows
    [body, start_s, duration_s] of simulated time during which that body is untracked (occluded markers);
    start_s may be "takeoff+S": S seconds after that vehicle left the ground."""

    rate_hz: float = 100.0
    noise_m: float = 0.0
    latency_ms: float = 0.0
    dropouts: list[list] = field(default_factory=list)

    def __post_init__(self) -> None:
        in_range("rate_hz", self.rate_hz, 1.0, 1000.0, lo_open=False, hi_open=False)
        positive("noise_m", self.noise_m, allow_zero=True)
        positive("latency_ms", self.latency_ms, allow_zero=True)
        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool)

        def start(v) -> bool:
            if isinstance(v, str) and v.lower().startswith("takeoff+"):
                try:
                    v = float(v[len("takeoff+"):])
                except ValueError:
                    return False
            return number(v) and v >= 0

        for row in self.dropouts:
            if not (isinstance(row, list) and len(row) == 3 and isinstance(row[0], str) and row[0]
                    and start(row[1]) and number(row[2]) and row[2] > 0):
                raise ConfigError(f"dropouts row {row!r}: expected [body name, start_s >= 0 or \"takeoff+S\", "
                                  "duration_s > 0], e.g. [\"uav2\", 12.0, 1.5] or [\"uav2\", \"takeoff+5\", 30]")


@dataclass(frozen=True)
class SimSpec:
    """How `fly` starts the simulator when no --connect is given (paths relative to the mission file).

    `velocity_loop` names the vehicles' position/velocity-loop gain profile (`etasmc_sitl.plant.VELOCITY_LOOPS`):
    "px4_default", a stock PX4 QAV250 (the missions meant to carry to real vehicles), or "stiff", this
    project's stiffer tuning and the default when the mission names none. `params` set single parameters
    on top of it (a `params` entry wins over the profile's value). With --connect neither applies: a real
    vehicle flies its own parameters."""

    aircraft: str = "qav250"
    velocity_loop: str = "stiff"        # = etasmc_sitl.plant.DEFAULT_VELOCITY_LOOP (tests/fleet/test_mission_velocity_loop.py)
    wind: str = ""                      # wind table file, "" = calm
    spawn: list[list[float]] = field(default_factory=list)   # ground positions (x, y) per follower, paper frame
    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0                       # the simulator's seed: link impairment draws, turbulence
    params: dict[str, float] = field(default_factory=dict)   # every vehicle's PX4 parameters at boot (--param)
    mocap: SimMocapSpec = field(default_factory=SimMocapSpec)
    # lockstep: a ground station silent this long (wall s) while the simulator waits for it is left behind (the
    # simulator runs in real time from then on, and PX4's offboard-loss failsafe acts: docs/sim.md)
    lockstep_silence_s: float = 5.0
    # where the simulator sends the GCS link (QGroundControl, MAVProxy); 0: base + 10 with --base-port, else
    # base + 90. It need not be free: a ground station listening there is what it is for
    gcs_port: int = 0
    # the ground station's compute latency, a model: each law event's setpoint is handed to MAVSDK this long after
    # its tick's sample (ms of the ground station's clock: vehicle time in lockstep, where the ground station's own
    # latency is zero; in real time on top of it). Not applied with --connect
    compute_delay_ms: float = 0.0

    def __post_init__(self) -> None:
        from etasmc_sitl.sim.config import VELOCITY_LOOPS    # the simulator's names (fleet imports no plant)

        choice("velocity_loop", self.velocity_loop, VELOCITY_LOOPS)
        integer("seed", self.seed, 0, 2**31 - 1)
        if not isinstance(self.params, dict) or not all(
                isinstance(k, str) and k and isinstance(v, (int, float)) and not isinstance(v, bool)
                for k, v in self.params.items()):
            raise ConfigError(f"params = {self.params!r}: expected a table of PX4 parameter names to numbers, "
                              "e.g. {{ EKF2_GPS_CTRL = 0 }}")
        if self.spawn:
            array("spawn", self.spawn, (None, 2))
        if not 0 <= float(self.loss) < 1:
            raise ConfigError(f"loss = {self.loss!r}: expected a probability in [0, 1)")
        positive("latency_ms", self.latency_ms, allow_zero=True)
        positive("jitter_ms", self.jitter_ms, allow_zero=True)
        if integer("gcs_port", self.gcs_port, lo=0, hi=65535) and self.gcs_port < 1024:
            raise ConfigError(f"gcs_port = {self.gcs_port}: expected 0 (the default: base + 10 or + 90) or a UDP "
                              "port in [1024, 65535]")
        in_range("lockstep_silence_s", self.lockstep_silence_s, 0.1, 600.0, lo_open=False, hi_open=False)
        in_range("compute_delay_ms", self.compute_delay_ms, 0.0, 1000.0, lo_open=False, hi_open=False)


@dataclass(frozen=True)
class MocapSpec:
    """The motion-capture system the ground station reads (the paper's Vicon room), through the client library
    `motioncapture` (libmotioncapture: `type` is its backend name). In SITL `hostname` may stay "": the
    simulator's own mocap server is used. `bodies` name each follower's rigid body (default: uav1, uav2, ...
    by system id). The room frame is z up with its origin at `origin_m` of the paper frame and its x axis
    `yaw_deg` from the paper frame's (frames.MocapFrame). Each body's pose is forwarded to its vehicle's PX4
    as external vision (`forward`: MAVSDK's Mocap plugin, VISION_POSITION_ESTIMATE or ODOMETRY, at
    `forward_rate_hz` of wall time; "none" when PX4 gets its position another way); a body unseen for
    `lost_timeout_s` is lost: its forwarding stops (PX4 then fails over, as with a real occlusion).
    `port` (0: the backend's default) and `interface_ip` ("": the backend's default) are passed to the
    backends that take them (optitrack: the NatNet command port and the local interface that joins
    Motive's multicast group). In SITL `fly` replaces type, hostname, port and interface by the simulator's
    NatNet server; with --connect they are the real system's."""

    type: str = "vicon"
    hostname: str = ""
    port: int = 0
    interface_ip: str = ""
    bodies: list[str] = field(default_factory=list)
    origin_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_deg: float = 0.0
    forward: str = "vision_position_estimate"
    forward_rate_hz: float = 50.0
    lost_timeout_s: float = 0.2
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.type not in MOCAP_TYPES:
            raise ConfigError(f"type = {self.type!r}: expected a motioncapture backend's name: "
                              f"{', '.join(MOCAP_TYPES)}")
        if not isinstance(self.hostname, str):
            raise ConfigError(f"hostname = {self.hostname!r}: expected a host name or address")
        if not isinstance(self.interface_ip, str):
            raise ConfigError(f"interface_ip = {self.interface_ip!r}: expected this machine's address on the mocap "
                              "network, or \"\" for the backend's default")
        integer("port", self.port, 0, 65535)
        if not isinstance(self.bodies, list) or not all(isinstance(b, str) and b for b in self.bodies) \
                or len(set(self.bodies)) != len(self.bodies):
            raise ConfigError(f"bodies = {self.bodies!r}: expected distinct rigid-body names, one per follower")
        array("origin_m", self.origin_m, (3,))
        in_range("yaw_deg", self.yaw_deg, -360.0, 360.0, lo_open=False, hi_open=False)
        choice("forward", self.forward, FORWARD_KINDS)
        in_range("forward_rate_hz", self.forward_rate_hz, 1.0, 200.0, lo_open=False, hi_open=False)
        in_range("lost_timeout_s", self.lost_timeout_s, 0.0, 5.0, hi_open=False)
        in_range("connect_timeout_s", self.connect_timeout_s, 0.0, 120.0, hi_open=False)

    def client_config(self) -> dict[str, str]:
        """The backend's configuration, as `motioncapture.connect` takes it (strings)."""
        cfg = {"hostname": self.hostname} if self.hostname else {}
        if self.port:
            cfg["port_command" if self.type.startswith("optitrack") else "port"] = str(self.port)
        if self.interface_ip:
            cfg["interface_ip"] = self.interface_ip
        return cfg

    def body(self, follower: int, sysid: int) -> str:
        """Follower i's (0-based) rigid-body name."""
        return self.bodies[follower] if self.bodies else f"uav{sysid}"

    @property
    def frame(self) -> MocapFrame:
        return MocapFrame(tuple(float(v) for v in self.origin_m), float(self.yaw_deg))


@dataclass(frozen=True)
class PositionsSpec:
    """Where the law's positions come from: "px4", each vehicle's own telemetry (ODOMETRY, on its clock), or
    "mocap", the motion-capture system read by the ground station (on the mocap system's clock)."""

    source: str = "px4"
    mocap: MocapSpec = field(default_factory=MocapSpec)

    def __post_init__(self) -> None:
        choice("source", self.source, POSITION_SOURCES)


@dataclass(frozen=True)
class FrameSpec:
    """How vehicles' local NED frames are put into one frame (the paper frame).

    "home_offsets": each vehicle's local frame starts at its own home (PX4 SITL, GPS vehicles); the
    offset of each is its home's position relative to the paper frame's origin on the globe. That
    origin must be stated, one of two ways (nothing is assumed: a wrong origin is a flyaway):
      - `reference_lat_deg`, `reference_lon_deg`, `reference_alt_m`: the origin itself (for SITL,
        the simulator is started with it);
      - `reference_follower = k`: the origin is placed so that follower k's home is its slot at the
        leader's start (`leader_start - delta_k`, on the ground): put that vehicle on its mark.
    "shared_local": all local frames are already one frame (motion capture, as in the paper's Vicon
    experiment); no reference is used.
    """

    mode: str = "home_offsets"
    reference_lat_deg: float | None = None
    reference_lon_deg: float | None = None
    reference_alt_m: float | None = None
    reference_follower: int = 0

    def __post_init__(self) -> None:
        choice("mode", self.mode, FRAME_MODES)
        names = ("reference_lat_deg", "reference_lon_deg", "reference_alt_m")
        given = [n for n in names if getattr(self, n) is not None]
        k = integer("reference_follower", self.reference_follower, 0)
        if self.mode == "shared_local":
            if given or k:
                raise ConfigError("mode = 'shared_local' uses no reference point: remove "
                                  + ", ".join(given + (["reference_follower"] if k else [])))
            return
        if k and given:
            raise ConfigError("give either reference_lat_deg, reference_lon_deg, reference_alt_m or "
                              "reference_follower, not both")
        if not k and len(given) != 3:
            missing = [n for n in names if n not in given]
            raise ConfigError("mode = 'home_offsets' needs the paper frame's origin stated: missing "
                              + ", ".join(missing) + " (or reference_follower = k: follower k's home is its slot "
                              "at the leader's start)")
        if given:
            in_range("reference_lat_deg", self.reference_lat_deg, -90.0, 90.0)
            in_range("reference_lon_deg", self.reference_lon_deg, -180.0, 180.0, lo_open=False, hi_open=False)
            in_range("reference_alt_m", self.reference_alt_m, -500.0, 9000.0)

    @property
    def reference(self) -> tuple[float, float, float] | None:
        """(lat, lon, alt AMSL) of the paper frame's origin when stated explicitly, else None."""
        if self.reference_lat_deg is None:
            return None
        return float(self.reference_lat_deg), float(self.reference_lon_deg), float(self.reference_alt_m)


TAKEOVER_POLICIES = ("hold", "continue")


def _bounded(name: str, value: float, hi: float, *, allow_zero: bool = False) -> float:
    """A finite number > 0 (>= 0 with allow_zero) and at most `hi`: every safety number has an upper bound."""
    v = positive(name, value, allow_zero=allow_zero)
    if v > hi:
        raise ConfigError(f"{name} = {value!r}: at most {hi:g} accepted")
    return v


@dataclass(frozen=True)
class SafetySpec:
    """Deadlines, limits and what the flight does when something goes wrong. Every number has an upper
    bound (a limit of 1e9 is no limit). Times are vehicle seconds unless they say wall."""

    connect_timeout_s: float = 30.0       # wall: every vehicle discovered and healthy
    takeoff_timeout_s: float = 30.0       # every vehicle in the air at 90 % of the take-off altitude
    land_timeout_s: float = 40.0          # every vehicle landed and disarmed after Land was sent
    neighbour_timeout_s: float = 1.0      # fly on a lost neighbour's last data this long, then hold
    vehicle_timeout_s: float = 2.0        # without a vehicle's own telemetry this long: abort, land all
    max_speed_m_s: float = 3.0            # command saturation (PX4's MPC_XY_VEL_MAX must allow it)
    # the pre-arm gate
    max_start_distance_m: float = 3.0     # each vehicle this close (horizontally) to its slot at the leader's start
    min_battery_percent: float = 30.0     # each vehicle's battery at least this full
    max_offboard_loss_s: float = 2.0      # COM_OF_LOSS_T at most this (a vehicle flies a stale setpoint that long)
    link_bytes_per_s: float = 0.0         # capacity of each link; 0 = from the URL (serial: baud / 10; UDP, TCP: none)
    # in flight: a geofence and a divergence watchdog; each ends the law phase and lands every vehicle
    geofence_radius_m: float = 10.0       # horizontal distance from the leader's straight path; 0 = off
    geofence_max_alt_m: float = 5.0       # height (z up) above the paper frame's origin; 0 = off
    geofence_box: list[list[float]] = field(default_factory=list)   # [[xmin, xmax], [ymin, ymax], [zmin, zmax]]
    max_error_m: float = 2.0              # a consensus error |xt_i| above this ...
    divergence_time_s: float = 3.0        # ... for this long ends the flight
    max_saturation_s: float = 5.0         # a command saturated at max_speed_m_s this long ends the flight
    takeover_policy: str = "hold"         # a vehicle leaving OFFBOARD by itself gets no further command; the
                                          # others: "hold" (Hold, then land) or "continue" the law without it

    def __post_init__(self) -> None:
        for name, hi in (("connect_timeout_s", 600.0), ("takeoff_timeout_s", 600.0), ("land_timeout_s", 600.0),
                         ("neighbour_timeout_s", 60.0), ("vehicle_timeout_s", 60.0), ("max_speed_m_s", 20.0),
                         ("max_start_distance_m", 100.0), ("max_offboard_loss_s", 10.0), ("max_error_m", 100.0),
                         ("divergence_time_s", 60.0), ("max_saturation_s", 600.0)):
            _bounded(name, getattr(self, name), hi)
        for name, hi in (("geofence_radius_m", 1000.0), ("geofence_max_alt_m", 120.0), ("link_bytes_per_s", 1e9)):
            _bounded(name, getattr(self, name), hi, allow_zero=True)
        in_range("min_battery_percent", self.min_battery_percent, 0.0, 100.0, lo_open=False, hi_open=False)
        choice("takeover_policy", self.takeover_policy, TAKEOVER_POLICIES)
        if self.geofence_box:
            box = array("geofence_box", self.geofence_box, (3, 2))
            if not np.all(box[:, 0] < box[:, 1]):
                raise ConfigError(f"geofence_box = {self.geofence_box!r}: expected [[xmin, xmax], [ymin, ymax], "
                                  "[zmin, zmax]] with min < max")


@dataclass(frozen=True)
class MeshSpec:
    """The middleware between decentralized followers (`fly --decentralized`, docs/decentralized.md): the
    impairment of every link into a follower's on-board computer (each message lost with probability `loss`,
    else delayed `latency_ms` +- `jitter_ms` of wall time, never reordered; the command link's options), and
    how often each follower says it is alive (`status_hz`, of vehicle time as the telemetry's rate; its
    neighbours' silence check reads it, so a follower quiet in event mode is not taken for a lost one)."""

    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0
    status_hz: float = 10.0

    def __post_init__(self) -> None:
        if not 0 <= float(self.loss) < 1:
            raise ConfigError(f"[mesh] loss = {self.loss!r}: expected a probability in [0, 1)")
        _bounded("latency_ms", self.latency_ms, 10_000.0, allow_zero=True)
        _bounded("jitter_ms", self.jitter_ms, 10_000.0, allow_zero=True)
        integer("seed", self.seed, 0, 2**31 - 1)
        in_range("status_hz", self.status_hz, 1.0, 100.0, lo_open=False, hi_open=False)


@dataclass(frozen=True)
@registry.parameter_sections
class Mission:
    """A flight. Each law's parameters are a field named by its section (`[proposed]`, `[alg37]`, `[alg27]`:
    `registry.parameter_sections`), read with `params(algorithm)`."""

    graph: GraphSpec
    formation: FormationSpec
    name: str = "mission"
    description: str = ""
    algorithms: list[str] = field(default_factory=lambda: ["proposed", "alg37"])
    law: LawSpec = field(default_factory=LawSpec)
    sequence: SequenceSpec = field(default_factory=SequenceSpec)
    sim: SimSpec = field(default_factory=SimSpec)
    frame: FrameSpec = field(default_factory=FrameSpec)
    safety: SafetySpec = field(default_factory=SafetySpec)
    positions: PositionsSpec = field(default_factory=PositionsSpec)
    # decentralized flights only (the centralized ground station sees every position): how the followers hear
    # each other, and the middleware they do it over
    communication: CommunicationSpec = field(default_factory=CommunicationSpec)
    mesh: MeshSpec = field(default_factory=MeshSpec)
    fan_zone: list[list[float]] = field(default_factory=list)   # [[xmin, xmax], [ymin, ymax]] paper frame
    source: str = ""                      # the file it came from (set by the loader)

    def __post_init__(self) -> None:
        n = self.graph.graph.n_followers
        if len(self.formation.delta) != n:
            raise ConfigError(f"formation.delta has {len(self.formation.delta)} rows, the graph has {n} followers")
        if self.sim.spawn and len(self.sim.spawn) != n:
            raise ConfigError(f"sim.spawn has {len(self.sim.spawn)} rows, the graph has {n} followers")
        for a in self.algorithms:
            choice("algorithms", a, registry.ALGORITHMS)
        if self.positions.source == "mocap":
            if self.frame.mode != "shared_local":
                raise ConfigError("positions.source = 'mocap' needs frame.mode = 'shared_local' (every vehicle's local "
                                  "frame is the mocap room's, in NED)")
            if self.positions.mocap.bodies and len(self.positions.mocap.bodies) != n:
                raise ConfigError(f"positions.mocap.bodies names {len(self.positions.mocap.bodies)} bodies, the graph "
                                  f"has {n} followers")
        if self.frame.reference_follower > n:
            raise ConfigError(f"frame.reference_follower = {self.frame.reference_follower}: the graph has {n} followers")
        if self.fan_zone:
            z = array("fan_zone", self.fan_zone, (2, 2))
            if not (z[0, 0] < z[0, 1] and z[1, 0] < z[1, 1]):
                raise ConfigError(f"fan_zone = {self.fan_zone!r}: expected [[xmin, xmax], [ymin, ymax]] with min < max")

    @property
    def n_followers(self) -> int:
        return self.graph.graph.n_followers

    def resolve(self, relative: str) -> Path | None:
        if not relative:
            return None
        p = Path(relative)
        return p if p.is_absolute() or not self.source else Path(self.source).parent / p

    def to_toml(self) -> str:
        """The mission as resolved, loadable again from anywhere: file paths made absolute, no `source`."""
        wind = self.resolve(self.sim.wind)
        resolved = dataclasses.replace(self, source="", sim=dataclasses.replace(
            self.sim, wind=str(wind.resolve()) if wind is not None else ""))
        data = to_plain(resolved)
        data.pop("source", None)
        return dump_toml(data, header=f"mission {self.name!r} as resolved by etasmc-sitl from {self.source or '?'}")


def load_mission(path: str | Path) -> Mission:
    data: dict[str, Any] = read_toml(path)
    if "source" in data:
        raise ConfigError(f"{path}: 'source' is set by the loader, not in the file")
    data["source"] = str(path)
    return build(Mission, data, str(path))
