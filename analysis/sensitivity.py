"""Sensitivity study of the numerical study: how the orderings of Table 1 depend on the choices the paper leaves
open, run with the batched compiled kernel (`etasmc_sitl.numerics.batch`).

    python -m analysis.sensitivity [--scenario FILE] [--out DIR]

(a) proposed law: tanh slope beta x event threshold tau -> total events, mean consensus error;
(b) Algorithm 37 against its assumed disturbance bound D (0.25x .. 2x the true max |d| over the run, plus the
    bound stated from the form of (37)), and against its two design factors: K1 = k1_factor D,
    rho_b = rho_b_fraction (K1 - D);
(c) events against error (Pareto): the proposed law with tau varied against Algorithm 37 with rho_b varied (and
    Algorithm 27 with eps varied), the fair way to compare event-triggered laws that trade one for the other;
(d) the pure sign() switching of the proposed law (and of Algorithm 37): the chattering of ALGORITHM.md item 7.

Writes sensitivity_beta_tau.csv, sensitivity_alg37_D.csv, pareto.csv, sign_chattering.csv, a PNG per part and
report.md (the numbers and the orderings as they come out; nothing is tuned to make one law win).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.numerics.batch import run_batch
from etasmc_sitl.numerics.scenario import Scenario, load_scenario

log = logging.getLogger(__name__)

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "missions" / "numerical_study.toml"
# The paper's Table 1, summed over its 5 followers (events) and averaged (mean error), for the Pareto plot.
WINDOW_S = {"tanh": 1.0, "sign": 0.05}   # the sign-chattering figure's windows
PAPER_POINTS = {"proposed": (592, 0.0505), "alg37": (1667, 0.10642), "alg27": (1674, 0.40460)}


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
    files: list[Path] = field(default_factory=list)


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


def alg37_at_equal_events(pareto: pd.DataFrame) -> pd.DataFrame:
    """For each proposed-law point: Alg 37's mean error at the same total events, interpolated (in log events)
    along its rho_b curve for each k1_factor; NaN outside the curve's range."""
    pareto = pareto[pareto["source"] == "c"]
    prop = pareto[pareto["algorithm"] == "proposed"]
    out = prop[["value", "total_events", "mean_consensus_error_m"]].rename(
        columns={"value": "tau", "mean_consensus_error_m": "proposed_error_m"}).reset_index(drop=True)
    a37 = pareto[pareto["algorithm"] == "alg37"]
    for k1, curve in a37.groupby("k1_factor"):
        c = curve.sort_values("total_events")
        x, y = np.log(c["total_events"].to_numpy(float)), c["mean_consensus_error_m"].to_numpy()
        xq = np.log(out["total_events"].to_numpy(float))
        yq = np.interp(xq, x, y)
        yq[(xq < x.min()) | (xq > x.max())] = np.nan
        out[f"alg37_error_m_k1_{k1:g}"] = yq
    return out


# -- running, writing ------------------------------------------------------------------------------------

def run_sensitivity(scenario: Scenario, out: Path | None = None, grids: Grids = Grids(), *,
                    plots: bool = True, progress: bool | None = None) -> SensitivityResult:
    """Run the four parts; with `out`, write the CSVs, the PNGs and report.md there."""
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
    result = SensitivityResult(scenario, max_d, *frames)
    if out is not None:
        write_sensitivity(result, Path(out), plots=plots)
    return result


def write_sensitivity(result: SensitivityResult, out: Path, *, plots: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, df in (("sensitivity_beta_tau.csv", result.beta_tau), ("sensitivity_alg37_D.csv", result.alg37_D),
                     ("pareto.csv", result.pareto), ("sign_chattering.csv", result.sign)):
        df.to_csv(out / name, index=False, float_format="%.6g")
        files.append(out / name)
    if plots:
        files += sensitivity_figures(result, out)
    (out / "report.md").write_text(report(result))
    files.append(out / "report.md")
    (out / "config.toml").write_text(result.scenario.to_toml())
    files.append(out / "config.toml")
    result.files = files
    return files


# -- figures ---------------------------------------------------------------------------------------------

def sensitivity_figures(result: SensitivityResult, out: Path) -> list[Path]:
    from analysis.figures import new_figure, save_png

    paths = []
    sc = result.scenario
    # (a) beta x tau
    df = result.beta_tau
    fig = new_figure(10.0, 4.0)
    ax_ev, ax_err = fig.subplots(1, 2)
    for tau, part in df.groupby("tau"):
        ax_ev.plot(part["beta"], part["total_events"], "o-", ms=3, lw=1, label=f"tau = {tau:g}")
        ax_err.plot(part["beta"], part["mean_consensus_error_m"], "o-", ms=3, lw=1)
    for ax, ylabel in ((ax_ev, "total events (all followers)"), (ax_err, "mean consensus error (m)")):
        ax.set(xscale="log", yscale="log", xlabel="beta of tanh(beta S)", ylabel=ylabel)
        ax.axvline(sc.proposed.beta, color="0.6", ls=":", lw=1)
        ax.grid(alpha=0.3)
    ax_ev.legend(fontsize=7)
    fig.suptitle(f"Proposed law: events and error against beta and tau ({sc.time.duration_s:g} s, "
                 f"{sc.n_followers} followers; dotted: the scenario's beta)", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.88, wspace=0.28)
    paths.append(out / "sensitivity_beta_tau.png")
    save_png(fig, paths[-1])

    # (b) Alg 37 vs D
    df = result.alg37_D
    base = sc.alg37
    fig = new_figure(10.0, 4.0)
    ax_err, ax_ev = fig.subplots(1, 2)
    for k1, part in df[np.isclose(df["rho_b_fraction"], base.rho_b_fraction)].groupby("k1_factor"):
        part = part.sort_values("D")
        ax_err.plot(part["D"], part["mean_consensus_error_m"], "o-", ms=3, lw=1, label=f"K1 = {k1:g} D")
        ax_ev.plot(part["D"], part["total_events"], "o-", ms=3, lw=1)
    for ax, ylabel in ((ax_err, "mean consensus error (m)"), (ax_ev, "total events")):
        ax.axvline(result.max_abs_d, color="k", ls="--", lw=0.8)
        ax.axvline(sc.disturbance.bound, color="0.5", ls=":", lw=1)
        ax.set(xlabel="assumed disturbance bound D", ylabel=ylabel, yscale="log")
        ax.grid(alpha=0.3)
    ax_err.legend(fontsize=7, title=f"rho_b = {base.rho_b_fraction:g} (K1 - D)", title_fontsize=7)
    ref = reference_pair(result)
    if ref is not None:
        ax_err.axhline(ref[1], color="tab:red", lw=0.8, label="proposed law (needs no D)")
        ax_err.legend(fontsize=7, title=f"rho_b = {base.rho_b_fraction:g} (K1 - D)", title_fontsize=7)
    fig.suptitle(f"Alg 37 against its assumed bound D (dashed: true max |d| = {result.max_abs_d:.3f}; "
                 f"dotted: stated bound {sc.disturbance.bound:.3f})", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.88, wspace=0.28)
    paths.append(out / "sensitivity_alg37_D.png")
    save_png(fig, paths[-1])

    # (c) Pareto
    df = result.pareto[result.pareto["source"] == "c"]
    fig = new_figure(7.5, 5.2)
    ax = fig.subplots()
    style = {"proposed": ("tab:red", "o"), "alg37": ("tab:blue", "s"), "alg27": ("tab:green", "^")}
    grid_p = result.beta_tau
    ax.plot(grid_p["total_events"], grid_p["mean_consensus_error_m"], "o", color="tab:red", ms=3, alpha=0.25,
            label="proposed, beta x tau grid of (a)")
    grid_a = result.alg37_D[result.alg37_D["D_bounds_d"]]
    ax.plot(grid_a["total_events"], grid_a["mean_consensus_error_m"], "s", color="tab:blue", ms=3, alpha=0.2,
            label="Alg 37, D x K1 x rho_b grid of (b), D >= max |d|")
    for (alg, k1), part in df.groupby(["algorithm", df["k1_factor"].fillna(0)], sort=False):
        color, marker = style[alg]
        part = part.sort_values("value")   # along the knob, not along events (events are not monotone in tau)
        label = {"proposed": f"proposed, tau varied (beta = {sc.proposed.beta:g})",
                 "alg37": f"Alg 37, rho_b varied (K1 = {k1:g} D, D = {sc.alg37.disturbance_bound:.3f})",
                 "alg27": "Alg 27, eps varied"}[alg]
        ax.plot(part["total_events"], part["mean_consensus_error_m"], marker=marker, color=color, ms=4, lw=1,
                ls="-" if k1 in (0, sc.alg37.k1_factor) else "--", label=label)
        if alg == "proposed":
            for r in part.iloc[::2].itertuples():
                ax.annotate(f"{r.value:g}", (r.total_events, r.mean_consensus_error_m), fontsize=6,
                            xytext=(3, 3), textcoords="offset points", color=color)
    for alg, (ev, err) in PAPER_POINTS.items():
        if sc.n_followers == 5:
            ax.plot(ev, err, marker=style[alg][1], color=style[alg][0], ms=9, mfc="none", ls="none")
    ax.set(xscale="log", yscale="log", xlabel="total events (all followers)", ylabel="mean consensus error (m)",
           title="Events against error (labels: tau); hollow large markers: the paper's Table 1")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.1, top=0.93)
    paths.append(out / "pareto.png")
    save_png(fig, paths[-1])

    # (d) sign chattering: a short window of follower 1
    paths.append(out / "sign_chattering.png")
    save_png(_sign_window_figure(sc), paths[-1])
    return paths


def _sign_window_figure(sc: Scenario):
    from analysis.figures import held_steps, new_figure

    from etasmc_sitl.numerics.engine import simulate

    t_mid = min(10.0, 0.5 * sc.time.duration_s)
    fig = new_figure(10.0, 5.0)
    axes = fig.subplots(2, 2, sharex="col")
    for col, sw in enumerate(("tanh", "sign")):
        rec = simulate(vary(sc, "proposed", switching=sw), "proposed")
        w = (rec.t_s >= t_mid) & (rec.t_s <= t_mid + WINDOW_S[sw])
        t = rec.t_s[w]
        axes[0, col].plot(t, rec.S[w, 0, 0], color="tab:purple", lw=0.9)
        axes[0, col].axhline(0, color="0.5", lw=0.6)
        ts, held = held_steps(t, rec.applied[w, 0], rec.event[w, 0])
        axes[1, col].plot(t, rec.ideal[w, 0, 0], color="0.5", lw=0.8, label="ideal")
        axes[1, col].plot(ts, held[:, 0], color="tab:red", lw=0.9, drawstyle="steps-post", label="applied")
        ev = t[rec.event[w, 0]]
        axes[1, col].plot(ev, np.full(ev.size, axes[1, col].get_ylim()[0]), "|", color="k", ms=6)
        n_ev = int(rec.event[:, 0].sum())
        axes[0, col].set_title(f"{sw}: follower 1, {n_ev} events in {sc.time.duration_s:g} s; "
                               f"{WINDOW_S[sw] * 1e3:g} ms shown", fontsize=9)
        axes[1, col].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("S_x")
    axes[1, 0].set_ylabel("ut_x (m/s)")
    axes[1, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Proposed law, tanh(beta S) with beta = {sc.proposed.beta:g} against sign(S) (ticks: events)",
                 fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.11, top=0.88, wspace=0.2, hspace=0.25)
    return fig


# -- report ----------------------------------------------------------------------------------------------

def _cmp(a: float, b: float, fewer: str, more: str) -> str:
    return fewer if a < b else (more if a > b else "the same as")


def report(result: SensitivityResult) -> str:
    sc = result.scenario
    bt, a37, par, sg = result.beta_tau, result.alg37_D, result.pareto, result.sign
    p, b37 = sc.proposed, sc.alg37
    lines = [f"# Sensitivity study: `{sc.name}`", "",
             f"{sc.n_followers} followers, {sc.time.duration_s:g} s at dt = {sc.time.dt_s:g} s "
             f"({sc.time.n_samples} samples), every run with the batched compiled kernel "
             "(`etasmc_sitl.numerics.batch.run_batch`). \"Events\" are summed over the followers; "
             "\"error\" is the mean over followers of the time mean of |xt_i| (Table 1's measure). "
             f"True max |d(t)| over the run: {result.max_abs_d:.4f}; the bound stated from the form of (37): "
             f"{sc.disturbance.bound:.4f}.", ""]

    # the reference pair
    ref = reference_pair(result)
    if ref is not None:
        ep, erp, ea, era = ref
        lines += ["## The scenario as written", "",
                  f"Proposed law (tanh, beta = {p.beta:g}, tau = {p.tau:g}): **{ep} events, error {erp:.4f} m**. "
                  f"Alg 37 by its design rule (D = {b37.disturbance_bound:.4g}, K1 = {b37.k1_factor:g} D = "
                  f"{b37.K1:.4g}, rho_b = {b37.rho_b_fraction:g} (K1 - D) = {b37.rho_b:.4g}): "
                  f"**{ea} events, error {era:.4f} m**.", "",
                  f"The proposed law fires {_cmp(ep, ea, 'fewer', 'more')} events than Alg 37 ({ep} vs {ea}) and "
                  f"its mean error is {_cmp(erp, era, 'lower', 'higher')} ({erp:.4f} vs {era:.4f} m). "
                  "The paper reports the proposed law better on both counts; a single operating point cannot "
                  "settle a comparison of laws that trade events against error, so see the Pareto part.", ""]

    # (a)
    lines += ["## (a) Proposed law: beta x tau", "",
              "Total events (rows: beta; columns: tau):", "",
              _md(bt.pivot(index="beta", columns="tau", values="total_events"), "{:.0f}"), "",
              "Mean consensus error, m:", "",
              _md(bt.pivot(index="beta", columns="tau", values="mean_consensus_error_m"), "{:.4f}"), "",
              "Smallest inter-event gap after the 2 s transient, s:", "",
              _md(bt.pivot(index="beta", columns="tau", values="min_inter_event_after_transient_s"), "{:.3f}"), ""]
    b_lo, b_hi = bt[bt["beta"] == bt["beta"].min()], bt[bt["beta"] == bt["beta"].max()]
    row = bt[np.isclose(bt["beta"], p.beta)].sort_values("tau")
    lines += [f"Steeper tanh (beta {bt['beta'].min():g} -> {bt['beta'].max():g}) at tau = {p.tau:g}: events "
              f"{_at(b_lo, p.tau, 'total_events'):.0f} -> {_at(b_hi, p.tau, 'total_events'):.0f}, error "
              f"{_at(b_lo, p.tau, 'mean_consensus_error_m'):.4f} -> "
              f"{_at(b_hi, p.tau, 'mean_consensus_error_m'):.4f} m: "
              "as beta grows, tanh(beta S) approaches sign(S) and the event count climbs towards the chattering "
              "of part (d), while the error falls.", ""]
    if len(row) >= 2:
        lines += [f"Larger tau at beta = {p.beta:g} (tau {row['tau'].iloc[0]:g} -> {row['tau'].iloc[-1]:g}): events "
                  f"{_trend(row['tau'], row['total_events'], '{:.0f}')}; error "
                  f"{_trend(row['tau'], row['mean_consensus_error_m'], '{:.4f}')}. tau is not only the trigger "
                  "threshold: it is also the constant term of the switching gain rho (10), so a larger tau also "
                  "means a stronger switching term, which keeps S smaller and makes the ideal control move faster "
                  "(a plausible reading of why the event count does not simply fall with tau).", ""]

    # (b)
    base = a37[np.isclose(a37["k1_factor"], b37.k1_factor) & np.isclose(a37["rho_b_fraction"], b37.rho_b_fraction)]
    view = base[["D", "D_over_max_abs_d", "K1", "rho_b", "D_bounds_d", "total_events", "mean_consensus_error_m",
                 "worst_follower_error_m"]].copy()
    lines += ["## (b) Alg 37 against its assumed bound D", "",
              f"K1 = {b37.k1_factor:g} D and rho_b = {b37.rho_b_fraction:g} (K1 - D) (the scenario's design factors); "
              "D_bounds_d says whether D really bounds |d|:", "",
              _md(view.set_index("D"), "{:.4g}"), ""]
    lines += ["Against the design factors at the stated D (mean error, m; rows k1_factor, columns "
              "rho_b_fraction):", "",
              _md(a37[np.isclose(a37["D"], b37.disturbance_bound)].pivot(
                  index="k1_factor", columns="rho_b_fraction", values="mean_consensus_error_m"), "{:.4f}"), "",
              "and total events:", "",
              _md(a37[np.isclose(a37["D"], b37.disturbance_bound)].pivot(
                  index="k1_factor", columns="rho_b_fraction", values="total_events"), "{:.0f}"), ""]
    exact = base[np.isclose(base["D_over_max_abs_d"], 1.0)]
    if len(exact):
        e = exact.iloc[0]
        lines += [f"Designed with the true max |d| (D = {e['D']:.4f}, K1 = {e['K1']:.4f}, rho_b = {e['rho_b']:.4f}), "
                  f"Alg 37 fires {int(e['total_events'])} events with error {e['mean_consensus_error_m']:.4f} m.", ""]
    small = base[base["D_over_max_abs_d"] < 1]
    if len(small) and ref is not None:
        worse = small[small["mean_consensus_error_m"] > erp]
        lines += [f"With D below the true max |d| (the design's assumption broken), Alg 37's error at "
                  f"D = {small['D'].min():.3g} is {small['mean_consensus_error_m'].iloc[0]:.4f} m; its error exceeds "
                  f"the proposed law's {erp:.4f} m for D <= "
                  f"{worse['D'].max():.3g}." if len(worse) else
                  f"Even with D below the true max |d|, Alg 37's error stays below the proposed law's {erp:.4f} m "
                  "in this sweep: here a too small D shrinks K1 but the sliding term and K2 S still hold the "
                  "disturbance of (37) (smooth, slow) well enough.", ""]

    # (c)
    eq = alg37_at_equal_events(par)
    lines += ["## (c) Events against error (Pareto)", "",
              "Each point is one run; `pareto_optimal` in pareto.csv marks the points no other point beats on both "
              "events and error. Alg 37's error at the proposed law's event count (interpolated along its rho_b "
              "curve; empty where the curve does not reach):", "",
              _md(eq.set_index("tau"), "{:.4g}"), ""]
    front = par[par["pareto_optimal"]].sort_values("total_events")
    counts = front["algorithm"].value_counts()
    front = front.drop_duplicates(subset=["algorithm", "total_events", "mean_consensus_error_m"])
    counts = front["algorithm"].value_counts()
    lines += [f"Over every run of the study (the curves, the beta x tau grid of (a) and Alg 37's grid of (b) with "
              f"D >= max |d|: {len(par)} runs), the front has {len(front)} distinct points: "
              + ", ".join(f"{counts.get(a, 0)} {a}" for a in ("proposed", "alg37", "alg27"))
              + ". Along the front, by increasing events (stretches of one algorithm):", "",
              _md(front_segments(front), "{:.4g}"), ""]
    cols = [c for c in eq.columns if c.startswith("alg37_error_m_k1_")]
    if cols:
        both = eq.dropna(subset=cols, how="all")
        best = np.nanmin(both[cols].to_numpy(), axis=1)          # the better Alg 37 curve at that event count
        better = both["proposed_error_m"].to_numpy() < best
        lines += [f"At equal events, the proposed law has a lower error than the better Alg 37 curve at "
                  f"{int(better.sum())} of the {len(both)} of its operating points that Alg 37's curves reach"
                  + (f" (tau = {', '.join(f'{t:g}' for t in both['tau'][better])})" if better.any() else "") + ".",
                  ""]

    # (d)
    lines += ["## (d) Pure sign(): chattering", "",
              _md(sg.groupby(["algorithm", "switching"], sort=False).agg(
                  events_per_follower=("events", "mean"), min_events=("events", "min"),
                  fraction_of_samples=("fraction_of_samples_with_event", "mean"),
                  mean_error_m=("mean_consensus_error_m", "mean")), "{:.4g}"), "",
              "With sign(S) the held switching term flips each time S crosses zero; once the state is on the "
              "surface that happens every few samples, |e| jumps by 2 rho > tau and an event fires: nearly every "
              "sample is an event, the 'event-triggered' law samples at the full 1 kHz (ALGORITHM.md item 7). The "
              "error is smaller: with an event at almost every sample the held control is the ideal one, and the "
              "law runs as a continuous (1 kHz sampled) sliding-mode controller, which saves no communication. "
              "The paper's event counts need the smooth tanh(beta S); beta is reported with every result.", ""]
    return "\n".join(lines)


def front_segments(front: pd.DataFrame) -> pd.DataFrame:
    """Consecutive runs of one algorithm along the front (sorted by events)."""
    f = front.sort_values("total_events")
    seg = (f["algorithm"] != f["algorithm"].shift()).cumsum()
    return f.groupby(seg, sort=True).agg(
        algorithm=("algorithm", "first"), points=("algorithm", "size"), events_from=("total_events", "min"),
        events_to=("total_events", "max"), error_from_m=("mean_consensus_error_m", "max"),
        error_to_m=("mean_consensus_error_m", "min")).reset_index(drop=True)


def reference_pair(result: SensitivityResult) -> tuple[int, float, int, float] | None:
    """(events, error) of the proposed law and of Alg 37 exactly as the scenario sets them, if in the grids."""
    sc, bt, a37 = result.scenario, result.beta_tau, result.alg37_D
    p, b = sc.proposed, sc.alg37
    rp = bt[np.isclose(bt["beta"], p.beta) & np.isclose(bt["tau"], p.tau)] if p.switching == "tanh" else bt.iloc[:0]
    ra = a37[np.isclose(a37["D"], b.disturbance_bound) & np.isclose(a37["k1_factor"], b.k1_factor)
             & np.isclose(a37["rho_b_fraction"], b.rho_b_fraction)]
    if rp.empty or ra.empty:
        return None
    return (int(rp["total_events"].iloc[0]), float(rp["mean_consensus_error_m"].iloc[0]),
            int(ra["total_events"].iloc[0]), float(ra["mean_consensus_error_m"].iloc[0]))


def _trend(x: pd.Series, y: pd.Series, fmt: str) -> str:
    """'falling (a -> b)', 'rising (a -> b)' or 'not monotone (a -> b, lowest m at tau = x)'."""
    x, y = x.to_numpy(float), y.to_numpy(float)
    d = np.diff(y)
    ends = f"{fmt.format(y[0])} -> {fmt.format(y[-1])}"
    if (d <= 0).all():
        return f"falling ({ends})"
    if (d >= 0).all():
        return f"rising ({ends})"
    k = int(np.argmin(y))
    return f"not monotone ({ends}, lowest {fmt.format(y[k])} at tau = {x[k]:g})"


def _at(df: pd.DataFrame, tau: float, col: str) -> float:
    m = np.isclose(df["tau"], tau)
    return float(df.loc[m, col].iloc[0]) if m.any() else float("nan")


def _md(df: pd.DataFrame, fmt: str) -> str:
    """A small frame as a markdown table (no tabulate dependency); index columns formatted with %g."""
    n_index = df.index.nlevels if (df.index.name or isinstance(df.index, pd.MultiIndex)) else 0
    df = df.reset_index() if n_index else df
    head = [f"{c:g}" if isinstance(c, float) else str(c) for c in df.columns]

    def cell(v, k):
        if isinstance(v, (bool, np.bool_)):
            return "yes" if v else "no"
        if isinstance(v, (int, float, np.integer, np.floating)):
            if pd.isna(v):
                return ""
            if k < n_index:
                return f"{v:g}"
            return f"{v:.0f}" if (float(v).is_integer() or abs(v) >= 1000) and abs(v) < 1e12 else fmt.format(v)
        return str(v)

    rows = [" | ".join(cell(v, k) for k, v in enumerate(r)) for r in df.itertuples(index=False)]
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [f"| {r} |" for r in rows])


# -- command line ----------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.sensitivity", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO,
                        help="scenario TOML (default: missions/numerical_study.toml)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a new folder under runs/)")
    parser.add_argument("--grid", choices=("full", "quick"), default="full",
                        help="full (the study, ~300 runs) or quick (a few runs per part, for a smoke test)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from etasmc_sitl.errors import EtasmcError
    from etasmc_sitl.numerics.study import default_out_dir

    try:
        scenario = load_scenario(args.scenario)
    except EtasmcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or default_out_dir("sensitivity")
    result = run_sensitivity(scenario, out, Grids() if args.grid == "full" else QUICK, plots=not args.no_plots)
    print(report(result))
    print(f"\nwritten: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
