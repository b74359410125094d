"""The ground station's motion-capture path (the paper's Vicon room): every rigid body's pose read straight
from the mocap system, for the law, and forwarded to its vehicle's PX4 as external vision.

`MocapSource` runs the client library (`motioncapture`, libmotioncapture's bindings: Vicon, OptiTrack,
Qualisys, VRPN, ...) in a thread of its own and hands each frame to the event loop, where it lands in
latest-value holders (`BodySample`, paper frame) and wakes whoever waits for a newer mocap time.

Two facts of the library shape this. `motioncapture.connect` holds the GIL while it waits for the system
(and waits for ever when nothing answers), so the system is first probed from a child process under
`connect_timeout_s`, and only a system that answered is connected to here. And its Python binding does
not expose a frame's time stamp (`timeStamp()` is C++ only), so the mocap clock is the frame's arrival on
this machine's monotonic clock (times the simulator's speed factor, 1 for real flight): the law ticks on
it, and what it misses is the system's own latency before the frame left it (a few ms for Vicon/Motive;
the simulator's `latency_ms`), which `benchmarks/mocap.py` measures end to end.

In lockstep (`fleet.lockstep`: the event loop runs on the vehicles' clock) the mocap clock is the vehicles'
time of the stop at which the loop takes the frame. The reader tells the lockstep participant the bodies'
positions of each frame it read and holds the frame (`watch`): the simulator names its newest frame of each
stop by the same positions, the participant waits for it, and the loop takes it after the rest of the stop's
news (`take_held`). No frame is sent before vehicle time moves (after the join), so in lockstep the
connection's probe does not wait for one.

`forward()` is one task per vehicle: at `forward_rate_hz` of the ground station's clock it sends the body's latest pose through
MAVSDK's Mocap plugin (VISION_POSITION_ESTIMATE or ODOMETRY, in the vehicle's local NED with the body in FRD),
and sends nothing while the body is lost (unseen for `lost_timeout_s`), so PX4 fails over as it would
without its external vision.
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.lockstep import LockstepLoop, expect, forget
from etasmc_sitl.fleet.timebase import now as clock_now
from etasmc_sitl.frames import MocapFrame, flu_paper_to_frd_ned, paper_to_ned

log = logging.getLogger(__name__)


@dataclass
class BodySample:
    """One rigid body's latest pose: paper frame, FLU attitude, on the mocap clock."""

    name: str
    pos_m: np.ndarray | None = None             # paper frame
    q_flu_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    time_s: float = math.nan                    # mocap clock of the frame it was in
    wall_s: float = -math.inf                   # the ground station's clock at that frame's arrival
    frames: int = 0
    lost: int = 0                               # how many times it went unseen for lost_timeout_s

    def seen_within(self, seconds: float, now_wall_s: float | None = None) -> bool:
        now = clock_now() if now_wall_s is None else now_wall_s
        return self.pos_m is not None and now - self.wall_s <= seconds


class MocapSource:
    """`async with MocapSource(type, config, bodies, frame) as mocap:` a connected mocap client (`config` as
    `motioncapture.connect` takes it: hostname, port_command, interface_ip, ...).

    `bodies` are the rigid-body names to keep; `frame` the room frame (frames.MocapFrame); `speed` the
    simulator's speed factor (1 for real flight) that scales arrival times when the library gives none."""

    def __init__(self, kind: str, config: dict[str, str], bodies: list[str], frame: MocapFrame, *,
                 speed: float = 1.0, connect_timeout_s: float = 10.0,
                 connect: Callable[[str, dict], Any] | None = None) -> None:
        self.kind, self.config, self.frame, self.speed = kind, dict(config), frame, speed
        self.where = f"{kind} at {self.config.get('hostname', 'localhost')}" + (
            f":{self.config['port_command']}" if "port_command" in self.config else "")
        self.connect_timeout_s = connect_timeout_s
        self.bodies = {name: BodySample(name) for name in bodies}
        self.time_s = math.nan                   # the newest frame's mocap time
        self.wall_s = -math.inf                  # the ground station's clock at its arrival
        self.frames = 0
        self._new = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._client = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connect = connect
        self._slot: tuple | None = None          # the newest frame not yet taken by the event loop
        self._slot_lock = threading.Lock()
        self.coalesced = 0                       # frames replaced by a newer one before the loop took them
        self._newest_read: dict | None = None
        self._on_read: Callable[[dict], None] | None = None
        self._held = False                       # lockstep: frames wait for the participant's `take_held`
        self.error: BaseException | None = None

    async def __aenter__(self) -> "MocapSource":
        self._loop = asyncio.get_running_loop()
        connect = self._connect
        if connect is None:
            # in lockstep no frame comes before the flight joins it (vehicle time stands still at 0)
            await probe(self.kind, self.config, self.connect_timeout_s,
                        frame=not isinstance(self._loop, LockstepLoop))
            import motioncapture

            connect = motioncapture.connect
        try:
            self._client = connect(self.kind, self.config)     # answered the probe: returns at once
        except RuntimeError as exc:
            raise LinkError(f"motion capture ({self.where}): {exc}") from exc
        self._thread = threading.Thread(target=self._read, name="mocap", daemon=True)
        self._thread.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._stop.set()          # the thread ends after its next frame (a dead system: it stays, a daemon)

    def _read(self) -> None:
        client = self._client
        while not self._stop.is_set():
            try:
                client.waitForNextFrame()
                bodies = {name: (np.array(b.position, float), (b.rotation.w, b.rotation.x, b.rotation.y,
                                                                 b.rotation.z)) for name, b in client.rigidBodies.items()
                          if name in self.bodies}
            except Exception as exc:  # noqa: BLE001 - reported to the flight through `error`
                self.error = exc
                log.error("motion capture stopped: %s", exc)
                return
            # latest value: a frame that arrives before the loop took the previous one replaces it (at
            # speed 5 the simulator's 100 Hz are 500 frames a wall second, more than the law needs)
            with self._slot_lock:
                idle = self._slot is None
                if not idle:
                    self.coalesced += 1
                self._slot = bodies
                self._newest_read = bodies
                held, told = self._held, self._on_read
            if idle and not held:
                try:
                    self._loop.call_soon_threadsafe(self._take)
                except RuntimeError:      # the loop is closed: the flight is over
                    return
            if told is not None:          # (held: the loop takes it when the participant says, `take_held`)
                told(self._positions(bodies))

    def _positions(self, bodies: dict) -> dict[str, tuple[float, float, float] | None]:
        return {name: (tuple(float(v) for v in bodies[name][0]) if name in bodies else None) for name in self.bodies}

    def watch(self, on_read: Callable[[dict], None]) -> None:
        """Lockstep: the frames are held for the participant, which has the event loop take the newest at each stop
        once the stop's news is in (`take_held`), and `on_read(positions)` is told (from the reader thread) of each frame read: every
        kept body's room-frame position as the library gave it, None when not in the frame; called at once with
        the newest frame read so far, if any (`fleet.mocap_stop.MocapStop.frame`)."""
        with self._slot_lock:
            self._on_read, self._held, newest = on_read, True, self._newest_read
        if newest is not None:
            on_read(self._positions(newest))

    def unwatch(self) -> None:
        """Lockstep is over: frames go to the event loop as they come again (a held one at once)."""
        with self._slot_lock:
            self._on_read, self._held, pending = None, False, self._slot is not None
        if pending:
            self._loop.call_soon(self._take)

    def take_held(self) -> bool:
        """Lockstep: have the event loop take the held frame, if there is one (True: it will, on its next pass)."""
        with self._slot_lock:
            pending = self._held and self._slot is not None
        if pending:
            self._loop.call_soon(self._take)
        return pending

    def _take(self) -> None:
        with self._slot_lock:
            slot, self._slot = self._slot, None
        if slot is not None:
            self._publish(slot, clock_now())

    def _publish(self, bodies: dict, wall: float) -> None:
        """A frame taken by the event loop at `wall` (its clock): the mocap clock is that arrival x the speed
        factor (the binding hides the frame's own stamp); in lockstep the vehicles' time of the arrival."""
        vehicle_s = self._loop.vehicle_time() if isinstance(self._loop, LockstepLoop) else None
        t = wall * self.speed if vehicle_s is None else vehicle_s
        self.time_s, self.wall_s = t, wall
        self.frames += 1
        for name, (p_room, q_room) in bodies.items():
            if not (np.all(np.isfinite(p_room)) and all(math.isfinite(c) for c in q_room)):
                continue
            b = self.bodies[name]
            b.pos_m = self.frame.to_paper(p_room)
            b.q_flu_wxyz = self.frame.quat_to_paper(q_room)
            b.time_s, b.wall_s = t, wall
            b.frames += 1
        self._new.set()

    @property
    def new_frame(self) -> asyncio.Event:
        """Set at every frame; a waiter clears it, then waits (after checking what it waits for)."""
        return self._new

    async def wait_time(self, t_s: float, timeout_s: float) -> None:
        """Until a frame stamped at mocap time >= t_s has arrived (LinkError after timeout_s of wall time)."""
        try:
            async with asyncio.timeout(timeout_s):
                while not (self.time_s >= t_s):
                    self._new.clear()
                    await self._new.wait()
        except TimeoutError:
            raise LinkError(f"motion capture: no frame for {timeout_s:.3g} s (wall) while waiting for mocap time "
                            f"{t_s:.3f} s (last {self.time_s:.3f})" + (f": {self.error}" if self.error else "")) from None

    def positions(self, names: list[str]) -> np.ndarray:
        """The latest paper-frame position of each named body, (N, 3); NaN for a body never seen."""
        return np.array([b.pos_m if (b := self.bodies[n]).pos_m is not None else np.full(3, np.nan) for n in names])


_PROBE = """
import sys, motioncapture
mc = motioncapture.connect(sys.argv[1], dict(a.split("=", 1) for a in sys.argv[2:]))
mc.waitForNextFrame()
print(",".join(sorted(mc.rigidBodies)))
"""
_PROBE_CONNECT = """
import sys, motioncapture
motioncapture.connect(sys.argv[1], dict(a.split("=", 1) for a in sys.argv[2:]))
"""


async def probe(kind: str, config: dict[str, str], timeout_s: float, *, frame: bool = True) -> list[str]:
    """Connect to the mocap system from a child process and read one frame, within `timeout_s`: the body
    names in it (`frame` False: connect only, and no names). LinkError when nothing answers (the library
    itself would wait for ever), or it fails."""
    where = f"{kind} motion capture at {config.get('hostname', 'localhost')}"
    proc = await asyncio.create_subprocess_exec(sys.executable, "-c", _PROBE if frame else _PROBE_CONNECT, kind,
                                                *(f"{k}={v}" for k, v in config.items()),
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise LinkError(f"no {where} answered within {timeout_s:g} s (connect_timeout_s): is it streaming, is "
                        f"the address right ({config})?") from None
    if proc.returncode != 0:
        last = (err.decode(errors="replace").strip().splitlines() or ["(no message)"])[-1]
        raise LinkError(f"{where}: the client library failed: {last}")
    return [b for b in out.decode().strip().split(",") if b]


async def forward(source: MocapSource, body: str, mocap_plugin: Any, kind: str, rate_hz: float, lost_timeout_s: float,
                  on_lost: Callable[[str, bool], None] | None = None, sysid: int | None = None) -> None:
    """Send `body`'s pose to one vehicle (system id `sysid`) through MAVSDK's Mocap plugin, at `rate_hz` of the
    ground station's clock, until cancelled; nothing while the body is lost. `on_lost(body, lost)` is told each
    change. In lockstep each pose is noted for the participant before it goes (`fleet.lockstep.expect`): the
    vehicles' time waits until the simulator has got it."""
    from mavsdk.plugins.mocap import (AngleBody, AngularVelocityBody, Covariance, Odometry, PositionBody, Quaternion,
                                      SpeedBody, VisionPositionEstimate)

    from etasmc_sitl.rotations import euler_from_quat

    period = 1.0 / rate_hz
    sample = source.bodies[body]
    lost = True
    nan_cov = Covariance([math.nan])
    while True:
        now = clock_now()
        fresh = sample.seen_within(lost_timeout_s, now)
        if fresh == lost:            # a change: lost -> seen or seen -> lost
            lost = not fresh
            if lost:
                sample.lost += 1
            if lost:
                log.warning("motion capture: body %s lost: not forwarded", body)
            else:                                    # the first sighting at start-up, or seen again after a loss
                log.log(logging.WARNING if sample.lost else logging.INFO, "motion capture: body %s seen: forwarded",
                        body)
            if on_lost is not None:
                on_lost(body, lost)
        if fresh:
            n, e, d = (float(v) for v in paper_to_ned(sample.pos_m))
            q = flu_paper_to_frd_ned(sample.q_flu_wxyz)
            usec = int(sample.time_s * 1e6) if math.isfinite(sample.time_s) else 0
            op = expect(sysid, "vision", n, e, d) if sysid is not None else None
            try:
                if kind == "odometry":
                    # estimator VISION, not MOCAP: PX4 (1.14, 1.15) routes MOCAP odometry to vehicle_mocap_odometry,
                    # which EKF2 does not fuse; VISION goes to vehicle_visual_odometry, which it does
                    nan3 = (math.nan, math.nan, math.nan)
                    await mocap_plugin.set_odometry(Odometry(
                        usec, Odometry.MavFrame.MOCAP_NED, PositionBody(n, e, d), Quaternion(*q), SpeedBody(*nan3),
                        AngularVelocityBody(*nan3), nan_cov, nan_cov, 0, Odometry.MavEstimatorType.VISION, 100))
                else:
                    roll, pitch, yaw = euler_from_quat(q)
                    await mocap_plugin.set_vision_position_estimate(
                        VisionPositionEstimate(usec, PositionBody(n, e, d), AngleBody(roll, pitch, yaw), nan_cov))
            except Exception as exc:  # noqa: BLE001 - a lost message; the next one follows in `period`
                log.debug("motion capture: forwarding %s failed: %s", body, exc)
                forget(op)
            finally:
                if op is not None:
                    op.done = True
        await asyncio.sleep(max(0.0, period - (clock_now() - now)))
