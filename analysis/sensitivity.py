"""The sensitivity study's report and figures, from its run folder (read through `etasmc_sitl.runlog`):
`etasmc-sitl sensitivity` runs the study (`etasmc_sitl.numerics.sensitivity`), writes the folder, then
calls `write_report` here. Parts (a)-(d) as in the numerics module: beta x tau, Alg 37 against D and its
design factors, events against error (Pareto), sign() chattering.

Writes a PNG per part and report.md (the numbers and the orderings as they come out; nothing is tuned to
make one law win).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.runlog.sensitivity import SensitivityRun, read_sensitivity_run

log = logging.getLogger(__name__)

# The paper's Table 1, summed over its 5 followers (events) and averaged (mean error), for the Pareto plot.
PAPER_POINTS = {"proposed": (592, 0.0505), "alg37": (1667, 0.10642), "alg27": (1674, 0.40460)}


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


# -- the folder's report ---------------------------------------------------------------------------------

def write_report(folder: Path, *, plots: bool = True) -> list[Path]:
    """The figures and report.md of a sensitivity run folder; returns the paths written."""
    run = read_sensitivity_run(folder)
    files = sensitivity_figures(run, run.folder) if plots else []
    (run.folder / "report.md").write_text(report(run))
    return files + [run.folder / "report.md"]


# -- figures ---------------------------------------------------------------------------------------------

def sensitivity_figures(result: SensitivityRun, out: Path) -> list[Path]:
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
    save_png(_sign_window_figure(result), paths[-1])
    return paths


def _sign_window_figure(result: SensitivityRun):
    from analysis.figures import held_steps, new_figure

    sc = result.scenario
    fig = new_figure(10.0, 5.0)
    axes = fig.subplots(2, 2, sharex="col")
    for col, sw in enumerate(("tanh", "sign")):
        win = result.sign_window[result.sign_window["switching"] == sw]
        t, event = win["t_s"].to_numpy(), win["event"].to_numpy(bool)
        axes[0, col].plot(t, win["S_x"], color="tab:purple", lw=0.9)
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


def report(result: SensitivityRun) -> str:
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


def reference_pair(result: SensitivityRun) -> tuple[int, float, int, float] | None:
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
