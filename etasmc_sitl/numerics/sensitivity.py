"""The sensitivity study of the numerical study: how the orderings of Table 1 depend on the choices the
paper leaves open, run with the batched compiled kernel (`etasmc_sitl.numerics.batch`). The runs only:
`runlog.sensitivity` writes and reads their tables, `analysis.sensitivity` draws and reports them, and
`etasmc-sitl sensitivity` does all three.

(a) proposed law: tanh slope beta x event threshold tau -> total events, mean consensus error;
(b) Algorithm 37 against its assumed disturbance bound D (0.25x .. 2x the true max |d| over the run, plus the
    bound stated from the form of (37)), and against its two design factors: K1 = k1_factor D,
    rho_b = rho_b_fraction (K1 - D);
(c) events against error (Pareto): the proposed law with tau varied against Algorithm 37 with rho_b varied (and
    Algorithm 27 with eps varied), the fair way to compare event-triggered laws that trade one for the other;
(d) the pure sign() switching of the proposed law (and of Algorithm 37): the chattering of ALGORITHM.md item 7,
    with a short window of follower 1's signals under each switching for the figure.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

import numpy as np
import pandas as pd

from etasmc_sitl.numerics.batch import run_batch
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import Scenario

WINDOW_S = {"tanh": 1.0, "sign": 0.05}   # the sign-chattering windows of follower 1


@dataclass(frozen=True)
class Grids:
    beta: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
    tau: tuple[float, ...] = (0.1, 0.2, 0.35, 0.5, 0.8)
    d_factor: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)   # D / (true max |d|)
    k1_factor: tuple[float, ...] = (1.1, 1.25, 1.5, 2.0, 3.0)
    rho_b_fraction: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 0.9)
    pareto_tau: tuple[float, ...] = (0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.35, 0.5, 0.65, 0.8, 1.0, 1.2)
    pareto_rho_b_fraction: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.98)
    pareto_k1_factor: tuple[float, ...] = (1.5, 2.0)
    pareto_eps: tuple[float, ...] = (0.05, 0.1, 0.2, 0.35, 0.5, 0.8)


# a smoke-test size: every part, a few runs each
QUICK = Grids(beta=(5.0, 10.0, 50.0), tau=(0.2, 0.35), d_factor=(0.5, 1.0), k1_factor=(1.5, 2.0),
              rho_b_fraction=(0.5,), pareto_tau=(0.2, 0.35, 0.8), pareto_rho_b_fraction=(0.3, 0.5, 0.9),
              pareto_k1_factor=(1.5,), pareto_eps=(0.35,))


@dataclass
class SensitivityResult:
    scenario: Scenario
    max_abs_d: float               # true max |d(t)| over the run's samples
    beta_tau: pd.DataFrame
    alg37_D: pd.DataFrame
    pareto: pd.DataFrame
    sign: pd.DataFrame             # per follower
    sign_window: pd.DataFrame      # follower 1's S_x, ideal and applied ut_x, events in a window, per switching

    def tables(self) -> dict[str, pd.DataFrame]:
        """The tables by the names `runlog.sensitivity` writes them under."""
        return {"beta_tau": self.beta_tau, "alg37_D": self.alg37_D, "pareto": self.pareto, "sign": self.sign,
                "sign_window": self.sign_window}

    def summary(self) -> dict:
        """What a report needs of the scenario, as plain values (written beside the tables)."""
        sc = self.scenario
        return {"name": sc.name, "n_followers": sc.n_followers, "max_abs_d": self.max_abs_d,
                "time": {"dt_s": sc.time.dt_s, "duration_s": sc.time.duration_s, "n_samples": sc.time.n_samples},
                "disturbance": {"bound": sc.disturbance.bound},
                "proposed": {"beta": sc.proposed.beta, "tau": sc.proposed.tau, "switching": sc.proposed.switching},
                "alg37": {"disturbance_bound": sc.alg37.disturbance_bound, "k1_factor": sc.alg37.k1_factor,
                          "rho_b_fraction": sc.alg37.rho_b_fraction, "K1": sc.alg37.K1, "rho_b": sc.alg37.rho_b},
                "window_s": dict(WINDOW_S)}


# -- building scenarios ----------------------------------------------------------------------------------

def vary(scenario: Scenario, section: str, **changes) -> Scenario:
    """The scenario with fields of one parameter section ("proposed", "alg37", "alg27") replaced."""
    return dataclasses.replace(scenario, **{section: dataclasses.replace(getattr(scenario, section), **changes)})


def max_abs_disturbance(scenario: Scenario) -> float:
    t = np.arange(scenario.time.n_samples) * scenario.time.dt_s
    return float(np.max(np.linalg.norm(scenario.disturbance.at(t), axis=-1)))


def per_scenario(stats: pd.DataFrame) -> pd.DataFrame:
    """Per-scenario summary of `run_batch`'s per-follower rows."""
    g = stats.groupby("scenario", sort=True)
    return pd.DataFrame({
        "total_events": g["events"].sum(),
        "mean_consensus_error_m": g["mean_consensus_error_m"].mean(),
        "worst_follower_error_m": g["mean_consensus_error_m"].max(),
        "min_inter_event_s": g["min_inter_event_s"].min(),
        "min_inter_event_after_transient_s": g["min_inter_event_after_transient_s"].min(),
    }).reset_index(drop=True)


def _run(rows: list[dict], scenarios: list[Scenario], algorithm: str) -> pd.DataFrame:
    summary = per_scenario(run_batch(scenarios, algorithm))
    return pd.concat([pd.DataFrame(rows), summary], axis=1)


# -- the four parts --------------------------------------------------------------------------------------

def beta_tau_sweep(scenario: Scenario, grids: Grids) -> pd.DataFrame:
    rows, scs = [], []
    for beta in grids.beta:
        for tau in grids.tau:
            rows.append({"beta": beta, "tau": tau})
            scs.append(vary(scenario, "proposed", switching="tanh", beta=beta, tau=tau))
    return _run(rows, scs, "proposed")


def alg37_sweep(scenario: Scenario, grids: Grids, max_abs_d: float) -> pd.DataFrame:
    stated = scenario.disturbance.bound
    bounds = sorted({round(f * max_abs_d, 12) for f in grids.d_factor} | {stated})
    rows, scs = [], []
    for D in bounds:
        for k1 in grids.k1_factor:
            for frac in grids.rho_b_fraction:
                s = vary(scenario, "alg37", disturbance_bound=D, k1_factor=k1, rho_b_fraction=frac)
                rows.append({"D": D, "D_over_max_abs_d": D / max_abs_d,
                             "D_is_stated_bound": bool(np.isclose(D, stated)),
                             "k1_factor": k1, "rho_b_fraction": frac, "K1": s.alg37.K1, "rho_b": s.alg37.rho_b,
                             "D_bounds_d": D >= max_abs_d * (1 - 1e-9),   # D = 1.0 max|d| (rounded) counts
                             "K1_above_max_abs_d": s.alg37.K1 > max_abs_d})
                scs.append(s)
    return _run(rows, scs, "alg37")


def pareto_sweep(scenario: Scenario, grids: Grids) -> pd.DataFrame:
    parts = []
    rows = [{"algorithm": "proposed", "knob": "tau", "value": tau, "beta": scenario.proposed.beta}
            for tau in grids.pareto_tau]
    parts.append(_run(rows, [vary(scenario, "proposed", tau=r["value"]) for r in rows], "proposed"))
    rows, scs = [], []
    for k1 in grids.pareto_k1_factor:
        for frac in grids.pareto_rho_b_fraction:
            s = vary(scenario, "alg37", k1_factor=k1, rho_b_fraction=frac)
            rows.append({"algorithm": "alg37", "knob": "rho_b_fraction", "value": frac, "k1_factor": k1,
                         "D": s.alg37.disturbance_bound, "K1": s.alg37.K1, "rho_b": s.alg37.rho_b})
            scs.append(s)
    parts.append(_run(rows, scs, "alg37"))
    rows = [{"algorithm": "alg27", "knob": "eps", "value": eps} for eps in grids.pareto_eps]
    parts.append(_run(rows, [vary(scenario, "alg27", eps=r["value"]) for r in rows], "alg27"))
    df = pd.concat(parts, ignore_index=True)
    df.insert(1, "source", "c")
    return df


def pareto_table(curves: pd.DataFrame, beta_tau: pd.DataFrame, alg37_D: pd.DataFrame) -> pd.DataFrame:
    """Every run of the study on one events-error plane: the curves of (c) (source "c"), the proposed law's
    beta x tau grid (source "a") and Alg 37's grid with a D that really bounds |d| (source "b"); the flag
    `pareto_optimal` is over all of them (a design whose D does not bound |d| is not an honest Alg 37)."""
    a = beta_tau.assign(algorithm="proposed", source="a", knob="beta,tau", value=np.nan)
    b = alg37_D[alg37_D["D_bounds_d"]].assign(algorithm="alg37", source="b", knob="D,k1_factor,rho_b_fraction",
                                              value=np.nan)
    b = b.drop(columns=["D_over_max_abs_d", "D_is_stated_bound", "D_bounds_d", "K1_above_max_abs_d"])
    df = pd.concat([curves, a, b], ignore_index=True)
    df["pareto_optimal"] = pareto_front(df["total_events"].to_numpy(float), df["mean_consensus_error_m"].to_numpy())
    return df


def pareto_front(events: np.ndarray, error: np.ndarray) -> np.ndarray:
    """True where no other point has both fewer-or-equal events and lower-or-equal error (one strictly)."""
    ev, er = np.asarray(events, float), np.asarray(error, float)
    dominated = ((ev[None, :] <= ev[:, None]) & (er[None, :] <= er[:, None])
                 & ((ev[None, :] < ev[:, None]) | (er[None, :] < er[:, None]))).any(axis=1)
    return ~dominated


def sign_runs(scenario: Scenario) -> pd.DataFrame:
    """Per follower: events of the proposed law and Alg 37 with tanh(beta S) and with sign(S)."""
    parts = []
    T, dur = scenario.time.n_samples, scenario.time.duration_s
    for alg in ("proposed", "alg37"):
        p = getattr(scenario, alg)
        variants = [("tanh", p.beta), ("sign", np.nan)]
        scs = [vary(scenario, alg, switching=sw, **({} if sw == "sign" else {"beta": b})) for sw, b in variants]
        stats = run_batch(scs, alg)
        for k, (sw, beta) in enumerate(variants):
            part = stats[stats["scenario"] == k].drop(columns=["scenario", "sum_consensus_error_m"])
            part.insert(0, "beta", beta)
            part.insert(0, "switching", sw)
            part.insert(0, "algorithm", alg)
            part["events_per_s"] = part["events"] / dur
            part["fraction_of_samples_with_event"] = part["events"] / T
            parts.append(part)
    return pd.concat(parts, ignore_index=True)


def sign_window(scenario: Scenario) -> pd.DataFrame:
    """Follower 1 of the proposed law in a short window from t = min(10 s, half the run), with tanh(beta S)
    and with sign(S): its surface S_x, ideal and applied ut_x, the event flags, and its event count."""
    t_mid = min(10.0, 0.5 * scenario.time.duration_s)
    parts = []
    for sw in ("tanh", "sign"):
        rec = simulate(vary(scenario, "proposed", switching=sw), "proposed")
        w = (rec.t_s >= t_mid) & (rec.t_s <= t_mid + WINDOW_S[sw])
        parts.append(pd.DataFrame({"switching": sw, "t_s": rec.t_s[w], "S_x": rec.S[w, 0, 0],
                                   "ideal_x_m_s": rec.ideal[w, 0, 0], "applied_x_m_s": rec.applied[w, 0, 0],
                                   "event": rec.event[w, 0], "events_in_run": int(rec.event[:, 0].sum())}))
    return pd.concat(parts, ignore_index=True)


def run_sensitivity(scenario: Scenario, grids: Grids = Grids(), *, progress: bool | None = None) -> SensitivityResult:
    """Run the four parts (and the sign() window)."""
    from tqdm import tqdm

    max_d = max_abs_disturbance(scenario)
    steps = [("beta x tau", lambda: beta_tau_sweep(scenario, grids)),
             ("Alg 37 vs D", lambda: alg37_sweep(scenario, grids, max_d)),
             ("Pareto", lambda: pareto_sweep(scenario, grids)),
             ("sign()", lambda: sign_runs(scenario))]
    frames = []
    with tqdm(steps, desc="sensitivity", unit="part", disable=(not progress) if progress is not None else None,
              file=sys.stderr) as bar:
        for name, fn in bar:
            bar.set_postfix_str(name)
            frames.append(fn())
    frames[2] = pareto_table(frames[2], frames[0], frames[1])
    return SensitivityResult(scenario, max_d, *frames, sign_window(scenario))
