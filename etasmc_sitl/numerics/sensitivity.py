"""The sensitivity study of the numerical study: how the orderings of Table 1 depend on the choices the
paper leaves open, run with the batched compiled kernel (`etasmc_sitl.numerics.batch`). The runs only:
`runlog.sensitivity` writes and reads their tables, `analysis.sensitivity` draws and reports them, and
`etasmc-sitl sensitivity` does all three. Both laws are swept over their whole set of knobs, so that no
comparison rests on one law's slice:

(a) the proposed law: tanh slope beta x event threshold tau (its two free knobs; the observer and the
    adaptive gains as the scenario sets them), and the same grid with the observer that tracks
    (`observer = "floor"`, ALGORITHM.md), a named variant reported beside the law as printed;
(a') Algorithm 37 at its stated bound D: tanh slope beta x K1 factor (K1 = k1_factor D) x rho_b fraction
    (rho_b = rho_b_fraction (K1 - D)), its three free knobs once D is given;
(b) Algorithm 37 against its assumed bound D (0.25x .. 2x the true max |d| over the run, plus the bound stated
    from the form of (37)), each D with its K1 and rho_b factors;
(c) events against error over every run (Pareto), and each law's best error within an event budget: for a
    budget E, the smallest error among that law's runs with at most E events in total (all followers), with
    Table 1's all-samples mean and with the mean from t = 5 s on (the start-up from 0.5-1.2 m off the slots
    weighs heavily in the first); Algorithm 27 with eps varied for reference;
(d) the pure sign() switching of the proposed law (and of Algorithm 37): the chattering of ALGORITHM.md item 7,
    with a short window of follower 1's signals under each switching for the figure.

Every run of (a), (a') and of (b) with D >= max |d| is an honest design of its law; (b) with D < max |d| is
not (Alg 37's assumption broken) and stays out of (c).
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

import numpy as np
import pandas as pd

from etasmc_sitl.laws import registry
from etasmc_sitl.numerics.batch import BROADCAST_STATS, run_batch
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.runlog.stats import pareto_front

WINDOW_S = {"tanh": 1.0, "sign": 0.05}   # the sign-chattering windows of follower 1
ERRORS = ("mean_consensus_error_m", "mean_consensus_error_after_5s_m")   # the two measures of (c)
LAWS = ("proposed", "alg37", "alg27", "proposed_floor")   # the `law` of pareto.csv, in the budget table


@dataclass(frozen=True)
class Grids:
    beta: tuple[float, ...] = (1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 100.0)
    tau: tuple[float, ...] = (0.02, 0.05, 0.1, 0.15, 0.2, 0.35, 0.5, 0.65, 0.8, 1.0, 1.2)
    alg37_beta: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
    k1_factor: tuple[float, ...] = (1.1, 1.25, 1.5, 2.0, 3.0)
    rho_b_fraction: tuple[float, ...] = (0.02, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9)
    d_factor: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)   # D / (true max |d|)
    d_k1_factor: tuple[float, ...] = (1.1, 1.25, 1.5, 2.0, 3.0)
    d_rho_b_fraction: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 0.9)
    eps: tuple[float, ...] = (0.05, 0.1, 0.2, 0.35, 0.5, 0.8)
    budgets: tuple[float, ...] = (150, 200, 250, 300, 400, 500, 600, 800, 1000, 1250, 1500, 2000, 3000, 5000)


# a smoke-test size: every part, a few runs each
QUICK = Grids(beta=(5.0, 10.0, 50.0), tau=(0.2, 0.35, 0.8), alg37_beta=(10.0, 50.0), k1_factor=(1.5, 2.0),
              rho_b_fraction=(0.3, 0.5, 0.9), d_factor=(0.5, 1.0), d_k1_factor=(1.5,), d_rho_b_fraction=(0.5,),
              eps=(0.35,), budgets=(300, 600, 1000, 2000))


@dataclass
class SensitivityResult:
    scenario: Scenario
    max_abs_d: float               # true max |d(t)| over the run's samples
    beta_tau: pd.DataFrame         # (a)
    alg37_knobs: pd.DataFrame      # (a')
    alg37_D: pd.DataFrame          # (b)
    pareto: pd.DataFrame           # (c) every honest run, flagged
    budget: pd.DataFrame           # (c) each law's best error within an event budget
    sign: pd.DataFrame             # (d) per follower
    sign_window: pd.DataFrame      # (d) follower 1's S_x, ideal and applied ut_x, events in a window

    def tables(self) -> dict[str, pd.DataFrame]:
        """The tables by the names `runlog.sensitivity` writes them under."""
        return {"beta_tau": self.beta_tau, "alg37_knobs": self.alg37_knobs, "alg37_D": self.alg37_D,
                "pareto": self.pareto, "budget": self.budget, "sign": self.sign, "sign_window": self.sign_window}

    def summary(self) -> dict:
        """What a report needs of the scenario, as plain values (written beside the tables)."""
        sc = self.scenario
        return {"name": sc.name, "n_followers": sc.n_followers, "max_abs_d": self.max_abs_d,
                "time": {"dt_s": sc.time.dt_s, "duration_s": sc.time.duration_s, "n_samples": sc.time.n_samples},
                "disturbance": {"bound": sc.disturbance.bound},
                "proposed": {"beta": sc.proposed.beta, "tau": sc.proposed.tau, "switching": sc.proposed.switching,
                             "observer": sc.proposed.observer},
                "alg37": {"disturbance_bound": sc.alg37.disturbance_bound, "k1_factor": sc.alg37.k1_factor,
                          "rho_b_fraction": sc.alg37.rho_b_fraction, "K1": sc.alg37.K1, "rho_b": sc.alg37.rho_b,
                          "beta": sc.alg37.beta, "switching": sc.alg37.switching},
                "window_s": dict(WINDOW_S)}


# -- building scenarios ----------------------------------------------------------------------------------

def vary(scenario: Scenario, algorithm: str, **changes) -> Scenario:
    """The scenario with fields of one algorithm's parameters replaced."""
    return scenario.with_params(algorithm, dataclasses.replace(scenario.params(algorithm), **changes))


def max_abs_disturbance(scenario: Scenario) -> float:
    t = np.arange(scenario.time.n_samples) * scenario.time.dt_s
    return float(np.max(np.linalg.norm(scenario.disturbance.at(t), axis=-1)))


def per_scenario(stats: pd.DataFrame) -> pd.DataFrame:
    """Per-scenario summary of `run_batch`'s per-follower rows."""
    g = stats.groupby("scenario", sort=True)
    return pd.DataFrame({
        "total_events": g["events"].sum(),
        "mean_consensus_error_m": g["mean_consensus_error_m"].mean(),
        "mean_consensus_error_after_5s_m": g["mean_consensus_error_after_5s_m"].mean(),
        "worst_follower_error_m": g["mean_consensus_error_m"].max(),
        "min_inter_event_s": g["min_inter_event_s"].min(),
        "min_inter_event_after_transient_s": g["min_inter_event_after_transient_s"].min(),
    }).reset_index(drop=True)


def _run(rows: list[dict], scenarios: list[Scenario], algorithm: str) -> pd.DataFrame:
    summary = per_scenario(run_batch(scenarios, algorithm))
    return pd.concat([pd.DataFrame(rows), summary], axis=1)


def _alg37_row(s: Scenario) -> dict:
    a = s.alg37
    return {"alg37_beta": a.beta, "alg37_k1_factor": a.k1_factor, "alg37_rho_b_fraction": a.rho_b_fraction,
            "alg37_K1": a.K1, "alg37_rho_b": a.rho_b}


# -- the parts -------------------------------------------------------------------------------------------

def beta_tau_sweep(scenario: Scenario, grids: Grids, observer: str | None = None) -> pd.DataFrame:
    """(a) the proposed law over its knobs beta x tau, with the scenario's observer or `observer`."""
    observer = observer or scenario.proposed.observer
    rows, scs = [], []
    for beta in grids.beta:
        for tau in grids.tau:
            rows.append({"observer": observer, "beta": beta, "tau": tau})
            scs.append(vary(scenario, "proposed", switching="tanh", beta=beta, tau=tau, observer=observer))
    return _run(rows, scs, "proposed")


def alg37_knob_sweep(scenario: Scenario, grids: Grids) -> pd.DataFrame:
    """(a') Alg 37 over its knobs beta x k1_factor x rho_b_fraction, at the stated D."""
    rows, scs = [], []
    for beta in grids.alg37_beta:
        for k1 in grids.k1_factor:
            for frac in grids.rho_b_fraction:
                s = vary(scenario, "alg37", switching="tanh", beta=beta, k1_factor=k1, rho_b_fraction=frac)
                rows.append(_alg37_row(s))
                scs.append(s)
    return _run(rows, scs, "alg37")


def alg37_sweep(scenario: Scenario, grids: Grids, max_abs_d: float) -> pd.DataFrame:
    """(b) Alg 37 against its assumed bound D, with its design factors, at the scenario's beta."""
    stated = scenario.disturbance.bound
    bounds = sorted({round(f * max_abs_d, 12) for f in grids.d_factor} | {stated})
    rows, scs = [], []
    for D in bounds:
        for k1 in grids.d_k1_factor:
            for frac in grids.d_rho_b_fraction:
                s = vary(scenario, "alg37", disturbance_bound=D, k1_factor=k1, rho_b_fraction=frac)
                rows.append({"alg37_D": D, "alg37_D_factor": D / max_abs_d,
                             "D_is_stated_bound": bool(np.isclose(D, stated)), **_alg37_row(s),
                             "D_bounds_d": D >= max_abs_d * (1 - 1e-9),   # D = 1.0 max|d| (rounded) counts
                             "K1_above_max_abs_d": s.alg37.K1 > max_abs_d})
                scs.append(s)
    return _run(rows, scs, "alg37")


def alg27_sweep(scenario: Scenario, grids: Grids) -> pd.DataFrame:
    rows = [{"alg27_eps": eps} for eps in grids.eps]
    return _run(rows, [vary(scenario, "alg27", eps=r["alg27_eps"]) for r in rows], "alg27")


def pareto_table(beta_tau: pd.DataFrame, alg37_knobs: pd.DataFrame, alg37_D: pd.DataFrame,
                 alg27: pd.DataFrame, observer: str = "paper") -> pd.DataFrame:
    """Every honest run of the study on one events-error plane: the proposed law's set (a) (each observer
    variant its own `law`: "proposed" as the scenario sets it, "proposed_floor" the tracking observer), Alg
    37's set (a') and its D grid (b) where D really bounds |d|, and Alg 27's eps curve. `pareto_optimal`: on
    the front of the paper's three laws (all-samples error; the floor variant not counted);
    `front_of_law`: on the front of its own law's runs."""
    law = np.where(beta_tau["observer"] == observer, "proposed", "proposed_" + beta_tau["observer"].astype(str))
    parts = [beta_tau.assign(algorithm="proposed", source="a", law=law),
             alg37_knobs.assign(algorithm="alg37", source="a'", law="alg37"),
             alg37_D[alg37_D["D_bounds_d"]].drop(columns=["alg37_D_factor", "D_is_stated_bound", "D_bounds_d",
                                                          "K1_above_max_abs_d"]).assign(algorithm="alg37",
                                                                                        source="b", law="alg37"),
             alg27.assign(algorithm="alg27", source="c", law="alg27")]
    df = pd.concat(parts, ignore_index=True)
    lead = ["law", "algorithm", "source"]
    df = df[lead + [c for c in df.columns if c not in lead]]
    paper = df["law"].isin(registry.ALGORITHMS)
    df["pareto_optimal"] = False
    df.loc[paper, "pareto_optimal"] = pareto_front(df.loc[paper, "total_events"].to_numpy(float),
                                                   df.loc[paper, "mean_consensus_error_m"].to_numpy())
    df["front_of_law"] = False
    for _, g in df.groupby("law"):
        df.loc[g.index, "front_of_law"] = pareto_front(g["total_events"].to_numpy(float),
                                                       g["mean_consensus_error_m"].to_numpy())
    return df


def _design(r: pd.Series) -> str:
    """A run's knobs in words, for the budget table, by the part of the study it comes from (`source`)."""
    if r["source"] == "a":
        return f"beta={r['beta']:g} tau={r['tau']:g}"
    if r["source"] in ("a'", "b"):
        D = f"D={r['alg37_D']:.3g} " if r["source"] == "b" else ""
        return (f"{D}beta={r['alg37_beta']:g} K1={r['alg37_k1_factor']:g}D "
                f"rho_b={r['alg37_rho_b_fraction']:g}(K1-D)")
    return f"eps={r['alg27_eps']:g}"


def budget_table(pareto: pd.DataFrame, budgets: tuple[float, ...]) -> pd.DataFrame:
    """Per event budget E and error measure: each law's smallest error over its runs with total events <= E,
    the design that gives it, and the proposed law's error over Alg 37's (NaN where a law has no run within E)."""
    rows = []
    for measure in ERRORS:
        for E in budgets:
            row = {"measure": measure, "event_budget": int(E)}
            for alg in LAWS:
                g = pareto[(pareto["law"] == alg) & (pareto["total_events"] <= E)].dropna(subset=[measure])
                if g.empty:
                    row.update({f"{alg}_best_error_m": np.nan, f"{alg}_events": -1, f"{alg}_design": ""})
                    continue
                best = g.loc[g[measure].idxmin()]
                row.update({f"{alg}_best_error_m": float(best[measure]), f"{alg}_events": int(best["total_events"]),
                            f"{alg}_design": _design(best)})
            row["proposed_over_alg37"] = row["proposed_best_error_m"] / row["alg37_best_error_m"]
            rows.append(row)
    return pd.DataFrame(rows)


def sign_runs(scenario: Scenario) -> pd.DataFrame:
    """Per follower: events of the proposed law and Alg 37 with tanh(beta S) and with sign(S)."""
    parts = []
    T, dur = scenario.time.n_samples, scenario.time.duration_s
    for alg in ("proposed", "alg37"):
        p = scenario.params(alg)
        variants = [("tanh", p.beta), ("sign", np.nan)]
        scs = [vary(scenario, alg, switching=sw, **({} if sw == "sign" else {"beta": b})) for sw, b in variants]
        stats = run_batch(scs, alg)
        for k, (sw, beta) in enumerate(variants):
            part = stats[stats["scenario"] == k].drop(columns=["scenario", "sum_consensus_error_m",
                                                            "sum_consensus_error_after_5s_m", *BROADCAST_STATS])
            part.insert(0, "beta", beta)
            part.insert(0, "switching", sw)
            part.insert(0, "algorithm", alg)
            part["event_rate_1_s"] = part["events"] / dur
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
        parts.append(pd.DataFrame({"switching": sw, "t_s": rec.t_s[w], "S_x_m": rec.S[w, 0, 0],
                                   "ideal_x_m_s": rec.ideal[w, 0, 0], "applied_x_m_s": rec.applied[w, 0, 0],
                                   "event": rec.event[w, 0], "events_in_run": int(rec.event[:, 0].sum())}))
    return pd.concat(parts, ignore_index=True)


def run_sensitivity(scenario: Scenario, grids: Grids = Grids(), *, progress: bool | None = None) -> SensitivityResult:
    """Run every part (and the sign() window)."""
    from tqdm import tqdm

    max_d = max_abs_disturbance(scenario)
    variants = [None] + (["floor"] if scenario.proposed.observer != "floor" else [])
    steps = [("proposed beta x tau", lambda: pd.concat([beta_tau_sweep(scenario, grids, v) for v in variants],
                                                       ignore_index=True)),
             ("Alg 37 beta x K1 x rho_b", lambda: alg37_knob_sweep(scenario, grids)),
             ("Alg 37 vs D", lambda: alg37_sweep(scenario, grids, max_d)),
             ("Alg 27 eps", lambda: alg27_sweep(scenario, grids)),
             ("sign()", lambda: sign_runs(scenario))]
    frames = []
    with tqdm(steps, desc="sensitivity", unit="part", disable=(not progress) if progress is not None else None,
              file=sys.stderr) as bar:
        for name, fn in bar:
            bar.set_postfix_str(name)
            frames.append(fn())
    beta_tau, knobs, alg37_D, alg27, sign = frames
    pareto = pareto_table(beta_tau, knobs, alg37_D, alg27, scenario.proposed.observer)
    return SensitivityResult(scenario, max_d, beta_tau, knobs, alg37_D, pareto, budget_table(pareto, grids.budgets),
                             sign, sign_window(scenario))
