"""The numerical study of the paper: run the three algorithms on a scenario, compute Table 1 and the
Theorem 1 / Theorem 2 figures, and write a run folder."""

from __future__ import annotations

import datetime as _dt
import json
import logging
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.bounds import theorem1_omega, theorem2_gamma
from etasmc_sitl.laws.power import fracpow
from etasmc_sitl.laws.proposed import switch
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.runlog.records import RunRecord
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS, TRANSIENT_S, follower_stats

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

# The paper's Table 1, per follower 1..5: events, max gap s, min gap s, mean consensus error m.
PAPER_TABLE1 = {
    "proposed": ([128, 112, 118, 105, 129], [0.727, 0.617, 0.766, 0.894, 0.824],
                 [0.018, 0.060, 0.053, 0.063, 0.017], [0.0512, 0.0370, 0.0513, 0.0537, 0.0593]),
    "alg27": ([392, 355, 335, 297, 295], [0.466, 0.376, 0.456, 0.854, 0.598],
              [0.005, 0.006, 0.006, 0.015, 0.013], [0.3199, 0.2691, 0.4388, 0.5361, 0.4591]),
    "alg37": ([336, 351, 324, 325, 331], [0.401, 0.352, 0.393, 0.409, 0.407],
              [0.025, 0.015, 0.020, 0.014, 0.081], [0.1185, 0.0854, 0.1065, 0.0931, 0.1286]),
}


def paper_table1() -> pd.DataFrame:
    import pandas as pd

    rows = []
    for alg, (ev, mx, mn, err) in PAPER_TABLE1.items():
        for i in range(5):
            rows.append({"algorithm": alg, "follower": i + 1, "events": ev[i], "max_inter_event_s": mx[i],
                         "min_inter_event_s": mn[i], "mean_consensus_error_m": err[i]})
    return pd.DataFrame(rows)


@dataclass
class StudyResult:
    """The records of every algorithm and their statistics. The frames are built on first use (pandas is
    imported then: `write_run` does it while the figures render in another process)."""

    scenario: Scenario
    records: dict[str, RunRecord]
    table1_rows: list[dict]       # one per (algorithm, follower): TABLE1_COLUMNS and more
    zeno_rows: list[dict]         # per follower of the proposed law: bound, gaps, violations
    theorem1_omega: float
    _cache: dict = field(default_factory=dict, repr=False)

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
    """Theorem 2's bound per event of the proposed law, against the measured gaps: a row per follower."""
    p = scenario.proposed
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


def run_study(scenario: Scenario, *, engine: str = "numba", algorithms: tuple[str, ...] = ALGORITHMS) -> StudyResult:
    unknown = [a for a in algorithms if a not in ALGORITHMS]
    if unknown:
        raise ConfigError(f"algorithms {unknown}: accepted are {', '.join(ALGORITHMS)}")
    records = {alg: simulate(scenario, alg, engine) for alg in algorithms}
    zeno: list[dict] = []
    omega = np.nan
    if "proposed" in records:
        zeno = zeno_check(scenario, records["proposed"])
        K_star = np.nanmax(records["proposed"].K, axis=(0, 1))
        omega = theorem1_omega(np.asarray(scenario.proposed.alpha), K_star, scenario.proposed.lambda_diag)
    bound = {z["follower"]: z["inter_event_bound_s"] for z in zeno}
    rows = []
    for alg, rec in records.items():
        err = np.linalg.norm(rec.xt, axis=-1)
        for i in range(rec.n_followers):
            s = follower_stats(rec.event[:, i], err[:, i], rec.t_s, transient_s=TRANSIENT_S)
            rows.append({"algorithm": alg, "follower": i + 1, **s,
                         "inter_event_bound_s": bound.get(i + 1, np.nan) if alg == "proposed" else np.nan})
    return StudyResult(scenario, records, rows, zeno, omega)


def default_out_dir(kind: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return Path("runs") / f"{kind}-{stamp}"


def side_by_side(table: pd.DataFrame) -> pd.DataFrame:
    """Our Table 1 beside the paper's (for the 5-follower study)."""
    paper = paper_table1().rename(columns={c: f"paper_{c}" for c in
                                           ("events", "max_inter_event_s", "min_inter_event_s",
                                            "mean_consensus_error_m")})
    return table.merge(paper, on=["algorithm", "follower"], how="left")


def write_run(result: StudyResult, out: Path, *, plots: bool = True) -> None:
    """Write table1.csv, zeno.csv, config.toml, summary.json, timeseries.parquet and the figures into `out`.

    With figures the work is spread over the two cores: the parquet file and the tables (pandas' import
    included) are written by a forked child process (a thread would fight matplotlib for the GIL), half
    of the figures by a second child, the other half here. If a child fails, its work is redone here: the
    files never depend on the fork having worked."""
    from etasmc_sitl.runlog.records import write_timeseries

    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(result.scenario.to_toml())
    summary = {"theorem1_omega": result.theorem1_omega, "switching": result.scenario.proposed.switching,
               "beta": result.scenario.proposed.beta, "alg37_K1": result.scenario.alg37.K1,
               "alg37_rho_b": result.scenario.alg37.rho_b}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    delta = np.asarray(result.scenario.followers.delta, float)
    records = list(result.records.values())

    def tables() -> None:
        result.table1.to_csv(out / "table1.csv", index=False)
        result.zeno.to_csv(out / "zeno.csv", index=False)

    if not plots:
        tables()
        write_timeseries(out / "timeseries.parquet", records, delta)
        return
    from analysis import figures

    def files() -> None:
        write_timeseries(out / "timeseries.parquet", records, delta)
        tables()

    writer = _fork_call(files)
    try:
        figures.study_figures(result.records, delta, result.scenario, out)
    finally:
        if not _join(writer):
            log.warning("the process writing timeseries.parquet and the tables failed; writing them here")
            files()


def _fork_call(fn) -> int | None:
    """Run fn() in a forked child (its exit code says whether it worked); None where fork is missing."""
    import os
    import sys
    import traceback

    if not hasattr(os, "fork"):
        fn()
        return None
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            fn()
            code = 0
        except BaseException:
            traceback.print_exc()
            sys.stderr.flush()
        finally:
            os._exit(code)
    return pid


def _join(pid: int | None) -> bool:
    import os

    if pid is None:
        return True
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0
