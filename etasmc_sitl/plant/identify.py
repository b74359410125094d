"""The closed velocity loop identified from a step: a first-order lag with dead time, and the step's figures.

    from etasmc_sitl.plant.identify import fly_step_response, fit_first_order_dead_time, step_figures
    r = fly_step_response("qav250", velocity_loop="px4_default", axis=0, speed_m_s=1.0)
    fit = fit_first_order_dead_time(r.t_s, r.vel_m_s / r.step_m_s)      # T, L, K of K e^{-Ls} / (T s + 1)
    figs = step_figures(r.t_s, r.vel_m_s / r.step_m_s)                   # 90 % rise, overshoot, settling

What the ground station's velocity command meets: a vehicle hovering in OFFBOARD on a zero-velocity
setpoint gets a velocity setpoint step at t = 0 (vehicle time) and its velocity along the step is sampled;
no MAVLink, no link latency, no law (those add their own delays on top). The model fitted to the
normalised response y(t) = v(t) / step is

    y(t) = 0                                   for t < L
    y(t) = K (1 - exp(-(t - L) / T))           for t >= L          (K e^{-L s} / (T s + 1))

by least squares over `window_s` from the step (the whole record by default): L on a grid of the samples'
spacing refined by golden section, T by golden section on log T, K in closed form (or fixed). A PX4 loop
is not first order (tilt dynamics give the response zero initial slope, which L absorbs; a PI loop against
rotor drag adds a slow integrator tail, which K < 1 over a short window absorbs), so the fit's RMS residual
is part of the answer. `two_point_fit` is the classical cross-check (Smith's method: the 28.3 % and
63.2 % crossings). Pure numpy on arrays; only `fly_step_response` builds a vehicle.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.interface import Guidance, Setpoint

_log = logging.getLogger(__name__)

AXES = {"north": 0, "east": 1, "up": 2}
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
T_MIN_S, T_MAX_S = 1e-3, 100.0


@dataclass(frozen=True, slots=True)
class FirstOrderFit:
    """K e^{-L s} / (T s + 1) fitted to a normalised step response (y = response / step)."""

    time_constant_s: float      # T
    delay_s: float              # L, the dead time
    gain: float                 # K (1.0 when fixed)
    rms_residual: float         # of y, over the fit window (a fraction of the step)
    window_s: float             # the fit used 0 <= t <= window_s

    def response(self, t_s) -> np.ndarray:
        """The model's normalised step response at times `t_s` (s since the step)."""
        t = np.asarray(t_s, float)
        return self.gain * np.where(t >= self.delay_s, 1.0 - np.exp(-(t - self.delay_s) / self.time_constant_s), 0.0)

    @property
    def rise_90_s(self) -> float:
        """The model's 90 % rise time (inf when K <= 0.9): L + T ln(K / (K - 0.9))."""
        if self.gain <= 0.9:
            return math.inf
        return self.delay_s + self.time_constant_s * math.log(self.gain / (self.gain - 0.9))

    def as_dict(self) -> dict[str, float]:
        return {**asdict(self), "model_rise_90_s": self.rise_90_s}


@dataclass(frozen=True, slots=True)
class StepFigures:
    """Figures of a normalised step response, read off the samples (linear interpolation between them)."""

    rise_90_s: float            # first time y reaches 0.9 (inf if never)
    rise_10_90_s: float         # from y = 0.1 to y = 0.9
    overshoot_frac: float       # max(y) - 1, 0 if never above 1
    peak_s: float               # time of max(y)
    settling_2pct_s: float      # last time |y - 1| > 0.02 (inf if still outside at the end)
    final_value: float          # mean y over the last 10 % of the record

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class StepResponse:
    """A flown velocity step: `vel_m_s` along the step's direction at `t_s` (s since the step)."""

    t_s: np.ndarray
    vel_m_s: np.ndarray
    step_m_s: float
    axis: str
    velocity_loop: str
    aircraft: str

    @property
    def normalised(self) -> np.ndarray:
        return self.vel_m_s / self.step_m_s


def _check(t_s, y) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_s, float)
    y = np.asarray(y, float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 5:
        raise ConfigError(f"a step response needs matching 1-D arrays of at least 5 samples; got {t.shape}, {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ConfigError("a step response must be finite")
    if np.any(np.diff(t) <= 0):
        raise ConfigError("the step response's times must increase")
    return t, y


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    above = np.nonzero(y >= level)[0]
    if above.size == 0:
        return math.inf
    k = int(above[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1]))


def step_figures(t_s, y) -> StepFigures:
    """The step's figures from a normalised response `y` (1.0 = the commanded step) at times `t_s`."""
    t, y = _check(t_s, y)
    r10, r90 = _first_crossing(t, y, 0.1), _first_crossing(t, y, 0.9)
    k_peak = int(np.argmax(y))
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    if outside.size == 0:
        settle = float(t[0])
    elif outside[-1] == t.size - 1:
        settle = math.inf
    else:
        settle = float(t[outside[-1] + 1])
    tail = y[int(0.9 * y.size):]
    return StepFigures(r90, r90 - r10, max(0.0, float(y[k_peak]) - 1.0), float(t[k_peak]), settle, float(tail.mean()))


def _golden(f, lo: float, hi: float, iters: int = 60) -> float:
    a, b = lo, hi
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    return (a + b) / 2.0


def fit_first_order_dead_time(t_s, y, *, window_s: float | None = None, gain: float | None = None,
                              max_delay_s: float | None = None) -> FirstOrderFit:
    """Least-squares K e^{-L s} / (T s + 1) to a normalised step response `y` (1.0 = the step) at `t_s`
    (s since the step, t = 0 the step). `window_s`: fit 0 <= t <= window_s (default: all samples); `gain`:
    K fixed (e.g. 1.0, a loop with integral action) or None to fit it; `max_delay_s`: the largest L tried
    (default: the first time y reaches 0.5, the latest a dead time can end)."""
    t, y = _check(t_s, y)
    if window_s is not None:
        if not window_s > 0:
            raise ConfigError(f"window_s = {window_s!r}: expected a number of seconds > 0")
        keep = t <= window_s + 1e-12
        t, y = t[keep], y[keep]
        if t.size < 5:
            raise ConfigError(f"window_s = {window_s!r}: fewer than 5 samples in the window")
    half = _first_crossing(t, y, 0.5)
    if max_delay_s is None:
        if not math.isfinite(half):
            raise ConfigError("the response never reaches half the step: no first-order fit (lengthen the record)")
        max_delay_s = half
    lmax = max(0.0, float(max_delay_s))

    def sse_and_k(T: float, L: float) -> tuple[float, float]:
        phi = np.where(t >= L, 1.0 - np.exp(-(t - L) / T), 0.0)
        if gain is None:
            den = float(phi @ phi)
            k = float(phi @ y) / den if den > 0 else 0.0
        else:
            k = float(gain)
        r = y - k * phi
        return float(r @ r), k

    def best_t(L: float) -> float:
        return math.exp(_golden(lambda lt: sse_and_k(math.exp(lt), L)[0], math.log(T_MIN_S), math.log(T_MAX_S)))

    dt = float(np.median(np.diff(t)))
    grid = np.arange(0.0, lmax + 0.5 * dt, dt) if lmax > 0 else np.array([0.0])
    costs = [sse_and_k(best_t(L), L)[0] for L in grid]
    k0 = int(np.argmin(costs))
    lo, hi = grid[max(0, k0 - 1)], grid[min(len(grid) - 1, k0 + 1)]
    L = _golden(lambda L: sse_and_k(best_t(L), L)[0], lo, hi, iters=30) if hi > lo else float(grid[k0])
    T = best_t(L)
    sse, k = sse_and_k(T, L)
    return FirstOrderFit(T, float(L), k, math.sqrt(sse / t.size), float(t[-1]))


def two_point_fit(t_s, y) -> FirstOrderFit:
    """Smith's two-point first-order-plus-dead-time estimate (K = 1): T = 1.5 (t63 - t28), L = t63 - T,
    from the 28.3 % and 63.2 % crossings of the normalised response. The cross-check of the least-squares fit."""
    t, y = _check(t_s, y)
    t28, t63 = _first_crossing(t, y, 0.283), _first_crossing(t, y, 0.632)
    if not math.isfinite(t63):
        raise ConfigError("the response never reaches 63.2 % of the step: no two-point fit")
    T = 1.5 * (t63 - t28)
    L = max(0.0, t63 - T)
    model = np.where(t >= L, 1.0 - np.exp(-(t - L) / T), 0.0)
    return FirstOrderFit(T, L, 1.0, float(np.sqrt(np.mean((y - model) ** 2))), float(t[-1]))


def _hover_in_offboard(v, hover_alt_m: float, settle_s: float) -> None:
    """Arm, take off to `hover_alt_m`, settle for `settle_s`, then OFFBOARD on a zero-velocity setpoint."""
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=hover_alt_m)
    v.advance(settle_s)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0)))


def fly_step_response(aircraft: str = "qav250", *, velocity_loop: str, axis: str = "north", speed_m_s: float = 1.0,
                      duration_s: float = 6.0, sample_s: float = 0.01, hover_alt_m: float = 1.0,
                      settle_s: float = 5.0, hold_s: float = 1.0, **kwargs) -> StepResponse:
    """Take off to `hover_alt_m`, hold zero velocity in OFFBOARD for `hold_s`, then a velocity setpoint step
    of `speed_m_s` along `axis` ("north", "east" or "up") for `duration_s`, sampled every `sample_s`
    (vehicle time; the first sample is the step's instant, t = 0). `kwargs` go to `make_vehicle`."""
    from etasmc_sitl.plant import make_vehicle

    if axis not in AXES:
        raise ConfigError(f"axis = {axis!r}: accepted values are {', '.join(map(repr, AXES))}")
    if not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise ConfigError(f"speed_m_s = {speed_m_s!r}: expected a number > 0")
    i = AXES[axis]
    sign = -1.0 if i == 2 else 1.0        # "up" is -down
    v = make_vehicle(aircraft, velocity_loop=velocity_loop, **kwargs)
    try:
        _hover_in_offboard(v, hover_alt_m, settle_s)
        v.advance(hold_s)
        cmd = [0.0, 0.0, 0.0]
        cmd[i] = sign * speed_m_s
        ts, vs = [0.0], [sign * v.state().vel_ned_m_s[i]]
        v.set_setpoint(Setpoint(vel_ned_m_s=(cmd[0], cmd[1], cmd[2])))
        t0 = v.time_s
        for _ in range(round(duration_s / sample_s)):
            v.advance(sample_s)
            ts.append(v.time_s - t0)
            vs.append(sign * v.state().vel_ned_m_s[i])
    finally:
        v.close()
    return StepResponse(np.asarray(ts), np.asarray(vs), float(speed_m_s), axis, velocity_loop, aircraft)


@dataclass(frozen=True, slots=True)
class LoopIdentification:
    """One profile's closed velocity loop along one axis: the least-squares fit, the two-point cross-check,
    and the figures read off the samples."""

    fit: FirstOrderFit
    two_point: FirstOrderFit
    figures: StepFigures

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {"fit": self.fit.as_dict(), "two_point": self.two_point.as_dict(), "figures": self.figures.as_dict()}


def identify(response: StepResponse, *, window_s: float | None = None, gain: float | None = None) -> LoopIdentification:
    """Fit, cross-check and figures of a flown step (`fit_first_order_dead_time`'s `window_s` and `gain`)."""
    y = response.normalised
    return LoopIdentification(fit_first_order_dead_time(response.t_s, y, window_s=window_s, gain=gain),
                              two_point_fit(response.t_s, y), step_figures(response.t_s, y))


# ----------------------------------------------------------------- the loop's answer to the wind
WIND_RESPONSE_S = 30.0        # long enough for PX4's velocity integrator to take a steady wind's push back
WIND_SAMPLE_S = 0.05          # the simulator's truth rows come at 20 Hz


@dataclass(frozen=True, slots=True)
class WindResponse:
    """How a vehicle's closed velocity loop answers the wind: its ground velocity along a horizontal axis per
    m/s of a wind step along it, sampled every `sample_s` from the step (t = 0), the setpoint held at zero.
    The loop is linear enough in the wind (the rotor drag is linear in the airspeed) that superposition of
    steps gives the velocity the wind put on the vehicle under any wind history (runlog.observer):
    the wind-induced disturbance the flight observer should estimate, with PX4's velocity integrator
    in it (which takes a steady wind's push back over some seconds)."""

    aircraft: str
    velocity_loop: str                # the profile the vehicle started from
    params: tuple[tuple[str, float], ...]   # PX4 parameters set over it (the simulator's --param, --velocity-loop)
    sample_s: float
    north: tuple[float, ...]          # velocity north per m/s of wind north
    east: tuple[float, ...]           # velocity east per m/s of wind east

    def as_dict(self) -> dict:
        return {"aircraft": self.aircraft, "velocity_loop": self.velocity_loop, "params": dict(self.params),
                "sample_s": self.sample_s, "north": [round(x, 7) for x in self.north],
                "east": [round(x, 7) for x in self.east]}


def fly_wind_step_response(aircraft: str = "qav250", *, velocity_loop: str, axis: str = "north",
                           wind_m_s: float = 1.0, duration_s: float = WIND_RESPONSE_S,
                           sample_s: float = WIND_SAMPLE_S, hover_alt_m: float = 1.0, settle_s: float = 5.0,
                           hold_s: float = 1.0, **kwargs) -> StepResponse:
    """Take off to `hover_alt_m`, hold zero velocity in OFFBOARD, then a uniform wind step of `wind_m_s`
    along `axis` ("north" or "east") with the setpoint still zero, for `duration_s`, sampled every
    `sample_s` from the step (t = 0): the vehicle's velocity along the axis (`step_m_s` is the wind's)."""
    from etasmc_sitl.plant import make_vehicle
    from etasmc_sitl.plant.wind import GustInterpolation, GustTable, WindField

    if axis not in ("north", "east"):
        raise ConfigError(f"axis = {axis!r}: accepted values are 'north', 'east' (the wind response is horizontal)")
    if not (math.isfinite(wind_m_s) and wind_m_s > 0):
        raise ConfigError(f"wind_m_s = {wind_m_s!r}: expected a number > 0")
    i = AXES[axis]
    t_step = settle_s + hold_s
    gust = [0.0, 0.0, 0.0]
    gust[i] = wind_m_s
    field = WindField(gusts=GustTable((0.0, t_step), ((0.0, 0.0, 0.0), tuple(gust)), GustInterpolation.STEP),
                      description=f"a {wind_m_s:g} m/s step {axis} at {t_step:g} s")
    v = make_vehicle(aircraft, velocity_loop=velocity_loop, wind=field, **kwargs)
    try:
        _hover_in_offboard(v, hover_alt_m, settle_s)
        v.advance(t_step - v.time_s)
        t0 = v.time_s
        ts, vs = [], []
        for _ in range(round(duration_s / sample_s) + 1):
            ts.append(v.time_s - t0)
            vs.append(v.state().vel_ned_m_s[i])
            v.advance(sample_s)
    finally:
        v.close()
    return StepResponse(np.asarray(ts), np.asarray(vs), float(wind_m_s), axis, velocity_loop, aircraft)


_WIND_RESPONSES: dict[tuple, WindResponse] = {}
CACHE_ENV = "ETASMC_CACHE_DIR"    # where flown wind responses are kept (default: $XDG_CACHE_HOME/etasmc_sitl)


def cache_dir() -> Path:
    """The folder of the wind responses flown before: $ETASMC_CACHE_DIR, else $XDG_CACHE_HOME/etasmc_sitl (else
    ~/.cache/etasmc_sitl)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "etasmc_sitl"


def _fingerprint(aircraft: str) -> str:
    """What a flown wind response depends on besides its key: the plant's code (every module of this package),
    the airframe's files and JSBSim's version. A change to any of them flies the response anew."""
    import jsbsim

    from etasmc_sitl.resources import data_dir

    h = hashlib.sha256(str(getattr(jsbsim, "__version__", "")).encode())
    files = sorted(Path(__file__).parent.glob("*.py"))
    folder = data_dir("aircraft") / aircraft
    if folder.is_dir():
        files += sorted(p for p in folder.rglob("*") if p.is_file())
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _cached(key: tuple) -> tuple[Path | None, WindResponse | None]:
    """(its file in cache_dir(), the response kept there or None). No usable cache folder: (None, None)."""
    aircraft, velocity_loop, over = key
    digest = hashlib.sha256(json.dumps([aircraft, velocity_loop, over, WIND_SAMPLE_S, WIND_RESPONSE_S,
                                        _fingerprint(aircraft)]).encode()).hexdigest()[:32]
    path = cache_dir() / f"wind_response-{digest}.json"
    try:
        d = json.loads(path.read_text())
        return path, WindResponse(aircraft, velocity_loop, over, float(d["sample_s"]), tuple(map(float, d["north"])),
                                  tuple(map(float, d["east"])))
    except FileNotFoundError:
        return path, None
    except (OSError, ValueError, KeyError, TypeError):
        return path, None          # unreadable or from another version: flown anew and written over


def _keep(path: Path, response: WindResponse) -> None:
    """Write `response` to `path` whole or not at all (a concurrent reader never sees half a file); a cache that
    cannot be written only costs the next process the flight."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"sample_s": response.sample_s, "north": list(response.north),
                                   "east": list(response.east)}))
        os.replace(tmp, path)
    except OSError as exc:
        _log.debug("wind response not cached at %s: %s", path, exc)


def wind_response(aircraft: str, velocity_loop: str, params: Mapping[str, float] | None = None) -> WindResponse:
    """The `WindResponse` of the airframe on the profile with `params` (PX4 names the plant knows) over it:
    1 m/s steps north and east, flown once per key (deterministic; about a second of wall time) and kept in
    `cache_dir()`, keyed also by the plant's code, the airframe's files and JSBSim's version (`_fingerprint`), so
    later processes read it instead of flying it."""
    over = tuple(sorted((str(k), float(v)) for k, v in (params or {}).items()))
    key = (aircraft, velocity_loop, over)
    if key not in _WIND_RESPONSES:
        path, response = _cached(key)
        if response is None:
            kw = {"params": dict(over)} if over else {}
            n, e = (fly_wind_step_response(aircraft, velocity_loop=velocity_loop, axis=a, **kw)
                    for a in ("north", "east"))
            response = WindResponse(aircraft, velocity_loop, over, WIND_SAMPLE_S,
                                    tuple(n.normalised.tolist()), tuple(e.normalised.tolist()))
            if path is not None:
                _keep(path, response)
        _WIND_RESPONSES[key] = response
    return _WIND_RESPONSES[key]
