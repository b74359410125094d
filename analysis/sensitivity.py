"""The sensitivity study's report and figures, from its run folder (read through `etasmc_sitl.runlog`):
`etasmc-sitl sensitivity` runs the study (`etasmc_sitl.numerics.sensitivity`), writes the folder, then
calls `write_report` here. Parts as in the numerics module: (a) the proposed law's beta x tau, (a') Alg 37's
beta x K1 x rho_b, (b) Alg 37 against D, (c) events against error over both laws' whole knob sets (Pareto
and the best error within an event budget, two error measures), (d) sign() chattering.

Writes a PNG per part and report.md (the numbers and the orderings as they come out; nothing is tuned to
make one law win).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.paper_table1 import PAPER_TABLE1
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.sensitivity import SensitivityRun, read_sensitivity_run
from etasmc_sitl.runlog.stats import pareto_front

log = logging.getLogger(__name__)

# The paper's Table 1, summed over its 5 followers (events) and averaged (mean error), for the Pareto plot.
PAPER_POINTS = {alg: (sum(events), sum(errors) / len(errors)) for alg, (events, _, _, errors) in PAPER_TABLE1.items()}


# -- the folder's report ---------------------------------------------------------------------------------

def write_report(folder: Path, *, plots: bool = True) -> list[Path]:
    """The figures and report.md of a sensitivity run folder; returns the paths written."""
    run = read_sensitivity_run(folder)
    files = sensitivity_figures(run, run.folder) if plots else []
    (run.folder / "report.md").write_text(report(run))
    return files + [run.folder / "report.md"]


# -- figures ---------------------------------------------------------------------------------------------

def _as_printed(result: SensitivityRun) -> pd.DataFrame:
    """(a)'s runs with the scenario's own observer (the law as the scenario sets it)."""
    bt = result.beta_tau
    return bt[bt["observer"] == result.scenario.proposed.observer] if "observer" in bt else bt


# (colour, marker, line style, label) of each `law` of the Pareto table: the registry's laws (the adaptive one
# with its observer as printed) and the proposed law's named variant with the tracking observer
LAW_STYLE = {law.name: (law.colour, law.marker, "-", f"{law.label} (observer as printed)" if law.adaptive
                        else law.label) for law in registry.LAWS.values()}
LAW_STYLE["proposed_floor"] = ("tab:orange", "D", "--", "proposed, observer floor (a variant)")


def sensitivity_figures(result: SensitivityRun, out: Path) -> list[Path]:
    from analysis.plotting import new_figure, save_png

    paths = []
    sc = result.scenario
    # (a) beta x tau
    df = _as_printed(result)
    fig = new_figure(10.0, 4.0, layout="constrained")
    ax_ev, ax_err = fig.subplots(1, 2)
    taus = sorted(df["tau"].unique())
    cmap = __import__("matplotlib").colormaps["viridis"]
    for k, (tau, part) in enumerate(df.groupby("tau")):
        c = cmap(k / max(1, len(taus) - 1))
        ax_ev.plot(part["beta"], part["total_events"], "o-", ms=3, lw=1, color=c, label=f"tau = {tau:g}")
        ax_err.plot(part["beta"], part["mean_consensus_error_m"], "o-", ms=3, lw=1, color=c)
    for ax, ylabel in ((ax_ev, "total events (all followers)"), (ax_err, "mean consensus error (m)")):
        ax.set(xscale="log", yscale="log", xlabel="beta of tanh(beta S) (1/m)", ylabel=ylabel)
        ax.axvline(sc.proposed.beta, color="0.6", ls=":", lw=1)
        ax.grid(alpha=0.3)
    ax_ev.legend(fontsize=6.5, ncol=2, title="tau (m/s)", title_fontsize=7)
    fig.suptitle(f"(a) Proposed law: events and error against beta and tau ({sc.time.duration_s:g} s, "
                 f"{sc.n_followers} followers; dotted: the scenario's beta)", fontsize=10)
    paths.append(out / "sensitivity_beta_tau.png")
    save_png(fig, paths[-1])

    # (a') Alg 37's knobs at the stated D: one panel per k1_factor, lines per rho_b_fraction
    df = result.alg37_knobs
    k1s = sorted(df["alg37_k1_factor"].unique())
    fig = new_figure(3.0 * len(k1s) + 1.0, 5.6, layout="constrained")
    axes = np.atleast_2d(fig.subplots(2, len(k1s), sharex=True, sharey="row"))
    if axes.shape[0] != 2:
        axes = axes.T
    fracs = sorted(df["alg37_rho_b_fraction"].unique())
    for j, k1 in enumerate(k1s):
        part = df[np.isclose(df["alg37_k1_factor"], k1)]
        for k, (frac, curve) in enumerate(part.groupby("alg37_rho_b_fraction")):
            c = cmap(k / max(1, len(fracs) - 1))
            curve = curve.sort_values("alg37_beta")
            axes[0, j].plot(curve["alg37_beta"], curve["total_events"], "s-", ms=2.5, lw=0.9, color=c,
                            label=f"{frac:g}")
            axes[1, j].plot(curve["alg37_beta"], curve["mean_consensus_error_m"], "s-", ms=2.5, lw=0.9, color=c)
        axes[0, j].set_title(f"K1 = {k1:g} D", fontsize=9)
        axes[1, j].set_xlabel("beta of tanh(beta S) (1/m)")
        betas = df["alg37_beta"].to_numpy(float)
        for ax in axes[:, j]:
            ax.set(xscale="log", yscale="log")
            if betas.min() == betas.max():          # one beta: a decade around it (log limits must differ)
                ax.set_xlim(betas.min() / 3.0, betas.max() * 3.0)
            ax.axvline(sc.alg37.beta, color="0.6", ls=":", lw=1)
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("total events")
    axes[1, 0].set_ylabel("mean consensus error (m)")
    axes[0, -1].legend(fontsize=6.5, title="rho_b / (K1 - D)", title_fontsize=7, loc="upper left",
                       bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(f"(a') Alg 37 over its knobs at the stated D = {sc.alg37.disturbance_bound:.3f} m/s "
                 f"(dotted: the scenario's beta = {sc.alg37.beta:g})", fontsize=10)
    paths.append(out / "sensitivity_alg37_knobs.png")
    save_png(fig, paths[-1])

    # (b) Alg 37 vs D
    df = result.alg37_D
    base = sc.alg37
    fig = new_figure(10.0, 4.0, layout="constrained")
    ax_err, ax_ev = fig.subplots(1, 2)
    for k1, part in df[np.isclose(df["alg37_rho_b_fraction"], base.rho_b_fraction)].groupby("alg37_k1_factor"):
        part = part.sort_values("alg37_D")
        ax_err.plot(part["alg37_D"], part["mean_consensus_error_m"], "o-", ms=3, lw=1, label=f"K1 = {k1:g} D")
        ax_ev.plot(part["alg37_D"], part["total_events"], "o-", ms=3, lw=1)
    for ax, ylabel in ((ax_err, "mean consensus error (m)"), (ax_ev, "total events")):
        ax.axvline(result.max_abs_d, color="k", ls="--", lw=0.8)
        ax.axvline(sc.disturbance.bound, color="0.5", ls=":", lw=1)
        ax.set(xlabel="assumed disturbance bound D (m/s)", ylabel=ylabel, yscale="log")
        ax.grid(alpha=0.3)
    ref = reference_pair(result)
    if ref is not None:
        ax_err.axhline(ref[1], color="tab:red", lw=0.8, label="proposed law (needs no D)")
    ax_err.legend(fontsize=7, title=f"rho_b = {base.rho_b_fraction:g} (K1 - D)", title_fontsize=7)
    fig.suptitle(f"(b) Alg 37 against its assumed bound D (dashed: true max |d| = {result.max_abs_d:.3f} m/s; "
                 f"dotted: stated bound {sc.disturbance.bound:.3f})", fontsize=10)
    paths.append(out / "sensitivity_alg37_D.png")
    save_png(fig, paths[-1])

    # (c) every honest run; each law's front; two error measures
    par = result.pareto
    fig = new_figure(11.0, 4.8, layout="constrained")
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    for ax, measure, title in ((axes[0], "mean_consensus_error_m", "Table 1's measure: mean over all samples"),
                               (axes[1], "mean_consensus_error_after_5s_m", "mean from t = 5 s on")):
        for law, g in par.groupby("law", sort=False):
            color, marker, ls, label = LAW_STYLE.get(law, ("k", "x", "-", law))
            ax.plot(g["total_events"], g[measure], marker, color=color, ms=2.5, alpha=0.25, ls="none")
            front = g.iloc[np.flatnonzero(_front(g, measure))].sort_values("total_events")
            ax.plot(front["total_events"], front[measure], marker=marker, color=color, ms=3.5, lw=1.2, ls=ls,
                    drawstyle="steps-post", label=f"{label}: {len(g)} runs, front")
        ax.set(xscale="log", yscale="log", xlabel="total events (all followers)", title=title)
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3, which="both")
    if sc.n_followers == 5:
        for alg, (ev, err) in PAPER_POINTS.items():
            color, marker = LAW_STYLE[alg][:2]
            axes[0].plot(ev, err, marker=marker, color=color, ms=9, mfc="none", ls="none")
    axes[0].set_ylabel("mean consensus error (m)")
    axes[1].legend(fontsize=7, loc="lower left")
    fig.suptitle("(c) Events against error over each law's whole knob set (dots: runs; lines: each law's front; "
                 "hollow large markers: the paper's Table 1)", fontsize=9.5)
    paths.append(out / "pareto.png")
    save_png(fig, paths[-1])

    # (d) sign chattering: a short window of follower 1
    paths.append(out / "sign_chattering.png")
    save_png(_sign_window_figure(result), paths[-1])
    return paths


def _front(g: pd.DataFrame, measure: str) -> np.ndarray:
    return pareto_front(g["total_events"].to_numpy(float), g[measure].to_numpy(float))


def _sign_window_figure(result: SensitivityRun):
    from analysis.plotting import held_steps, new_figure

    sc = result.scenario
    fig = new_figure(10.0, 5.0, layout="constrained")
    axes = fig.subplots(2, 2, sharex="col")
    for col, sw in enumerate(("tanh", "sign")):
        win = result.sign_window[result.sign_window["switching"] == sw]
        t, event = win["t_s"].to_numpy(), win["event"].to_numpy(bool)
        axes[0, col].plot(t, win["S_x_m" if "S_x_m" in win else "S_x"], color="tab:purple", lw=0.9)
        axes[0, col].axhline(0, color="0.5", lw=0.6)
        ts, held = held_steps(t, win[["applied_x_m_s"]].to_numpy(), event)
        axes[1, col].plot(t, win["ideal_x_m_s"], color="0.5", lw=0.8, label="ideal")
        axes[1, col].plot(ts, held[:, 0], color="tab:red", lw=0.9, drawstyle="steps-post", label="applied")
        ev = t[event]
        axes[1, col].plot(ev, np.full(ev.size, axes[1, col].get_ylim()[0]), "|", color="k", ms=6)
        n_ev = int(win["events_in_run"].iloc[0])
        window_s = getattr(sc.window_s, sw)
        axes[0, col].set_title(f"{sw}: follower 1, {n_ev} events in {sc.time.duration_s:g} s; "
                               f"{window_s * 1e3:g} ms shown", fontsize=9)
        axes[1, col].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("S_x (m)")
    axes[1, 0].set_ylabel("ut_x (m/s)")
    axes[1, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Proposed law, tanh(beta S) with beta = {sc.proposed.beta:g} against sign(S) (ticks: events)",
                 fontsize=10)
    return fig


# -- report ----------------------------------------------------------------------------------------------

def _cmp(a: float, b: float, fewer: str, more: str) -> str:
    return fewer if a < b else (more if a > b else "the same as")


def report(result: SensitivityRun) -> str:
    sc = result.scenario
    bt, knobs, a37, par, sg = _as_printed(result), result.alg37_knobs, result.alg37_D, result.pareto, result.sign
    p, b37 = sc.proposed, sc.alg37
    lines = [f"# Sensitivity study: `{sc.name}`", "",
             f"{sc.n_followers} followers, {sc.time.duration_s:g} s at dt = {sc.time.dt_s:g} s "
             f"({sc.time.n_samples} samples), every run with the batched compiled kernel "
             "(`etasmc_sitl.numerics.batch.run_batch`). \"Events\" are summed over the followers; "
             "\"error\" is the mean over followers of the time mean of |xt_i| (Table 1's measure), and "
             "\"error after 5 s\" the same from t = 5 s on (the start from 0.5-1.2 m off the slots weighs heavily "
             f"in the first). True max |d(t)| over the run: {result.max_abs_d:.4f} m/s; the bound stated from the "
             f"form of (37): {sc.disturbance.bound:.4f} m/s. Both laws are swept over their whole set of knobs: "
             f"the proposed law over beta x tau ({len(bt)} runs, observer `{p.observer}` as the scenario sets it), "
             f"Alg 37 over beta x K1 factor x rho_b fraction at the stated D ({len(knobs)} runs) and over D with "
             f"its factors ({len(a37)} runs). Command: `etasmc-sitl sensitivity --out DIR`.", ""]

    ref = reference_pair(result)
    if ref is not None:
        ep, erp, ea, era = ref
        lines += ["## The scenario as written", "",
                  f"Proposed law (tanh, beta = {p.beta:g}, tau = {p.tau:g}): **{ep} events, error {erp:.4f} m**. "
                  f"Alg 37 by its design rule (D = {b37.disturbance_bound:.4g}, K1 = {b37.k1_factor:g} D = "
                  f"{b37.K1:.4g}, rho_b = {b37.rho_b_fraction:g} (K1 - D) = {b37.rho_b:.4g}, beta = {b37.beta:g}): "
                  f"**{ea} events, error {era:.4f} m**.", "",
                  f"The proposed law fires {_cmp(ep, ea, 'fewer', 'more')} events than Alg 37 ({ep} vs {ea}) and "
                  f"its mean error is {_cmp(erp, era, 'lower', 'higher')} ({erp:.4f} vs {era:.4f} m). "
                  "The paper reports the proposed law better on both counts. One operating point of each cannot "
                  "settle a comparison of laws that trade events against error: part (c) compares each law's "
                  "best design within the same event budget.", ""]

    # (a)
    lines += ["## (a) Proposed law: beta x tau", "",
              "Total events (rows: beta; columns: tau):", "",
              _md(bt.pivot(index="beta", columns="tau", values="total_events"), "{:.0f}"), "",
              "Mean consensus error, m:", "",
              _md(bt.pivot(index="beta", columns="tau", values="mean_consensus_error_m"), "{:.4f}"), "",
              "Mean consensus error after 5 s, m:", "",
              _md(bt.pivot(index="beta", columns="tau", values="mean_consensus_error_after_5s_m"), "{:.4f}"), "",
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

    # (a')
    at_k1 = knobs[np.isclose(knobs["alg37_k1_factor"], b37.k1_factor)]
    lines += ["## (a') Alg 37 over its knobs at the stated D", "",
              f"D = {b37.disturbance_bound:.4g} m/s as stated; K1 = k1_factor D, rho_b = rho_b_fraction (K1 - D), "
              f"tanh(beta S). At K1 = {b37.k1_factor:g} D, total events (rows: beta; columns: rho_b fraction):", "",
              _md(at_k1.pivot(index="alg37_beta", columns="alg37_rho_b_fraction", values="total_events"), "{:.0f}"),
              "", "and mean consensus error, m:", "",
              _md(at_k1.pivot(index="alg37_beta", columns="alg37_rho_b_fraction", values="mean_consensus_error_m"),
                  "{:.4f}"), ""]
    lo = knobs.loc[knobs["total_events"].idxmin()]
    lines += [f"Over all {len(knobs)} runs Alg 37 fires {int(knobs['total_events'].min())} to "
              f"{int(knobs['total_events'].max())} events (fewest at beta = {lo['alg37_beta']:g}, K1 = "
              f"{lo['alg37_k1_factor']:g} D, rho_b = {lo['alg37_rho_b_fraction']:g} (K1 - D), error "
              f"{lo['mean_consensus_error_m']:.4f} m): the scenario's beta = {b37.beta:g} is one slice of it.", ""]

    # (b)
    base = a37[np.isclose(a37["alg37_k1_factor"], b37.k1_factor)
               & np.isclose(a37["alg37_rho_b_fraction"], b37.rho_b_fraction)]
    view = base[["alg37_D", "alg37_D_factor", "alg37_K1", "alg37_rho_b", "D_bounds_d", "total_events",
                 "mean_consensus_error_m", "mean_consensus_error_after_5s_m", "worst_follower_error_m"]].copy()
    lines += ["## (b) Alg 37 against its assumed bound D", "",
              f"K1 = {b37.k1_factor:g} D and rho_b = {b37.rho_b_fraction:g} (K1 - D) (the scenario's design factors), "
              f"beta = {b37.beta:g}; D_bounds_d says whether D really bounds |d|:", "",
              _md(view.set_index("alg37_D"), "{:.4g}"), ""]
    exact = base[np.isclose(base["alg37_D_factor"], 1.0)]
    if len(exact):
        e = exact.iloc[0]
        lines += [f"Designed with the true max |d| (D = {e['alg37_D']:.4f}, K1 = {e['alg37_K1']:.4f}, rho_b = "
                  f"{e['alg37_rho_b']:.4f}), Alg 37 fires {int(e['total_events'])} events with error "
                  f"{e['mean_consensus_error_m']:.4f} m (`etasmc-sitl table1` prints this design beside the stated "
                  "one).", ""]
    small = base[base["alg37_D_factor"] < 1]
    if len(small) and ref is not None:
        worse = small[small["mean_consensus_error_m"] > erp]
        lines += [f"With D below the true max |d| (the design's assumption broken), Alg 37's error at "
                  f"D = {small['alg37_D'].min():.3g} is {small['mean_consensus_error_m'].iloc[0]:.4f} m; its error "
                  f"exceeds the proposed law's {erp:.4f} m for D <= {worse['alg37_D'].max():.3g}." if len(worse) else
                  f"Even with D below the true max |d|, Alg 37's error stays below the proposed law's {erp:.4f} m "
                  "in this sweep.", ""]

    # (c)
    bud = result.budget
    front = par[par["pareto_optimal"]].drop_duplicates(subset=["algorithm", "total_events", "mean_consensus_error_m"])
    counts = front["algorithm"].value_counts()
    lines += ["## (c) Events against error, each law over its whole knob set", "",
              f"Every honest run ({len(par)}: (a), (a'), (b) with D >= max |d|, Alg 27 with eps varied, and (a) "
              "again with the tracking observer `floor` as a named variant). The front of the paper's three laws "
              f"(all-samples error) has {len(front)} distinct points: "
              + ", ".join(f"{counts.get(a, 0)} {a}" for a in registry.ALGORITHMS)
              + ". Along it, by increasing events:", "",
              _md(front_segments(front), "{:.4g}"), "",
              "Each law's best error within an event budget E (the smallest error among its runs with at most E "
              "events in total; `event_budget.csv`), with the design that gives it; the ratio is the proposed "
              "law's (as printed) over Alg 37's:", ""]
    for measure, title in (("mean_consensus_error_m", "Table 1's measure (all samples)"),
                           ("mean_consensus_error_after_5s_m", "error after 5 s")):
        m = bud[bud["measure"] == measure].dropna(subset=["proposed_best_error_m", "alg37_best_error_m"])
        view = m[["event_budget", "proposed_best_error_m", "proposed_design", "alg37_best_error_m", "alg37_design",
                  "proposed_over_alg37", "proposed_floor_best_error_m"]]
        lines += [f"*{title}:*", "", _md(view.set_index("event_budget"), "{:.4g}"), ""]
    lines += _budget_verdict(bud)
    lines += ["The best-of-a-set comparison favours the larger set a little (Alg 37 has three knobs and "
              f"{len(knobs) + int(a37['D_bounds_d'].sum())} honest runs, the proposed law two knobs and {len(bt)} "
              "runs); the fronts are step functions of the grids, so a difference of a few per cent is within the "
              "grid's resolution.", ""]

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


def _budget_verdict(bud: pd.DataFrame) -> list[str]:
    """What the budget table says, in words, computed from it (nothing is written in advance)."""
    out = []
    for measure, name in (("mean_consensus_error_m", "On Table 1's measure"),
                          ("mean_consensus_error_after_5s_m", "On the error after 5 s")):
        m = bud[bud["measure"] == measure].dropna(subset=["proposed_over_alg37"])
        if m.empty:
            continue
        r = m["proposed_over_alg37"].to_numpy()
        lower = m[r < 1]["event_budget"].tolist()
        out.append(f"{name}, over budgets {int(m['event_budget'].min())}-{int(m['event_budget'].max())} events the "
                   f"proposed law's best error is {100 * (r.min() - 1):+.0f} % to {100 * (r.max() - 1):+.0f} % of "
                   f"Alg 37's best; it is lower at {len(lower)} of {len(m)} budgets"
                   + (f" ({', '.join(str(b) for b in lower)})" if lower else "") + ".")
        if "proposed_floor_best_error_m" in m:
            f = (m["proposed_floor_best_error_m"] / m["alg37_best_error_m"]).to_numpy()
            out[-1] += (f" With the tracking observer (`floor`) the proposed law's best is {100 * (f.min() - 1):+.0f} % "
                        f"to {100 * (f.max() - 1):+.0f} % of Alg 37's.")
    return [" ".join(out), ""] if out else []


def front_segments(front: pd.DataFrame) -> pd.DataFrame:
    """Consecutive runs of one algorithm along the front (sorted by events)."""
    f = front.sort_values("total_events")
    seg = (f["algorithm"] != f["algorithm"].shift()).cumsum()
    return f.groupby(seg, sort=True).agg(
        algorithm=("algorithm", "first"), points=("algorithm", "size"), events_from=("total_events", "min"),
        events_to=("total_events", "max"), error_from_m=("mean_consensus_error_m", "max"),
        error_to_m=("mean_consensus_error_m", "min")).reset_index(drop=True)


def reference_pair(result: SensitivityRun) -> tuple[int, float, int, float] | None:
    """(events, error) of the proposed law and of Alg 37 exactly as the scenario sets them, if in the grids."""
    sc, bt, a37 = result.scenario, _as_printed(result), result.alg37_D
    p, b = sc.proposed, sc.alg37
    rp = bt[np.isclose(bt["beta"], p.beta) & np.isclose(bt["tau"], p.tau)] if p.switching == "tanh" else bt.iloc[:0]
    ra = a37[np.isclose(a37["alg37_D"], b.disturbance_bound) & np.isclose(a37["alg37_k1_factor"], b.k1_factor)
             & np.isclose(a37["alg37_rho_b_fraction"], b.rho_b_fraction)]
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
