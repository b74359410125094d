"""How well a flight's disturbance observer followed the disturbance the simulator applied.

The observer of the proposed law estimates d in xt' = (what drives its model) + d. In flight that is not the
wind itself: the wind's force F acts on the airframe, PX4's velocity loop fights it, and what reaches the
position is a filtered velocity. The comparison is made in the observer's own model: with the vehicle's
closed velocity loop modelled as a first-order lag of time constant T (`[proposed] loop_tau_s`, identified
from the plant's step response by `benchmarks/velocity_loop.py`), v = vm + d with vm' = (u - vm)/T and
v' = (u - v)/T + F/m, so the wind-induced disturbance obeys

    d_wind' = F/m - d_wind / T,

driven by the wind's part of the aerodynamic force over the airframe's mass (sim-ALG.json). The truth
(truth-ALG.csv) has the whole aerodynamic force, which a vehicle moving through still air feels too, and
which the identified loop already contains; the wind's part is taken from the drag law: the force is fitted,
per vehicle and flight, as F = c (w - v) on the horizontal axes (w the wind at the vehicle, v its velocity;
the rotor drag of the plant is linear in the airspeed), and the wind's part is c w (c and the fit's R^2 are
returned, and a poor fit says so). `wind_disturbance` integrates d_wind exactly between truth samples;
`observer_tracking`
compares it, per follower and paper-frame axis, with the dh the law recorded at each tick (correlation,
RMS residual; |d - dh| against |d|). The model leaves out PX4's velocity integrator (it rejects a steady
force over a few seconds), so part of the residual is the model's, and the table says how large it is.
A flight without truth (a real vehicle) has no such table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from etasmc_sitl.frames import ned_to_paper
from etasmc_sitl.runlog import dictionary

FORCE = ["wind_force_north_n", "wind_force_east_n", "wind_force_down_n"]
WIND = ["wind_north_m_s", "wind_east_m_s", "wind_down_m_s"]
VEL = ["vel_north_m_s", "vel_east_m_s", "vel_down_m_s"]
DH = ["dh_x_m_s", "dh_y_m_s", "dh_z_m_s"]
D_WIND = ["d_wind_x_m_s", "d_wind_y_m_s", "d_wind_z_m_s"]
OBSERVER_TRACKING = dictionary.OBSERVER_TRACKING


def drag_fit(g: pd.DataFrame) -> tuple[float, float]:
    """(c, R^2) of F = c (w - v) over the horizontal axes of one vehicle's truth rows (N s/m)."""
    rel = (g[WIND].to_numpy(float) - g[VEL].to_numpy(float))[:, :2].ravel()
    force = g[FORCE].to_numpy(float)[:, :2].ravel()
    denom = float(rel @ rel)
    if denom <= 0:
        return math.nan, math.nan
    c = float(rel @ force) / denom
    ss = float(np.sum((force - force.mean()) ** 2))
    r2 = 1.0 - float(np.sum((force - c * rel) ** 2)) / ss if ss > 0 else math.nan
    return c, r2


def wind_disturbance(truth: pd.DataFrame, mass_kg: Mapping[int, float], loop_tau_s: float) -> pd.DataFrame:
    """Per truth row (sysid, vehicle_time_s): d_wind (paper frame, m/s), the wind's acceleration c w / m
    through the first-order loop model of time constant `loop_tau_s` (zero-order hold between samples,
    exact), with each vehicle's fitted drag coefficient `drag_n_s_m` and the fit's `drag_fit_r2`."""
    if not loop_tau_s > 0:
        raise ValueError(f"loop_tau_s = {loop_tau_s!r}: the velocity loop's time constant must be > 0 s")
    parts = []
    for sysid, g in truth.groupby("sysid", sort=True):
        m = mass_kg.get(int(sysid))
        if m is None or not m > 0:
            continue
        g = g.sort_values("vehicle_time_s")
        t = g["vehicle_time_s"].to_numpy(float)
        c, r2 = drag_fit(g)
        if not math.isfinite(c):
            continue
        acc = ned_to_paper(c * g[WIND].to_numpy(float)) / float(m)
        acc[:, 2] = 0.0          # the fit is horizontal; the jet is horizontal too
        d = np.zeros_like(acc)
        for k in range(1, t.size):
            decay = math.exp(-(t[k] - t[k - 1]) / loop_tau_s)
            d[k] = d[k - 1] * decay + loop_tau_s * (1.0 - decay) * acc[k - 1]
        part = pd.DataFrame({"sysid": int(sysid), "vehicle_time_s": t})
        part[D_WIND] = d
        part["drag_n_s_m"], part["drag_fit_r2"] = c, r2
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
