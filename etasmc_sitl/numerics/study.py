"""The numerical study of the paper: run the algorithms on a scenario, compute Table 1 and the Theorem 1 /
Theorem 2 figures. `etasmc-sitl table1` writes them (`runlog.study`) and draws them (`analysis`)."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from etasmc_sitl.laws import broadcast
from etasmc_sitl.laws.bounds import theorem1_omega, theorem2_gamma
from etasmc_sitl.laws.power import fracpow
from etasmc_sitl.laws.proposed import switch
from etasmc_sitl.laws import registry
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.numerics.sensitivity import max_abs_disturbance
from etasmc_sitl.runlog.records import RunRecord
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS, TRANSIENT_S, broadcast_stats, follower_stats

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

@dataclass
class StudyResult:
    """The records of every algorithm and their statistics. The frames are built on first use (pandas is
    imported then)."""

    scenario: Scenario
    records: dict[str, RunRecord]
    table1_rows: list[dict]       # one per (algorithm, follower): TABLE1_COLUMNS and more
    zeno_rows: list[dict]         # per follower of the proposed law: bound, gaps, violations
    theorem1_omega: float
    observer_rows: list[dict] = dataclasses.field(default_factory=list)   # per follower: |d - dh|
    alg37_design_rows: list[dict] = dataclasses.field(default_factory=list)   # per (design, follower)
    broadcast_rows: list[dict] = dataclasses.field(default_factory=list)  # per (algorithm, follower)

    def summary(self) -> dict:
        """summary.json's values."""
        sc = self.scenario
        return {"theorem1_omega": self.theorem1_omega, "switching": sc.proposed.switching, "beta": sc.proposed.beta,
                "alg37_K1": sc.alg37.K1, "alg37_rho_b": sc.alg37.rho_b}

    @cached_property
    def table1(self) -> pd.DataFrame:
        """Table 1, exactly TABLE1_COLUMNS."""
        import pandas as pd

        return pd.DataFrame(self.table1_rows).reindex(columns=TABLE1_COLUMNS)

    @cached_property
    def zeno(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(self.zeno_rows)


def zeno_check(scenario: Scenario, rec: RunRecord) -> list[dict]:
    """Theorem 2's bound per event of the proposed law (`rec`), against the measured gaps: a row per follower."""
    p = scenario.params(rec.algorithm)
    graph = scenario.graph.graph
    omega_norm = float(np.max(p.mu / (graph.n_neighbours + 1)))
    lpb_norm = float(np.linalg.norm(graph.l_plus_b, 2))
    q_eta = fracpow(rec.q, p.eta_value)
    sw = switch(rec.S, p.switching, p.beta)
    rows = []
    for i in range(rec.n_followers):
        ev = rec.event[:, i]
        idx = np.flatnonzero(ev)
        if p.switching == "tanh":
            gamma = theorem2_gamma(eta=p.eta_value, n=3, omega_norm=omega_norm, lpb_norm=lpb_norm, beta=p.beta,
                                   lambda_norm=float(np.max(p.lambda_diag)), q_eta=q_eta[:, i], rho=rec.rho[:, i],
                                   sw=sw[:, i], S=rec.S[:, i], dh=rec.dh[:, i], d=rec.disturbance,
                                   lambda_diag=p.lambda_diag, dt_s=rec.dt_s, events=ev)
            bound_k = p.tau / gamma
        else:  # sign(): the bound's beta is infinite, the bound is zero
            bound_k = np.zeros(idx.size)
        gaps = np.diff(rec.t_s[idx])
        violations = int(np.sum(gaps < bound_k[:-1] - 1e-12))
        after = gaps[rec.t_s[idx[1:]] > TRANSIENT_S]
        rows.append({
            "follower": i + 1,
            "inter_event_bound_s": float(bound_k.min()) if bound_k.size else np.nan,
            "min_inter_event_s": float(gaps.min()) if gaps.size else np.nan,
            "min_inter_event_after_transient_s": float(after.min()) if after.size else np.nan,
            "min_gap_samples_after_transient": int(round(after.min() / rec.dt_s)) if after.size else -1,
            "events_before_transient": int(np.sum(rec.t_s[idx] < TRANSIENT_S)),
            "gaps_below_their_bound": violations,
        })
    return rows


def observer_check(scenario: Scenario, rec: RunRecord) -> list[dict]:
    """How well the proposed law's disturbance observer tracks the disturbance it estimates: per follower,
    after the transient, the mean, RMS and max of |d - dh| against the mean |d|, and per axis the
    correlation of dh with d. (The observer of (4)-(5) estimates d on the relative dynamics; here d is
    the same for every follower.)"""
    after = rec.t_s > TRANSIENT_S
    if not after.any():                              # a run no longer than the transient: nothing to judge
        return []
    d = rec.disturbance[after]                       # (T, 3)
    d_norm = np.linalg.norm(d, axis=-1)
    rows = []
    for i in range(rec.n_followers):
        dh = rec.dh[after, i]
        err = np.linalg.norm(d - dh, axis=-1)
        row = {"follower": i + 1, "observer": scenario.params(rec.algorithm).observer,
               "mean_abs_d_m_s": float(d_norm.mean()), "mean_abs_d_minus_dh_m_s": float(err.mean()),
               "rms_abs_d_minus_dh_m_s": float(np.sqrt(np.mean(err ** 2))),
               "max_abs_d_minus_dh_m_s": float(err.max())}
        for c, axis in enumerate("xyz"):
            ok = np.std(d[:, c]) > 0 and np.std(dh[:, c]) > 0
            row[f"corr_d_dh_{axis}"] = float(np.corrcoef(d[:, c], dh[:, c])[0, 1]) if ok else float("nan")
        rows.append(row)
    return rows


def broadcast_check(scenario: Scenario, rec: RunRecord) -> list[dict]:
    """The followers' messages to their neighbours, a row per follower: how many, the gaps between them, and in
    event mode the broadcast trigger's Zeno bound c0 / max |dxt_i/dt| (laws.broadcast: the broadcast error
    starts at 0 and grows no faster than xt_i moves, dxt_i/dt = applied + d), NaN without one (continuous
    mode, c0 = 0, or a follower no one hears)."""
    comm = scenario.communication
    heard = broadcast.listened(scenario.graph.graph.adjacency)
    speed = np.linalg.norm(rec.applied + rec.disturbance[:, None, :], axis=-1)      # (T, N)
    rows = []
    for i in range(rec.n_followers):
        st = broadcast_stats(rec.broadcast[:, i], rec.t_s)
        bound = comm.c0_m / float(speed[:, i].max()) if comm.event and comm.c0_m > 0 and heard[i] else np.nan
        rows.append({"algorithm": rec.algorithm, "follower": i + 1, "communication": comm.mode,
                     "heard": bool(heard[i]), **st, "zeno_bound_s": bound,
                     "broadcast_rate_1_s": st["broadcasts"] / float(rec.t_s[-1] - rec.t_s[0] + rec.dt_s)})
    return rows


ALG37_DESIGNS = ("stated D", "D = max |d|")


def alg37_designs(scenario: Scenario, stated: RunRecord, engine: str) -> list[dict]:
    """Alg 37 (the law of `stated`, whose design needs a bound D) at two design points, by its rule
    (K1 = k1_factor D, rho_b = rho_b_fraction (K1 - D)): D as the scenario states it (Table 1's run, `stated`)
    and D = the true max |d(t)| over the run, the least D its assumption allows. A row per (design, follower)."""
    alg = stated.algorithm
    max_d = max_abs_disturbance(scenario)
    true_d = scenario.with_params(alg, dataclasses.replace(scenario.params(alg), disturbance_bound=max_d))
    rows = []
    for design, sc, rec in ((ALG37_DESIGNS[0], scenario, stated),
                            (ALG37_DESIGNS[1], true_d, simulate(true_d, alg, engine))):
        err = np.linalg.norm(rec.xt, axis=-1)
        p = sc.params(alg)
        for i in range(rec.n_followers):
            st = follower_stats(rec.event[:, i], err[:, i], rec.t_s, transient_s=TRANSIENT_S)
            rows.append({"design": design, "follower": i + 1, "alg37_D": p.disturbance_bound,
                         "alg37_K1": p.K1, "alg37_rho_b": p.rho_b, "events": st["events"],
                         "mean_consensus_error_m": st["mean_consensus_error_m"],
                         "mean_consensus_error_after_5s_m": st["mean_consensus_error_after_5s_m"]})
    return rows


def run_study(scenario: Scenario, *, engine: str = "numba", algorithms: tuple[str, ...] = ALGORITHMS) -> StudyResult:
    for a in algorithms:
        registry.check(a)
    records = {alg: simulate(scenario, alg, engine) for alg in algorithms}
    proposed = registry.proposed_law().name          # Theorems 1 and 2 and the observer are the proposed law's
    zeno: list[dict] = []
    omega = np.nan
    if proposed in records:
        zeno = zeno_check(scenario, records[proposed])
        K_star = np.nanmax(records[proposed].K, axis=(0, 1))
        p = scenario.params(proposed)
        omega = theorem1_omega(np.asarray(p.alpha), K_star, p.lambda_diag)
    bound = {z["follower"]: z["inter_event_bound_s"] for z in zeno}
    rows, broadcasts = [], []
    for alg, rec in records.items():
        err = np.linalg.norm(rec.xt, axis=-1)
        sent = broadcast_check(scenario, rec)
        broadcasts += sent
        for i in range(rec.n_followers):
            s = follower_stats(rec.event[:, i], err[:, i], rec.t_s, transient_s=TRANSIENT_S)
            rows.append({"algorithm": alg, "follower": i + 1, **s,
                         "inter_event_bound_s": bound.get(i + 1, np.nan) if alg == proposed else np.nan,
                         "broadcasts": sent[i]["broadcasts"]})
    observer = observer_check(scenario, records[proposed]) if proposed in records else []
    designs = [row for alg, rec in records.items() if registry.law(alg).needs_disturbance_bound
               for row in alg37_designs(scenario, rec, engine)]
    return StudyResult(scenario, records, rows, zeno, omega, observer, designs, broadcasts)
