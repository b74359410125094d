"""How well a flight's disturbance observer followed the disturbance the simulator applied.

The observer of the proposed law estimates d in xt' = (what drives its model) + d. In flight that is not the
wind itself: the wind pushes the airframe, PX4's velocity loop fights it (its integrator takes a steady
wind's push back over some seconds), and what reaches the position is the velocity the loop let through.
That velocity is the wind-induced disturbance: `wind_disturbance` computes it from the wind at each vehicle
(truth-ALG.csv) and the vehicles' identified answer to a wind step (`wind_response` in the simulator's stop
record sim-ALG.json: plant.identify.WindResponse, the ground velocity per m/s of a wind step north and east,
flown on the side for the PX4 parameters the vehicles started with), by superposing the wind's steps
through it (the loop is linear enough in the wind: the rotor drag is linear in the airspeed).
It is the same whatever the observer's own model is (the paper's single integrator, or the loop model of
`observer = "loop"`): with the command's effect modelled exactly, the rest of the vehicle's velocity is this
signal. `observer_tracking` compares it, per follower and paper-frame axis, with the dh the law recorded at
each tick (correlation, RMS residual; |d - dh| against |d|). What the observer's model gets wrong about the
command's effect (a first-order model of a loop that is not first order) is part of the residual.
A flight without truth (a real vehicle) has no such table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import ned_to_paper
from etasmc_sitl.runlog import dictionary

WIND = ["wind_north_m_s", "wind_east_m_s", "wind_down_m_s"]
DH = ["dh_x_m_s", "dh_y_m_s", "dh_z_m_s"]
D_WIND = ["d_wind_x_m_s", "d_wind_y_m_s", "d_wind_z_m_s"]
OBSERVER_TRACKING = dictionary.OBSERVER_TRACKING


def _kernels(response: Mapping) -> tuple[float, np.ndarray, np.ndarray]:
    """(sample_s, north, east) of a stop record's `wind_response`, checked."""
    try:
        dt = float(response["sample_s"])
        north, east = (np.asarray(response[a], float) for a in ("north", "east"))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"wind_response {str(response)[:80]}: {exc!r}; expected sample_s and the north and east "
                          "step responses (the simulator's stop record)") from None
    if not (dt > 0 and north.ndim == 1 and north.shape == east.shape and north.size >= 2
            and np.isfinite(north).all() and np.isfinite(east).all()):
        raise ConfigError(f"wind_response: sample_s {dt!r} must be > 0 and north/east finite, of one length >= 2 "
                          f"(got {north.shape}, {east.shape})")
    return dt, north, east


def wind_induced_velocity(t_s, wind_ne_m_s, response: Mapping) -> np.ndarray:
    """The ground velocity (north, east), (M, 2), the wind at the vehicle, `wind_ne_m_s` (M, 2) at increasing
    times `t_s` (M,), put on a vehicle whose loop answers as `response` (a stop record's `wind_response`):
    the wind resampled every `sample_s`, its steps (the first sample's a step from calm) superposed through
    the step responses, past their end taken as settled at their last value, read back at `t_s`."""
    dt, north, east = _kernels(response)
    t = np.asarray(t_s, float)
    w = np.asarray(wind_ne_m_s, float)
    if t.ndim != 1 or w.shape != (t.size, 2) or t.size == 0:
        raise ConfigError(f"wind_induced_velocity: times {t.shape} and wind {w.shape}: expected (M,) and (M, 2)")
    if np.any(np.diff(t) <= 0):
        raise ConfigError("wind_induced_velocity: times must increase")
    grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    out = np.zeros((t.size, 2))
    for c, k in enumerate((north, east)):
        steps = np.diff(np.interp(grid, t, w[:, c]), prepend=0.0)
        v = np.convolve(steps, k)[:grid.size]
        if grid.size > k.size:
            v[k.size:] += k[-1] * np.cumsum(steps)[: grid.size - k.size]
        out[:, c] = np.interp(t, grid, v)
    return out


def wind_disturbance(truth: pd.DataFrame, response: Mapping) -> pd.DataFrame:
    """Per truth row (sysid, vehicle_time_s): d_wind (paper frame, m/s), the ground velocity the wind put
    on the vehicle (`wind_induced_velocity`; horizontal: z is 0, the jet is horizontal)."""
    parts = []
    for sysid, g in truth.groupby("sysid", sort=True):
        g = g.sort_values("vehicle_time_s").drop_duplicates("vehicle_time_s")
        t = g["vehicle_time_s"].to_numpy(float)
        if t.size == 0:
            continue
        ne = wind_induced_velocity(t, g[WIND[:2]].to_numpy(float), response)
        d = ned_to_paper(np.column_stack([ne, np.zeros(t.size)]))
        part = pd.DataFrame({"sysid": int(sysid), "vehicle_time_s": t})
        part[D_WIND] = d
        parts.append(part)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["sysid", "vehicle_time_s", *D_WIND])


def observer_tracking(records: pd.DataFrame, d_wind: pd.DataFrame, *, algorithm: str | None = None) -> pd.DataFrame:
    """Per (algorithm, follower) with an observer (finite dh): d_wind interpolated at the law's ticks against
    the recorded dh; columns of `OBSERVER_TRACKING` in the data dictionary."""
    rows = []
    recs = records if algorithm is None else records[records["algorithm"] == algorithm]
    for (alg, f), g in recs.groupby(["algorithm", "follower"], sort=True):
        dh = g[DH].to_numpy(float)
        if not np.isfinite(dh).all() or g.empty:
            continue
        sysid = int(g["sysid"].iloc[0])
        d = d_wind_at_ticks(g, d_wind)
        if not np.isfinite(d).all():          # no wind record of this vehicle
            continue
        res = d - dh
        row = {"algorithm": alg, "follower": int(f), "sysid": sysid,
               "mean_abs_d_m_s": float(np.linalg.norm(d, axis=1).mean()),
               "mean_abs_d_minus_dh_m_s": float(np.linalg.norm(res, axis=1).mean())}
        for c, a in enumerate("xyz"):
            ok = np.std(d[:, c]) > 0 and np.std(dh[:, c]) > 0
            row[f"corr_d_dh_{a}"] = float(np.corrcoef(d[:, c], dh[:, c])[0, 1]) if ok else math.nan
            row[f"rms_d_minus_dh_{a}_m_s"] = float(np.sqrt(np.mean(res[:, c] ** 2)))
            row[f"rms_d_{a}_m_s"] = float(np.sqrt(np.mean(d[:, c] ** 2)))
        rows.append(row)
    return pd.DataFrame(rows, columns=[c for c in dictionary.columns(OBSERVER_TRACKING) if c != "run"])


def d_wind_at_ticks(records: pd.DataFrame, d_wind: pd.DataFrame) -> np.ndarray:
    """d_wind (N_records, 3) at each record's vehicle time (NaN where its vehicle has none): for figures."""
    out = np.full((len(records), 3), np.nan)
    for sysid, g in records.groupby("sysid"):
        w = d_wind[d_wind["sysid"] == int(sysid)]
        if w.empty:
            continue
        idx = records.index.get_indexer(g.index)
        tw = w["vehicle_time_s"].to_numpy(float)
        for c, col in enumerate(D_WIND):
            out[idx, c] = np.interp(g["vehicle_time_s"].to_numpy(float), tw, w[col].to_numpy(float))
    return out


def write_observer_tracking(table: pd.DataFrame, path) -> None:
    dictionary.check(OBSERVER_TRACKING, table.columns)
    table.to_csv(path, index=False, float_format="%.6g")
