"""PX4's external-vision path (a motion-capture room without GPS): EKF2's aiding, modelled for the shim.

Which sources EKF2 fuses is its parameters' business (PX4-Autopilot `src/modules/ekf2/params_gnss.yaml`,
`params_external_vision.yaml`, `module.yaml`):

    EKF2_GPS_CTRL   bit 0 (lon/lat) clear: no GNSS position -> no global position, no global home
    EKF2_EV_CTRL    bit 0 horizontal position, bit 1 vertical position, bit 3 yaw from external vision
    EKF2_HGT_REF    3: height from vision (as bit 1); otherwise the height is the barometer's
    EKF2_EV_DELAY   how long before its arrival a vision sample was taken
    EKF2_NOAID_TOUT how long EKF2 dead-reckons after the last aiding fusion before it reports the
                    horizontal position invalid

With GNSS fused (the defaults: EKF2_GPS_CTRL = 7) nothing here is used: the local position is the
simulator's truth and the vision messages are ignored, as before. Without GNSS position the vehicle
is in *vision mode* and its local position comes from VISION_POSITION_ESTIMATE / ODOMETRY only.

The model (`VisionAiding`) is EKF2's output predictor with a perfect IMU: the estimate is the last
vision position, carried forward from the time the sample was taken (its arrival minus
EKF2_EV_DELAY) to now by the vehicle's true motion. It is kept as a `LocalFrame`, the rigid map from
the plant's frame to the vision (local) frame fitted on each sample: local = R(yaw_off) plant + t,
with yaw_off the vision yaw minus the true yaw when bit 3 is set (else 0, the EKF's heading being
the magnetometer's, i.e. the plant's). So with EKF2_EV_DELAY equal to the real latency the estimate
is the truth plus the mocap's own error, at the rate and latency the poses arrive; a wrong delay
shows as the lag (or lead) of the truth's motion over the delay mismatch. The local frame is the
vision frame: its origin is the mocap room's, not the spawn point. Between samples (and for up to
EKF2_NOAID_TOUT after the last one) the estimate is dead-reckoned without drift, since the IMU is
perfect; PX4's would drift with its IMU biases and its eph would grow (COM_POS_FS_EPH), which is not
modelled. Innovation gates, noise and the EKF's smoothing (EKF2_TAU_POS) are not modelled either:
every well-formed sample is taken at once.

The plant's inner loops still fly on truth: only what PX4 reports (LOCAL_POSITION_NED, ODOMETRY,
ATTITUDE's yaw with bit 3) and what its position modes aim at come from the estimate. Setpoints in
the local frame are taken to the plant's frame through the same `LocalFrame` (where PX4's position
loop would drive the estimate to the setpoint, the plant drives the truth to the setpoint's image,
which is the same point offset by the estimate's error); Hold, Land and Takeoff hold where the
plant is, which is where the estimate says it is.

Validity (commander's view, PX4's `estimatorCheck`): the local position is invalid from boot until a
sample arrives, valid 1 s after that (PX4's probation time), invalid again as soon as no sample was
fused for EKF2_NOAID_TOUT. The timestamp the ground puts in a sample (usec) is not used: PX4 would map
it through TIMESYNC when it can; here the arrival time on the vehicle clock minus EKF2_EV_DELAY is the
sample time.

Messages (PX4's mavlink_receiver): VISION_POSITION_ESTIMATE is fused (x, y, z, and the yaw); ODOMETRY
in MAV_FRAME_MOCAP_NED, LOCAL_NED or LOCAL_FRD is fused when its estimator_type is VISION, VIO, NAIVE
or UNKNOWN. PX4 1.14/1.15 publish an ODOMETRY with estimator_type MOCAP as `vehicle_mocap_odometry`,
which EKF2 does not subscribe to (EKF2.hpp: `_ev_odom_sub{ORB_ID(vehicle_visual_odometry)}` only): it
is counted (`BadInput.EV_NOT_FUSED`) and not fused, as there. A sample with a field that is not finite,
another frame or another estimator type is refused and counted (`BadInput.VISION`).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.rotations import euler_from_quat, quat_from_euler, wrap_pi
from etasmc_sitl.shim.badinput import BadInput

Vec3 = tuple[float, float, float]

EV_HPOS, EV_VPOS, EV_VEL, EV_YAW = 1, 2, 4, 8          # EKF2_EV_CTRL bits
GPS_LONLAT = 1                                          # EKF2_GPS_CTRL bit 0
HGT_REF_VISION = 3
POSITION_PROBATION_S = 1.0      # PX4 estimatorCheck: valid again 1 s after the estimator says valid
TRUTH_HISTORY_S = 1.0           # kept for the sample time (EKF2_EV_DELAY is at most 300 ms)
TRUTH_HISTORY_LEN = 4096

MAV_FRAME_MOCAP_NED = 14       # deprecated in common.xml (this pymavlink calls it MAV_FRAME_RESERVED_14); MAVSDK sends it
ODOMETRY_FRAMES = (MAV_FRAME_MOCAP_NED, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD)
POSE_FRAME_NED, POSE_FRAME_FRD = 1, 2            # VehicleOdometry.msg POSE_FRAME_*
# ODOMETRY child_frame_id -> VehicleOdometry.msg VELOCITY_FRAME_* (NED 1, FRD 2, BODY_FRD 3; else none: 0)
ODOMETRY_VELOCITY_FRAME = {mavlink.MAV_FRAME_LOCAL_NED: 1, mavlink.MAV_FRAME_LOCAL_FRD: 2,
                           mavlink.MAV_FRAME_BODY_FRD: 3}
FUSED_ESTIMATORS = (mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
                    mavlink.MAV_ESTIMATOR_TYPE_VISION, mavlink.MAV_ESTIMATOR_TYPE_VIO)


@dataclass(frozen=True, slots=True)
class VisionSample:
    """One fused sample as PX4's mavlink receiver publishes it on vehicle_visual_odometry (msg/versioned/
    VehicleOdometry.msg): arrival on the vehicle clock, pose frame (1 NED, 2 FRD), position, attitude (w x y z),
    velocity frame (1 NED, 2 FRD, 3 body FRD, 0 none) and velocity, body rates; NaN where the message has none."""

    arrival_s: float
    pose_frame: int
    position_m: Vec3
    q_wxyz: tuple[float, float, float, float]
    velocity_frame: int = 0
    velocity_m_s: Vec3 = (math.nan, math.nan, math.nan)
    rates_rad_s: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """The rigid map plant NED -> local NED: local = R(yaw_rad) plant + translation_ned_m (R about down)."""

    yaw_rad: float = 0.0
    translation_ned_m: Vec3 = (0.0, 0.0, 0.0)

    @classmethod
    def at_origin(cls, origin_plant_ned_m: Vec3) -> "LocalFrame":
        """The local frame with its (0, 0, 0) at `origin_plant_ned_m` and the plant's axes."""
        return cls(0.0, tuple(-float(o) for o in origin_plant_ned_m))

    def vec_to_local(self, v: Vec3) -> Vec3:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

    def vec_to_plant(self, v: Vec3) -> Vec3:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])

    def to_local(self, p_plant: Vec3) -> Vec3:
        r = self.vec_to_local(p_plant)
        return tuple(a + b for a, b in zip(r, self.translation_ned_m))

    def to_plant(self, p_local: Vec3) -> Vec3:
        return self.vec_to_plant(tuple(a - b for a, b in zip(p_local, self.translation_ned_m)))

    def yaw_to_local(self, yaw_rad: float) -> float:
        return wrap_pi(yaw_rad + self.yaw_rad) if self.yaw_rad else yaw_rad

    def yaw_to_plant(self, yaw_rad: float) -> float:
        return wrap_pi(yaw_rad - self.yaw_rad) if self.yaw_rad else yaw_rad

    def quat_to_local(self, q_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """An attitude (body FRD -> plant NED) as body FRD -> local NED: R(yaw) applied first."""
        if self.yaw_rad == 0.0:
            return q_wxyz
        c, s = math.cos(self.yaw_rad / 2.0), math.sin(self.yaw_rad / 2.0)
        w, x, y, z = q_wxyz
        return (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)


class VisionAiding:
    """EKF2's aiding as this shim models it; `param(name)` reads the live parameter table. Feed it the
    vehicle's truth once per tick (`observe`) and the vision samples as they arrive (`fuse`)."""

    def __init__(self, param: Callable[[str], float], boot_state: VehicleState) -> None:
        self._param = param
        self._boot_origin: Vec3 = boot_state.pos_ned_m
        self._history: collections.deque[tuple[float, Vec3, float]] = collections.deque(maxlen=TRUTH_HISTORY_LEN)
        self._frame: LocalFrame | None = None
        self._now_s = boot_state.time_s
        self.last_fusion_s: float | None = None     # vehicle time of the last sample's arrival
        self.samples = 0
        self.last_sample: VisionSample | None = None   # the latest fused sample as received (the flight log's)
        self._valid = False
        self._passing_since_s: float | None = None
        self.observe(boot_state)

    # ------------------------------------------------------------------ configuration
    def _bits(self, name: str) -> int:
        return int(self._param(name))

    @property
    def active(self) -> bool:
        """Vision mode: GNSS position not fused (EKF2_GPS_CTRL bit 0 clear)."""
        return not self._bits("EKF2_GPS_CTRL") & GPS_LONLAT

    @property
    def horizontal(self) -> bool:
        return bool(self._bits("EKF2_EV_CTRL") & EV_HPOS)

    @property
    def height(self) -> bool:
        return bool(self._bits("EKF2_EV_CTRL") & EV_VPOS) or self._bits("EKF2_HGT_REF") == HGT_REF_VISION

    @property
    def yaw(self) -> bool:
        return bool(self._bits("EKF2_EV_CTRL") & EV_YAW)

    # ------------------------------------------------------------------ inputs
    def observe(self, st: VehicleState) -> None:
        """The vehicle's true state after a tick: kept for the sample times, and the validity updated."""
        self._now_s = st.time_s
        h = self._history
        if not h or st.time_s > h[-1][0]:
            h.append((st.time_s, st.pos_ned_m, st.yaw_rad))
        while len(h) > 2 and h[1][0] < st.time_s - TRUTH_HISTORY_S:
            h.popleft()
        self._update_validity(st.time_s)

    def fuse(self, pos_ned_m: Vec3, yaw_rad: float | None, arrival_s: float, sample: VisionSample | None = None) -> None:
        """One vision sample (already checked finite) that arrived at vehicle time `arrival_s` (`sample`: the
        message as received, kept as `last_sample`)."""
        sample_s = arrival_s - self._param("EKF2_EV_DELAY") / 1000.0
        truth_pos, truth_yaw = self._truth_at(sample_s)
        yaw_off = wrap_pi(yaw_rad - truth_yaw) if (self.yaw and yaw_rad is not None) else 0.0
        rotated = LocalFrame(yaw_off).vec_to_local(truth_pos)
        t = [p - r for p, r in zip(pos_ned_m, rotated)]
        if not self.height:           # the barometer's height: the local z origin is where it booted
            t[2] = -self._boot_origin[2]
        self._frame = LocalFrame(yaw_off, (t[0], t[1], t[2]))
        self.last_fusion_s = arrival_s
        self.last_sample = sample
        self.samples += 1
        self._update_validity(max(arrival_s, self._now_s))

    # ------------------------------------------------------------------ outputs
    @property
    def frame(self) -> LocalFrame | None:
        """The plant -> local map of the latest sample (None before the first)."""
        return self._frame

    def aided(self, now_s: float) -> bool:
        """What EKF2 says: a horizontal aiding sample fused within EKF2_NOAID_TOUT."""
        if not (self.horizontal and self.last_fusion_s is not None):
            return False
        return now_s - self.last_fusion_s <= self._param("EKF2_NOAID_TOUT") * 1e-6

    def local_position_valid(self) -> bool:
        """The commander's view (failsafe_flags.local_position_invalid negated), at the last tick."""
        return self._valid if self.active else True

    def global_position_valid(self) -> bool:
        return not self.active

    def _update_validity(self, now_s: float) -> None:
        if self.aided(now_s):
            if self._passing_since_s is None:
                self._passing_since_s = now_s
            if not self._valid and now_s - self._passing_since_s >= POSITION_PROBATION_S:
                self._valid = True
        else:
            self._valid = False
            self._passing_since_s = None

    def _truth_at(self, t_s: float) -> tuple[Vec3, float]:
        """The true position and yaw at vehicle time `t_s`, interpolated in the kept history."""
        h = self._history
        if t_s >= h[-1][0] or len(h) == 1:
            return h[-1][1], h[-1][2]
        if t_s <= h[0][0]:
            return h[0][1], h[0][2]
        for (t0, p0, y0), (t1, p1, y1) in zip(reversed(list(h)[:-1]), reversed(list(h)[1:])):
            if t0 <= t_s <= t1:
                a = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
                return (tuple(u + a * (v - u) for u, v in zip(p0, p1)),
                        wrap_pi(y0 + a * wrap_pi(y1 - y0)))
        return h[-1][1], h[-1][2]


# ================================================================== the MAVLink side
def _not_finite(msg: Any, names: tuple[str, ...]) -> list[str]:
    return [n for n in names if not math.isfinite(getattr(msg, n))]


def on_vision_position_estimate(shim: Any, msg: Any) -> None:
    """VISION_POSITION_ESTIMATE (#102): x y z NED metres, roll pitch yaw rad; fused in vision mode."""
    vision = shim.vision
    if not vision.active:
        shim.ignore(msg)
        return
    bad = _not_finite(msg, ("x", "y", "z", "roll", "pitch", "yaw"))
    if bad:
        shim.refuse(BadInput.VISION, f"VISION_POSITION_ESTIMATE not finite: {', '.join(bad)}")
        return
    shim.counters.vision_samples += 1
    pos = (float(msg.x), float(msg.y), float(msg.z))
    q = quat_from_euler(float(msg.roll), float(msg.pitch), float(msg.yaw))
    vision.fuse(pos, float(msg.yaw), shim.time_s, VisionSample(shim.time_s, POSE_FRAME_NED, pos, q))


def on_odometry(shim: Any, msg: Any) -> None:
    """ODOMETRY (#331) as PX4's mavlink receiver routes it: pose in MOCAP_NED / LOCAL_NED / LOCAL_FRD,
    estimator VISION / VIO / NAIVE / UNKNOWN fused; MOCAP counted and not fused (see the module)."""
    vision = shim.vision
    if not vision.active:
        shim.ignore(msg)
        return
    if msg.frame_id not in ODOMETRY_FRAMES:
        shim.refuse(BadInput.VISION, f"ODOMETRY frame_id {msg.frame_id}, accepted MAV_FRAME_MOCAP_NED (14), "
                                     "LOCAL_NED (1), LOCAL_FRD (20)")
        return
    if msg.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP:
        shim.counters.rx_ignored += 1
        shim.bad_input.report(BadInput.EV_NOT_FUSED, shim.wall_s,
                              "ODOMETRY estimator_type MAV_ESTIMATOR_TYPE_MOCAP: PX4 publishes it as "
                              "vehicle_mocap_odometry, which EKF2 does not fuse; send VISION_POSITION_ESTIMATE "
                              "or estimator_type VISION")
        return
    if msg.estimator_type not in FUSED_ESTIMATORS:
        shim.refuse(BadInput.VISION, f"ODOMETRY estimator_type {msg.estimator_type} unsupported")
        return
    q = tuple(float(v) for v in msg.q)
    bad = _not_finite(msg, ("x", "y", "z")) + (["q"] if not all(math.isfinite(v) for v in q) else [])
    norm = math.sqrt(sum(v * v for v in q)) if not bad else 0.0
    if not bad and not 0.5 < norm < 1.5:
        bad = [f"q (norm {norm:.3g})"]
    if bad:
        shim.refuse(BadInput.VISION, f"ODOMETRY not finite / malformed: {', '.join(bad)}")
        return
    q = tuple(v / norm for v in q)
    yaw = euler_from_quat(q)[2]
    shim.counters.vision_samples += 1
    pos = (float(msg.x), float(msg.y), float(msg.z))
    vel_frame = ODOMETRY_VELOCITY_FRAME.get(msg.child_frame_id, 0)
    vel = (float(msg.vx), float(msg.vy), float(msg.vz)) if vel_frame else (math.nan,) * 3
    rates = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
    pose_frame = POSE_FRAME_FRD if msg.frame_id == mavlink.MAV_FRAME_LOCAL_FRD else POSE_FRAME_NED
    vision.fuse(pos, float(yaw), shim.time_s, VisionSample(shim.time_s, pose_frame, pos, q, vel_frame, vel, rates))


# Consulted by the shim after the receiver's MESSAGE_HANDLERS, and only in vision mode (with GNSS these
# messages stay ignored, as before).
VISION_HANDLERS: dict[int, Callable[[Any, Any], None]] = {
    mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: on_vision_position_estimate,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: on_odometry,
}
