"""The plant's acceptance flights, callable from tests and from `benchmarks/plant.py`.

Each function builds its own vehicle(s), flies a scripted manoeuvre on the real JSBSim model and
returns a frozen result of measured numbers; nothing here asserts. Times are vehicle time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from etasmc_sitl.frames import paper_to_ned
from etasmc_sitl.plant import make_vehicle
from etasmc_sitl.plant.interface import Guidance, Setpoint
from etasmc_sitl.plant.wind import WindField

SAMPLE_S = 0.01


def _takeoff(v, alt_m: float, settle_s: float) -> None:
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=alt_m)
    v.advance(settle_s)


@dataclass(frozen=True, slots=True)
class HoverResult:
    alt_err_max_m: float        # max |height - target| over the window
    xy_err_max_m: float         # max horizontal distance from the takeoff point over the window
    guidance: Guidance          # at the end (HOLD after a takeoff)


def fly_hover(aircraft: str = "qav250", *, alt_m: float = 1.0, settle_s: float = 5.0, window_s: float = 10.0,
              **kwargs) -> HoverResult:
    """Take off to alt_m, wait settle_s (from the takeoff command), then watch window_s of HOLD."""
    v = make_vehicle(aircraft, **kwargs)
    spawn = v.state().pos_ned_m
    _takeoff(v, alt_m, settle_s)
    alt_err = xy_err = 0.0
    for _ in range(round(window_s / SAMPLE_S)):
        v.advance(SAMPLE_S)
        s = v.state()
        alt_err = max(alt_err, abs((spawn[2] - s.pos_ned_m[2]) - alt_m))
        xy_err = max(xy_err, math.hypot(s.pos_ned_m[0] - spawn[0], s.pos_ned_m[1] - spawn[1]))
    return HoverResult(alt_err, xy_err, v.state().guidance)


@dataclass(frozen=True, slots=True)
class StepResult:
    rise_s: float               # first time the speed along the axis reaches 90 % of the step
    overshoot_frac: float       # max speed along the axis / step - 1 (0 if never above)
    steady_err_m_s: float       # max |speed - step| over the last `steady_window_s`
    off_axis_dev_m: float       # horizontal step: max |altitude change|; climb: max horizontal drift


def fly_velocity_step(aircraft: str = "qav250", *, axis: int = 0, speed_m_s: float = 2.0, duration_s: float = 6.0,
                      steady_window_s: float = 2.0, **kwargs) -> StepResult:
    """Hover at 1 m, then an offboard velocity setpoint step along NED `axis` (0 north, 1 east,
    2 up: the down component is -speed)."""
    v = make_vehicle(aircraft, **kwargs)
    _takeoff(v, 1.0, 5.0)
    s0 = v.state()
    vel = [0.0, 0.0, 0.0]
    vel[axis] = speed_m_s if axis < 2 else -speed_m_s
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(vel[0], vel[1], vel[2])))
    t0 = v.time_s
    rise = math.inf
    peak = dev = 0.0
    steady = 0.0
    for _ in range(round(duration_s / SAMPLE_S)):
        v.advance(SAMPLE_S)
        s = v.state()
        t = v.time_s - t0
        along = s.vel_ned_m_s[axis] * (1.0 if axis < 2 else -1.0)
        if along >= 0.9 * speed_m_s and rise == math.inf:
            rise = t
        peak = max(peak, along)
        if axis < 2:
            dev = max(dev, abs(s.pos_ned_m[2] - s0.pos_ned_m[2]))
        else:
            dev = max(dev, math.hypot(s.pos_ned_m[0] - s0.pos_ned_m[0], s.pos_ned_m[1] - s0.pos_ned_m[1]))
        if t >= duration_s - steady_window_s - 1e-9:
            steady = max(steady, abs(along - speed_m_s))
    return StepResult(rise, max(0.0, peak / speed_m_s - 1.0), steady, dev)


@dataclass(frozen=True, slots=True)
class WindHoldResult:
    drift_max_m: float            # largest downwind displacement after the wind came on
    drift_end_m: float            # downwind displacement at the end
    force_along_n: float          # drag force along the wind at the end (N, from VehicleState)
    expected_force_n: float       # c x thrust x airspeed (rotor drag) + body drag, at the end
    rotor_k_n_per_m_s: float      # c x thrust at the end
    tilt_into_wind_rad: float     # thrust-vector tilt toward the wind source at the end
    expected_tilt_rad: float      # atan(drag / weight)
    speed_end_m_s: float          # ground speed at the end


def fly_wind_hold(aircraft: str = "qav250", *, wind: WindField, duration_s: float = 10.0, hold_position: bool = False,
                  spawn_ned_m=(0.0, 0.0, 0.0), alt_m: float = 1.0, **kwargs) -> WindHoldResult:
    """Hover calm at alt_m, switch `wind` on, hold zero velocity (or position if hold_position)
    for duration_s; measure along the wind at the vehicle when it came on."""
    v = make_vehicle(aircraft, spawn_ned_m=spawn_ned_m, **kwargs)
    spawn = v.state().pos_ned_m
    if hold_position:
        v.arm()
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=alt_m)
        v.advance(5.0)
        v.set_guidance(Guidance.OFFBOARD)
        v.set_setpoint(Setpoint(pos_ned_m=(spawn[0], spawn[1], spawn[2] - alt_m)))
        v.advance(3.0)
    else:
        _takeoff(v, alt_m, 5.0)
        v.set_guidance(Guidance.OFFBOARD)
        v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0)))
    s0 = v.state()
    v.set_wind(wind)
    w0 = wind.wind_ned_m_s(v.time_s, s0.pos_ned_m)
    wmag = math.hypot(w0[0], w0[1])
    un, ue = (w0[0] / wmag, w0[1] / wmag) if wmag > 0 else (1.0, 0.0)
    drift_max = 0.0
    for _ in range(round(duration_s / SAMPLE_S)):
        v.advance(SAMPLE_S)
        s = v.state()
        drift_max = max(drift_max, (s.pos_ned_m[0] - s0.pos_ned_m[0]) * un + (s.pos_ned_m[1] - s0.pos_ned_m[1]) * ue)
    s = v.state()
    drift_end = (s.pos_ned_m[0] - s0.pos_ned_m[0]) * un + (s.pos_ned_m[1] - s0.pos_ned_m[1]) * ue
    f_along = s.wind_force_ned_n[0] * un + s.wind_force_ned_n[1] * ue
    k = v.rotor_drag_coefficient_n_per_m_s()
    w = s.wind_ned_m_s
    air_n, air_e = w[0] - s.vel_ned_m_s[0], w[1] - s.vel_ned_m_s[1]
    air = air_n * un + air_e * ue
    # rotor drag acts in the rotor plane, tilted by the attitude: its horizontal share is cos(tilt)
    tilt = math.acos(max(-1.0, min(1.0, math.cos(s.roll_rad) * math.cos(s.pitch_rad))))
    body_drag = _body_drag_n(v, air)
    expected = k * air * math.cos(tilt) + body_drag
    # thrust tilt toward the wind source: the body z axis leans against -wind
    qw, qx, qy, qz = s.quat_wxyz
    bz_n, bz_e = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx)
    tilt_into = math.asin(max(-1.0, min(1.0, bz_n * un + bz_e * ue)))
    weight = v.mass_kg * 9.80665
    return WindHoldResult(drift_max, drift_end, f_along, expected, k, tilt_into, math.atan2(f_along, weight),
                          math.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1]))


def _body_drag_n(v, airspeed_m_s: float) -> float:
    """qbar S CD of the airframe's <aerodynamics> (QAV250: 0.0075 m2, CD 1; F450: 0.016129 m2, CD 1)."""
    area = 0.0075 if v.frame.name == "qav250" else 0.016129
    return 0.5 * 1.225 * airspeed_m_s * abs(airspeed_m_s) * area


FAN_PROBE_PAPER_M = (0.0, 1.0, 0.5)


@dataclass(frozen=True, slots=True)
class FanResult:
    probe_ned_m: tuple[float, float, float]
    wind_table_m_s: tuple[float, float, float]      # the table at the vehicle's position
    wind_vehicle_m_s: tuple[float, float, float]    # what the vehicle reports JSBSim applied
    lateral_force_n: float                          # drag along the jet (positive = pushed downstream)
    drift_max_m: float                              # largest downstream displacement, velocity hold
    hold_pos_err_m: float                           # distance from the probe at the end, position hold


def fly_fan_probe(aircraft: str = "qav250", *, fan: WindField, **kwargs) -> FanResult:
    """Near the fan at the paper's probe (0, 1, 0.5): (1) fan on from the start, take off below the
    probe and hold the probe by position control: wind and drag force at the vehicle; (2) hover
    calm under zero-velocity hold, switch the fan on: how far it pushes the vehicle."""
    probe = tuple(float(x) for x in paper_to_ned(FAN_PROBE_PAPER_M))
    ground = (probe[0], probe[1], 0.0)
    v = make_vehicle(aircraft, spawn_ned_m=ground, wind=fan, **kwargs)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=-probe[2])
    v.advance(5.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(pos_ned_m=probe))
    v.advance(8.0)
    s = v.state()
    table = fan.wind_ned_m_s(v.time_s, s.pos_ned_m)
    d = fan.fan.direction_ned if fan.fan is not None else (1.0, 0.0, 0.0)
    lateral = sum(f * c for f, c in zip(s.wind_force_ned_n, d))
    pushed = fly_wind_hold(aircraft, wind=fan, spawn_ned_m=ground, alt_m=-probe[2], **kwargs)
    return FanResult(probe, table, s.wind_ned_m_s, lateral, pushed.drift_max_m, math.dist(s.pos_ned_m, probe))


def real_time_factor(n_vehicles: int, *, sim_s: float = 4.0, aircraft: str = "qav250", wind: WindField | None = None,
                     chunk_s: float = 0.05) -> float:
    """Simulated seconds per wall second for n vehicles stepped round-robin in this process,
    each taking off and hovering (physics at the default rate, inner loop included)."""
    vs = [make_vehicle(aircraft, spawn_ned_m=(2.0 * i, 0.0, 0.0), wind=wind) for i in range(n_vehicles)]
    for v in vs:
        v.arm()
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    steps = round(sim_s / chunk_s)
    t0 = time.perf_counter()
    for _ in range(steps):
        for v in vs:
            v.advance(chunk_s)
    return steps * chunk_s / (time.perf_counter() - t0)


def bare_jsbsim_real_time_factor(aircraft: str = "qav250", *, sim_s: float = 10.0) -> float:
    """The same airframe's FDM with no inner loop at all: JSBSim's own cost at the default physics rate
    (motors at a fixed hover-ish command, sitting on the ground)."""
    from etasmc_sitl.plant.airframes import airframe
    from etasmc_sitl.plant.jsbsim_io import JsbsimFdm
    from etasmc_sitl.plant.jsbsim_vehicle import DEFAULT_PHYSICS_RATE_HZ

    fdm = JsbsimFdm(airframe(aircraft), 1.0 / DEFAULT_PHYSICS_RATE_HZ, spawn_ned_m=(0.0, 0.0, 0.0), yaw_rad=0.0)
    fdm.set_all_motors(0.3)
    run = fdm.run
    n = round(sim_s * DEFAULT_PHYSICS_RATE_HZ)
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    elapsed = time.perf_counter() - t0
    fdm.close()
    return sim_s / elapsed
