"""The fleet's view of its vehicles through MAVSDK 4.x (no plant, no shim, no pymavlink here).

One `Mavsdk` instance per link (one `add_any_connection` per URL, `connect`); systems are matched by MAVLink
system id. `VehicleLink` is one vehicle: the `port.VehiclePort` the flight's sequence drives (commands as
awaitables, setpoints through its `SetpointSender`, telemetry in its `Latest`), over MAVSDK's plugins. Its
telemetry pumps (`telemetry_tasks`) keep the latest-value holder (`telemetry.Latest`) that the law's ticks read
without awaiting. Position, velocity and the vehicle clock come from one message, ODOMETRY (time since boot,
position in local NED, velocity in body FRD as PX4 sends it, attitude quaternion): one callback per sample, and
no pairing of a position with a clock from another message. Its rate is the flight's
(`links.telemetry_rate_hz`: twice the law's when the links carry it). Each sample also feeds the vehicle's
`clock.VehicleClock` and goes into a short history (`Latest.history`, `sample_at`): a tick the ground station
serves late reads the sample of its own time, not the newest.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.link.setpoints import SetpointSender
from etasmc_sitl.fleet.link.telemetry import STATUS_TEXTS_KEPT, Latest
from etasmc_sitl.fleet.lockstep import expect, participant_of
from etasmc_sitl.fleet.timebase import now
from etasmc_sitl.lockstep import MARKER_NAME

# the MAVLink commands MAVSDK sends for the port's calls (what the simulator reports receiving, in lockstep)
CMD_ARM, CMD_TAKEOFF, CMD_LAND, CMD_SET_MODE = 400, 22, 21, 176
CMD_SET_MESSAGE_INTERVAL, MSG_ODOMETRY = 511, 331

log = logging.getLogger(__name__)


@dataclass
class VehicleLink:
    sysid: int
    system: Any
    action: Any
    telemetry: Any
    offboard: Any
    param: Any = None
    mocap: Any = None
    log_files: Any = None                # MAVSDK LogFiles: the vehicle's ULogs after the flight (link/logs.py)
    url: str = ""                        # the link (MAVSDK connection) it was found on
    latest: Latest = field(default_factory=Latest)
    setpoint_calls: int = 0
    sender: "SetpointSender" = field(init=False)

    def __post_init__(self) -> None:
        self.sender = SetpointSender(self)

    # the VehiclePort (port.py): each call returns a fresh awaitable of MAVSDK's, no deadline (the caller's); in
    # lockstep each is noted first (fleet.lockstep.expect: the vehicles' clock waits until it reached its vehicle)
    async def _op(self, kind: str, values: tuple, aw, op=None):
        op = op if op is not None else expect(self.sysid, kind, *values)
        if op is not None:
            op.handed = True       # awaiting `aw` hands the call to MAVSDK's thread before anything else runs
        try:
            return await aw
        finally:
            if op is not None:
                op.done = True

    def arm(self):
        return self._op("command", (CMD_ARM,), self.action.arm())

    def takeoff(self):
        return self._op("command", (CMD_TAKEOFF,), self.action.takeoff())

    def land(self):
        return self._op("command", (CMD_LAND,), self.action.land())

    def hold(self):
        return self._op("command", (CMD_SET_MODE,), self.action.hold())

    def offboard_start(self):
        return self._op("command", (CMD_SET_MODE,), self.offboard.start())

    def offboard_stop(self):
        return self._op("command", (CMD_SET_MODE,), self.offboard.stop())

    def set_takeoff_altitude(self, alt_m: float):
        return self._op("param", ("MIS_TAKEOFF_ALT",), self.action.set_takeoff_altitude(alt_m))

    def get_param(self, name: str, kind: str):
        """A parameter's value: kind "float" or "int" (MAVSDK's getter)."""
        getter = self.param.get_param_float if kind == "float" else self.param.get_param_int
        return self._op("param", (name,), getter(name))

    def set_velocity_ned(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float, *, op=None):
        """`op`: the lockstep operation already noted for it (SetpointSender notes it at `send`)."""
        from mavsdk.plugins.offboard import VelocityNedYaw

        return self._op("setpoint", (north_m_s, east_m_s, down_m_s),
                        self.offboard.set_velocity_ned(VelocityNedYaw(north_m_s, east_m_s, down_m_s, yaw_deg)), op)

    async def set_odometry_rate(self, rate_hz: float) -> None:
        """ODOMETRY at `rate_hz` (Hz of vehicle time); a vehicle that refuses still streams its defaults."""
        try:
            await self._op("command", (CMD_SET_MESSAGE_INTERVAL, MSG_ODOMETRY),
                           self.telemetry.set_rate_odometry(rate_hz))
        except Exception as exc:  # noqa: BLE001 - MAVSDK's error for a refused rate
            log.warning("vehicle %d: set_rate_odometry(%g) refused: %s", self.sysid, rate_hz, exc)

    def telemetry_tasks(self, lockstep: bool = False) -> list:
        """One coroutine per telemetry stream, each filling `latest` until cancelled; for a lockstep flight also the
        end-of-step markers' (fleet.lockstep)."""
        tasks = [pump(self, which) for which in PUMPS]
        if lockstep:
            tasks.append(markers(self))
        return tasks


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
                  forward_to: dict[str, str] | None = None) -> dict[int, VehicleLink]:
    """Add URL k to MAVSDK instance `mavsdks[k]` and wait until a system with each wanted sysid has an
    autopilot. With `forward_to` (URL -> a `udpout://` URL: the ground tlog's fallback, `capture.py`), the
    instance of such a URL also gets that connection, both with MAVSDK's forwarding on: what arrives on the
    link is copied there.

    One MAVSDK instance per link where it can be (`session.instances_for`), not one for all: MAVSDK sends a
    message without a target system (VISION_POSITION_ESTIMATE, ODOMETRY: the forwarded mocap poses) on every
    connection it has, so with one instance every vehicle would receive every body's pose and take it for its
    own. An instance serving several links (a fleet larger than MAX_INSTANCES) names all of them as the
    vehicle's `url`: which of them carried it is not known."""
    from mavsdk.asyncio.enums import ForwardingOption
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.asyncio.plugins.mocap import MocapAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    forward_to = forward_to or {}
    for mavsdk, url in zip(mavsdks, urls, strict=True):
        if url in forward_to:
            await mavsdk.add_any_connection(url, ForwardingOption.ON)
            await mavsdk.add_any_connection(forward_to[url], ForwardingOption.ON)
        else:
            await mavsdk.add_any_connection(url, ForwardingOption.OFF)
    served: dict[int, tuple[Any, list[str]]] = {}          # id(instance) -> (instance, its URLs)
    for mavsdk, url in zip(mavsdks, urls):
        served.setdefault(id(mavsdk), (mavsdk, []))[1].append(url)
    found: dict[int, VehicleLink] = {}
    try:
        async with asyncio.timeout(timeout_s):
            while len(found) < len(sysids):
                for mavsdk, its_urls in served.values():
                    url = ", ".join(its_urls)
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
    unique = {id(m): m for m in mavsdks}.values()
    return sorted({await s.get_system_id() for mavsdk in unique for s in await mavsdk.get_systems()})


async def pump(v: "VehicleLink", which: str) -> None:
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
            lt.add_sample(od.time_usec * 1e-6, np.array((p.x_m, p.y_m, p.z_m)), (vb.x_m_s, vb.y_m_s, vb.z_m_s),
                          (q.w, q.x, q.y, q.z), now())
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


async def markers(v: "VehicleLink") -> None:
    """Lockstep: every end-of-step marker on this vehicle's link, handed to the participant in MAVSDK's own callback
    thread (not through the event loop: when it arrives there, every message before it on the link has been
    handed to the event loop already), until cancelled."""
    import json

    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync

    def on_message(m, _user_data) -> None:       # MAVSDK's callback thread
        try:
            fields = json.loads(m.fields_json)
        except ValueError:
            return
        p = participant_of(loop)
        if str(fields.get("name", "")).rstrip("\x00") == MARKER_NAME and p is not None:
            p.marker(v.sysid, int(fields.get("value", -1)))

    loop = asyncio.get_running_loop()
    direct = MavlinkDirectAsync(v.system)          # kept: its end destroys the plugin
    handle = direct._plugin.subscribe_message("NAMED_VALUE_INT", on_message)
    try:
        await asyncio.Event().wait()
    finally:
        direct._plugin.unsubscribe_message(handle)
