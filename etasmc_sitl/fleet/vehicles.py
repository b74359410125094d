"""The fleet's view of its vehicles: MAVSDK 4.x only (no plant, no shim, no pymavlink here).

One `Mavsdk` instance serves every vehicle (one `add_any_connection` per URL); systems are matched by
MAVLink system id. Per vehicle, telemetry pumps keep a latest-value holder (`Latest`) that the law
ticks read without awaiting. Position, velocity and the vehicle clock come from one message, ODOMETRY
(time since boot, position in local NED, velocity in body FRD as PX4 sends it, attitude quaternion):
one callback per sample, and no pairing of a position with a clock from another message. Its rate is
the flight's (`links.telemetry_rate_hz`: twice the law's when the links carry it). Each sample also feeds
the vehicle's `VehicleClock`: how one vehicle's clock (its time since boot) maps onto another's, and how fast
it runs against the wall clock, and goes into a short history (`Latest.history`, `sample_at`): a tick the ground
station serves late reads the sample of its own time, not the newest.
Every wait has a deadline and its error names what was awaited.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etasmc_sitl import rotations
from etasmc_sitl.errors import LinkError

log = logging.getLogger(__name__)

NO_HEALTH_REPORT = "no health report yet"
CLOCK_WINDOW = 32             # samples: VehicleClock's window
HISTORY_SAMPLES = 32          # ODOMETRY samples kept per vehicle (Latest.history): 320 ms at 100 Hz, 640 at 50


@dataclass(frozen=True)
class Sample:
    """One ODOMETRY sample as the pump took it: its stamp (vehicle clock), position (local NED), velocity (body
    FRD, with the attitude that rotates it) and arrival (time.monotonic())."""

    time_s: float
    pos_ned_m: np.ndarray
    vel_body_frd_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    wall_s: float

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return body_to_ned(self.q_wxyz, self.vel_body_frd_m_s)


class VehicleClock:
    """A vehicle's clock (its ODOMETRY stamps) against this machine's monotonic wall clock, from the last
    `window` samples' stamps and arrivals:

    `lead_s`: how far the vehicle's clock is ahead of wall time x speed (speed: the simulator's factor, 1 for
    real vehicles), the largest `stamp - arrival x speed` of the window, i.e. its least delayed sample. It
    holds the link's smallest delay as a constant, so it is no clock sync; but two vehicles' leads differ by
    the difference of their clocks (their boot times), which is what puts one vehicle's stamp on another's
    clock (`lead_j - lead_i`), the arrivals' jitter filtered out by the maximum.

    `rate`: vehicle seconds per wall second over the window (the speed factor when the simulator keeps up; less
    when it cannot, and then a vehicle's next sample comes later than the speed factor says).

    A window of samples, not for ever: a simulator that runs slower than its speed factor drifts against the
    wall clock, the same for every vehicle it runs."""

    def __init__(self, speed: float = 1.0, window: int = CLOCK_WINDOW) -> None:
        self.speed = float(speed)
        self.window = int(window)
        self.samples = 0
        self._max: deque[tuple[int, float]] = deque()     # (sample index, lead), leads decreasing
        self._recent: deque[tuple[float, float]] = deque(maxlen=self.window)   # (stamp, arrival)

    def add(self, stamp_s: float, arrival_wall_s: float) -> None:
        lead = stamp_s - arrival_wall_s * self.speed
        q = self._max
        while q and q[-1][1] <= lead:
            q.pop()
        q.append((self.samples, lead))
        self.samples += 1
        if q[0][0] <= self.samples - 1 - self.window:
            q.popleft()
        self._recent.append((stamp_s, arrival_wall_s))

    @property
    def lead_s(self) -> float:
        """NaN before the first sample."""
        return self._max[0][1] if self._max else math.nan

    @property
    def rate(self) -> float:
        """NaN before two samples a wall instant apart."""
        if len(self._recent) < 2:
            return math.nan
        (s0, w0), (s1, w1) = self._recent[0], self._recent[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else math.nan


@dataclass
class Latest:
    """Latest values of one vehicle's telemetry (local NED of that vehicle, SI units)."""

    pos_ned_m: np.ndarray | None = None
    vel_body_frd_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    time_s: float | None = None              # vehicle clock (ODOMETRY time since boot)
    pos_time_s: float | None = None          # vehicle clock of the position above (its ODOMETRY stamp)
    wall_s: float = 0.0                      # time.monotonic() of the last position update
    clock_track: VehicleClock = field(default_factory=VehicleClock)   # its clock against the ground station's
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    home_lat_lon_alt: tuple[float, float, float] | None = None
    home_local_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)   # home in this vehicle's local frame
    health_ok: bool = False
    health_detail: str = NO_HEALTH_REPORT
    battery_percent: float = math.nan        # 0-100, NaN until the first BATTERY_STATUS
    battery_v: float = math.nan
    status_texts: list[str] = field(default_factory=list)   # the vehicle's last STATUSTEXTs (bounded)
    clock: asyncio.Event = field(default_factory=asyncio.Event)   # set on every position update
    history: deque[Sample] = field(default_factory=lambda: deque(maxlen=HISTORY_SAMPLES))   # the newest last

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        """Velocity in this vehicle's local NED (rotated from body FRD on demand: the pump stays cheap)."""
        return body_to_ned(self.q_wxyz, self.vel_body_frd_m_s)

    def sample_at(self, t_s: float, tolerance_s: float = 0.0) -> Sample | None:
        """The newest sample of `history` stamped at or before t_s (+ tolerance_s: stamps are whole microseconds),
        else the oldest kept (t_s before the history); None before the first sample."""
        h = self.history
        for n in range(len(h) - 1, -1, -1):
            if h[n].time_s <= t_s + tolerance_s:
                return h[n]
        return h[0] if h else None


@dataclass
class VehicleLink:
    sysid: int
    system: Any
    action: Any
    telemetry: Any
    offboard: Any
    param: Any = None
    mocap: Any = None
    log_files: Any = None                # MAVSDK LogFiles: the vehicle's ULogs after the flight (fleet/logs.py)
    url: str = ""                        # the link (MAVSDK connection) it was found on
    latest: Latest = field(default_factory=Latest)
    setpoint_calls: int = 0
    sender: "SetpointSender" = field(init=False)

    def __post_init__(self) -> None:
        self.sender = SetpointSender(self)


class CommandRefused(LinkError):
    """A vehicle answered a command with a refusal (MAVSDK result `result`, e.g. COMMAND_DENIED)."""

    def __init__(self, message: str, result: str) -> None:
        super().__init__(message)
        self.result = result


# MAVSDK results that mean "the answer was lost or the vehicle is busy": worth repeating a command
# that is safe to repeat. TIMEOUT: no ACK (a lossy radio); BUSY: another command in flight.
RETRY_RESULTS = frozenset({"TIMEOUT", "BUSY"})
STATUS_TEXTS_KEPT = 20


_mavsdk_log = logging.getLogger("mavsdk")


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (logger "mavsdk") instead of stdout."""
    from mavsdk.logging import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
              LogLevel.ERROR: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        _mavsdk_log.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)


async def connect(mavsdks: list[Any], urls: list[str], sysids: list[int], timeout_s: float,
                  forward_to: str | None = None) -> dict[int, VehicleLink]:
    """Add URL k to MAVSDK instance k and wait until a system with each wanted sysid has an autopilot.
    With `forward_to` (a `udpout://` URL: the ground tlog, `capture.py`), every instance also gets that
    connection, both with MAVSDK's forwarding on: what arrives on the link is copied there.

    One MAVSDK instance per link, not one for all: MAVSDK sends a message without a target system
    (VISION_POSITION_ESTIMATE, ODOMETRY: the forwarded mocap poses) on every connection it has, so with
    one instance every vehicle would receive every body's pose and take it for its own."""
    from mavsdk.asyncio.enums import ForwardingOption
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.asyncio.plugins.mocap import MocapAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    forwarding = ForwardingOption.ON if forward_to else ForwardingOption.OFF
    for mavsdk, url in zip(mavsdks, urls, strict=True):
        await mavsdk.add_any_connection(url, forwarding)
        if forward_to:
            await mavsdk.add_any_connection(forward_to, ForwardingOption.ON)
    found: dict[int, VehicleLink] = {}
    try:
        async with asyncio.timeout(timeout_s):
            while len(found) < len(sysids):
                for mavsdk, url in zip(mavsdks, urls):
                    for system in await mavsdk.get_systems():
                        sid = await system.get_system_id()
                        if sid in sysids and sid not in found and await system.has_autopilot():
                            found[sid] = VehicleLink(sid, system, ActionAsync(system), TelemetryAsync(system),
                                                     OffboardAsync(system), ParamAsync(system), MocapAsync(system),
                                                     LogFilesAsync(system), url=url)
                await asyncio.sleep(0.05)
    except TimeoutError:
        missing = sorted(set(sysids) - set(found))
        raise LinkError(f"waited {timeout_s:g} s for vehicles with system ids {missing} on {', '.join(urls)}; "
                        f"found {sorted(found)}") from None
    return found


async def count_systems(mavsdks: list[Any]) -> list[int]:
    """Every system id seen on any link."""
    return sorted({await s.get_system_id() for mavsdk in mavsdks for s in await mavsdk.get_systems()})


async def set_rates(v: VehicleLink, rate_hz: float) -> None:
    """ODOMETRY at `rate_hz` (Hz of vehicle time)."""
    for name in ("set_rate_odometry",):
        try:
            await getattr(v.telemetry, name)(rate_hz)
        except Exception as exc:  # a vehicle that refuses a rate still streams its defaults
            log.warning("vehicle %d: %s(%g) refused: %s", v.sysid, name, rate_hz, exc)


async def pump(v: VehicleLink, which: str) -> None:
    """Copy one telemetry stream into `v.latest` until cancelled. A stream that fails is logged and
    ends; it never takes the flight down (a silent vehicle is noticed by its stale clock)."""
    try:
        await _pump(v, which)
    except asyncio.CancelledError:
        raise
    except Exception as exc:  # noqa: BLE001 - a MAVSDK stream error must not cancel the flight's tasks
        log.error("vehicle %d: telemetry stream %s failed: %s", v.sysid, which, exc)


async def _pump(v: VehicleLink, which: str) -> None:
    t, lt = v.telemetry, v.latest
    if which == "odometry":
        async for od in t.subscribe_odometry():
            p, vb, q = od.position_body, od.velocity_body, od.q
            lt.time_s = od.time_usec * 1e-6
            lt.pos_ned_m = np.array((p.x_m, p.y_m, p.z_m))
            lt.vel_body_frd_m_s = (vb.x_m_s, vb.y_m_s, vb.z_m_s)
            lt.q_wxyz = (q.w, q.x, q.y, q.z)
            lt.pos_time_s = lt.time_s
            lt.wall_s = time.monotonic()
            lt.clock_track.add(lt.time_s, lt.wall_s)
            lt.history.append(Sample(lt.time_s, lt.pos_ned_m, lt.vel_body_frd_m_s, lt.q_wxyz, lt.wall_s))
            lt.clock.set()   # the law ticks on fresh positions
    elif which == "armed":
        async for armed in t.subscribe_armed():
            lt.armed = bool(armed)
    elif which == "in_air":
        async for in_air in t.subscribe_in_air():
            lt.in_air = bool(in_air)
    elif which == "mode":
        async for mode in t.subscribe_flight_mode():
            lt.flight_mode = getattr(mode, "name", str(mode))
    elif which == "home":
        async for home in t.subscribe_home():
            if math.isfinite(home.latitude_deg) and math.isfinite(home.longitude_deg):
                lt.home_lat_lon_alt = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
                local = (home.local_north_m, home.local_east_m, home.local_down_m)
                lt.home_local_ned_m = tuple(x if math.isfinite(x) else 0.0 for x in local)
    elif which == "battery":
        async for b in t.subscribe_battery():
            lt.battery_percent = float(b.remaining_percent)
            lt.battery_v = float(b.voltage_v)
    elif which == "status_text":
        async for st in t.subscribe_status_text():
            lt.status_texts.append(str(st.text))
            del lt.status_texts[:-STATUS_TEXTS_KEPT]
    elif which == "health":
        async for h in t.subscribe_health():
            # the home position is the frame's business (home_offsets needs it, a mocap room does not)
            lt.health_ok = bool(h.is_armable and h.is_local_position_ok)
            lt.health_detail = (f"armable={h.is_armable}, local_position_ok={h.is_local_position_ok}, "
                                f"home_position_ok={h.is_home_position_ok}, "
                                f"global_position_ok={h.is_global_position_ok}")
    else:
        raise LinkError(f"unknown telemetry stream {which!r}; accepted: {', '.join(PUMPS)}")


PUMPS = ("odometry", "armed", "in_air", "mode", "home", "health", "battery", "status_text")


def body_to_ned(q_wxyz: tuple[float, float, float, float], v_frd: tuple[float, float, float]) -> np.ndarray:
    """Rotate a body-FRD vector into NED with the attitude quaternion (body -> NED); NaN when the
    quaternion is not a finite, non-zero one (no attitude received yet)."""
    n = math.sqrt(sum(c * c for c in q_wxyz))
    if not math.isfinite(n) or n == 0.0:
        return np.full(3, math.nan)
    return np.array(rotations.body_to_ned(tuple(c / n for c in q_wxyz), v_frd))


class SetpointSender:
    """One vehicle's offboard velocity setpoints, handed to MAVSDK by a task of the flight (`run`).

    `send()` never waits: it keeps the newest setpoint and wakes the task, which passes it to MAVSDK's public
    `set_velocity_ned` (which MAVSDK then repeats at 20 Hz until the next one). The law's tick so never
    waits for MAVSDK's call, which its asyncio wrapper runs in a thread pool; a setpoint superseded before
    the task took it is not sent (the newer one is)."""

    def __init__(self, v: "VehicleLink") -> None:
        self.v = v
        self._latest: tuple[float, float, float, float] | None = None
        self._new = asyncio.Event()
        self.failures = 0

    def send(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float = 0.0) -> None:
        self._latest = (float(north_m_s), float(east_m_s), float(down_m_s), float(yaw_deg))
        self.v.setpoint_calls += 1
        self._new.set()

    async def run(self) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        v = self.v
        while True:
            await self._new.wait()
            self._new.clear()
            try:
                await bounded(v.offboard.set_velocity_ned(VelocityNedYaw(*self._latest)), 2.0,
                              f"vehicle {v.sysid}: velocity setpoint")
            except LinkError as exc:     # counted; the vehicle's own failsafe handles a dead link
                self.failures += 1
                log.warning("%s", exc)


async def wait_until(predicate, timeout_s: float, what: str, poll_s: float = 0.02) -> None:
    """Poll `predicate()` (reads latest-value holders) until true, or LinkError naming `what`."""
    try:
        async with asyncio.timeout(timeout_s):
            while not predicate():
                await asyncio.sleep(poll_s)
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.3g} s (wall) waiting for {what}") from None


async def wait_until_vehicle_time(predicate, links: list[VehicleLink], vehicle_s: float, what: str, *,
                                  silence_wall_s: float, max_wall_s: float, poll_s: float = 0.02) -> None:
    """Poll `predicate()` until true under a deadline of `vehicle_s` of vehicle time, as PX4 measures its own
    timeouts: the time the fastest of `links`' clocks (their ODOMETRY stamps) moved on since the call. A
    simulator that runs slower than its speed factor (a loaded machine) gets the vehicle time it was promised,
    not a wall-time guess of it. LinkError naming `what` at the deadline, when no link's clock moved for
    `silence_wall_s` of wall time (a dead link or simulator), or after `max_wall_s` whatever the clocks say."""
    start = [v.latest.time_s for v in links]
    t_wall0 = moved_wall = time.monotonic()
    newest = list(start)

    def elapsed() -> float:
        return max((v.latest.time_s - s for v, s in zip(links, start)
                    if s is not None and v.latest.time_s is not None), default=0.0)

    while not predicate():
        now = time.monotonic()
        clocks = [v.latest.time_s for v in links]
        if clocks != newest:
            newest, moved_wall = clocks, now
        waited = elapsed()
        if waited >= vehicle_s:
            raise LinkError(f"timed out after {vehicle_s:.3g} s of vehicle time ({now - t_wall0:.3g} s wall) "
                            f"waiting for {what}")
        if now - moved_wall > silence_wall_s:
            raise LinkError(f"no telemetry for {silence_wall_s:.3g} s (wall), {waited:.3g} of {vehicle_s:.3g} s "
                            f"of vehicle time into waiting for {what}")
        if now - t_wall0 > max_wall_s:
            raise LinkError(f"timed out after {max_wall_s:.3g} s (wall; {waited:.3g} of {vehicle_s:.3g} s of "
                            f"vehicle time) waiting for {what}")
        await asyncio.sleep(poll_s)


async def wait_vehicle_time(v: VehicleLink, t_s: float, timeout_s: float) -> None:
    """Until a position stamped at vehicle time >= t_s has arrived (or LinkError after timeout_s wall s)."""
    lt = v.latest
    try:
        async with asyncio.timeout(timeout_s):
            while lt.pos_time_s is None or lt.pos_time_s < t_s:
                lt.clock.clear()
                await lt.clock.wait()
    except TimeoutError:
        raise LinkError(f"vehicle {v.sysid}: no telemetry for {timeout_s:.3g} s (wall) while waiting for vehicle "
                        f"time {t_s:.3f} s (last {lt.time_s})") from None


async def command(call, timeout_s: float, what: str, attempts: int = 3,
                  retry_on: frozenset[str] = RETRY_RESULTS, pause_s: float = 0.0):
    """A MAVSDK command (`call()` makes a fresh awaitable) under a deadline per attempt, repeated (after
    `pause_s` of wall time) while the vehicle's answer is one of `retry_on` (MAVSDK result names; by
    default TIMEOUT, the answer was lost, and BUSY). Every command used here (arm, takeoff, land, hold,
    offboard start/stop, set takeoff altitude, parameter reads) is safe to repeat. A refusal raises
    CommandRefused naming the result."""
    for attempt in range(1, attempts + 1):
        try:
            return await bounded(call(), timeout_s, what)
        except CommandRefused as exc:
            if exc.result not in retry_on or attempt == attempts:
                raise
            log.warning("%s: %s (attempt %d of %d), retrying", what, exc.result, attempt, attempts)
        if pause_s > 0:
            await asyncio.sleep(pause_s)


async def bounded(coro, timeout_s: float, what: str):
    """Await `coro` under a deadline; LinkError naming `what` on timeout, a MAVSDK error re-raised as
    CommandRefused with its result name (TIMEOUT, COMMAND_DENIED ...)."""
    try:
        async with asyncio.timeout(timeout_s):
            return await coro
    except TimeoutError:
        raise LinkError(f"timed out after {timeout_s:.3g} s waiting for {what}") from None
    except LinkError:
        raise
    except Exception as exc:
        if type(exc).__module__.startswith("mavsdk"):
            result = getattr(getattr(exc, "result", None), "name", None) or "UNKNOWN"
            raise CommandRefused(f"{what} failed: {exc}", result) from exc
        raise
