"""Equal-events fronts in flight (issue 23, item 1): each law's trigger settings of a SITL study
(missions/study_fronts.toml, design = "paired") on the events-error plane, and each law's best error within an
event budget, with the spread between repeats beside the difference between the laws.

    .venv/bin/python -m analysis.sitl_fronts RUN_DIR [--out DIR]      (RUN_DIR: the sweep's --out)

The rule (stated in the study file before its run): per setting (a law's cell of the study), the mean over its
repeats of the events per follower (mean over followers) and of the mean and fan-zone consensus errors (mean over
followers); a setting with a flight that did not complete is left out. A law's best error within a budget E is
the smallest repeat-mean error among its settings with repeat-mean events per follower <= E. At a budget where
both laws have a setting, the difference (proposed - Alg 37) is "shown" when it is larger than the spread, the
larger of the two chosen settings' ranges over their repeats (max - min); otherwise "within spread".

A setting is read from the flight's own mission (`flights/<flight_dir>/mission.toml`, as the flight used it),
since the sweep's rows carry only tau and alg37_D among the trigger knobs.

Writes into DIR: fronts_flights.csv (one row per flight), fronts_settings.csv (per setting: repeats, means,
ranges), fronts_budget.csv (per measure and budget), fronts_equal_error.csv (each law's best error and the fewest
events at which the other law reaches it), fronts.json (the verdicts and counts), fronts.png and
report.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.cli import print_report
from etasmc_sitl.config import read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.sweep import FLIGHTS, read_manifest, read_rows

LAWS = ("proposed", "alg37")
# events per follower (repeat mean); the study file states them
BUDGETS = (75, 100, 150, 200, 300, 400, 500)
MEASURES = {"mean_consensus_error_m": "mean consensus error", "fan_zone_mean_error_m": "fan-zone error"}


def _setting(algorithm: str, mission: dict) -> dict:
    """The trigger knobs of `algorithm` in a flight's mission mapping, and a label (the registry's
    `Law.trigger_knobs`, read from the law's own section)."""
    law = registry.law(algorithm)
    if law.trigger_knobs is None:
        raise ConfigError(f"{algorithm}: the registry names no trigger knobs for it; a fronts report compares "
                          f"{', '.join(LAWS)}")
    return law.trigger_knobs(mission[law.section])


def flight_table(run_dir: str | Path) -> pd.DataFrame:
    """One row per (scenario, algorithm) flight: cell, repeat, completed, the law's setting, events per follower
    and the two errors (means over followers)."""
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    if manifest.get("mode") != "sitl":
        raise ConfigError(f"{run_dir}: a fronts report needs a SITL sweep (manifest mode {manifest.get('mode')!r})")
    rows = read_rows(run_dir)
    rows = rows[rows["algorithm"].isin(LAWS)]
    out = []
    for (scenario, algorithm), g in rows.groupby(["scenario", "algorithm"], sort=True):
        flight_dir = run_dir / str(g["flight_dir"].iloc[0])
        mission_file = flight_dir / "mission.toml"
        if not mission_file.is_file():
            raise ConfigError(f"{mission_file}: missing; a fronts report reads each flight's mission from its folder")
        setting = _setting(algorithm, read_toml(mission_file))
        out.append({"scenario": int(scenario), "algorithm": algorithm, "cell": int(g["cell"].iloc[0]),
                    "repeat": int(g["repeat"].iloc[0]), "seed": int(g["seed"].iloc[0]),
                    "completed": bool(g["completed"].all()), **setting,
                    "events_per_follower": float(g["events"].mean()),
                    "mean_consensus_error_m": float(g["mean_consensus_error_m"].mean()),
                    "fan_zone_mean_error_m": float(g["fan_zone_mean_error_m"].mean()),
                    "worst_follower_error_m": float(g["mean_consensus_error_m"].max())})
    return pd.DataFrame(out)


def setting_table(flights: pd.DataFrame) -> pd.DataFrame:
    """Per (algorithm, cell): repeats, completed repeats, the setting, and per quantity the repeat mean and range
    (max - min). Settings with a flight that did not complete have complete = False."""
    out = []
    for (algorithm, cell), g in flights.groupby(["algorithm", "cell"], sort=True):
        r = {"algorithm": algorithm, "cell": int(cell), "label": g["label"].iloc[0], "repeats": len(g),
             "complete": bool(g["completed"].all())}
        for k in ("tau", "beta", "alg37_K1", "alg37_rho_b"):
            if k in g and g[k].notna().any():
                r[k] = float(g[k].iloc[0])
        for q in ("events_per_follower", *MEASURES):
            v = g[q].to_numpy(float)
            r[q] = float(np.mean(v))
            r[f"{q}_range"] = float(np.max(v) - np.min(v))
        out.append(r)
    return pd.DataFrame(out)


def budget_table(settings: pd.DataFrame, budgets=BUDGETS) -> pd.DataFrame:
    """Per measure and budget: each law's best repeat-mean error within the budget, its setting, events and
    repeat range; the difference proposed - Alg 37, the spread (the larger range) and the verdict."""
    ok = settings[settings["complete"]]
    rows = []
    for measure in MEASURES:
        for budget in budgets:
            r: dict = {"measure": measure, "event_budget_per_follower": budget}
            for law in LAWS:
                s = ok[(ok["algorithm"] == law) & (ok["events_per_follower"] <= budget)]
                if s.empty:
                    r |= {f"{law}_best_error_m": np.nan, f"{law}_setting": "", f"{law}_events_per_follower": np.nan,
                          f"{law}_range_m": np.nan}
                    continue
                best = s.loc[s[measure].idxmin()]
                r |= {f"{law}_best_error_m": best[measure], f"{law}_setting": best["label"],
                      f"{law}_events_per_follower": best["events_per_follower"],
                      f"{law}_range_m": best[f"{measure}_range"]}
            diff = r["proposed_best_error_m"] - r["alg37_best_error_m"]
            spread = max(r["proposed_range_m"], r["alg37_range_m"])
            r["difference_m"] = diff
            r["spread_m"] = spread
            if np.isnan(diff):
                r["verdict"] = "one law has no setting"
            elif abs(diff) <= spread:
                r["verdict"] = "within spread"
            else:
                r["verdict"] = "proposed lower" if diff < 0 else "Alg 37 lower"
            rows.append(r)
    return pd.DataFrame(rows)


def equal_error(settings: pd.DataFrame) -> pd.DataFrame:
    """Per measure and law: its best repeat-mean error over all its settings (and that setting's events), and the
    fewest events per follower at which the other law's setting reaches that error or lower (NaN: none does)."""
    ok = settings[settings["complete"]]
    rows = []
    for measure in MEASURES:
        for law, other in (("alg37", "proposed"), ("proposed", "alg37")):
            mine = ok[ok["algorithm"] == law]
            if mine.empty:
                continue
            best = mine.loc[mine[measure].idxmin()]
            theirs = ok[(ok["algorithm"] == other) & (ok[measure] <= best[measure])]
            match = theirs.loc[theirs["events_per_follower"].idxmin()] if len(theirs) else None
            rows.append({"measure": measure, "law": law, "best_error_m": best[measure], "setting": best["label"],
                         "events_per_follower": best["events_per_follower"], "other_law": other,
                         "other_fewest_events_per_follower": match["events_per_follower"] if match is not None
                         else np.nan,
                         "other_setting": match["label"] if match is not None else "",
                         "other_error_m": match[measure] if match is not None else np.nan})
    return pd.DataFrame(rows)


def verdicts(budget: pd.DataFrame) -> dict:
    """Per measure: the budgets with both laws, and how many of them say what. The claim "fewer events at equal
    error" holds on a measure when the proposed law is lower by more than the spread at every such budget."""
    out = {}
    for measure, g in budget.groupby("measure", sort=False):
        both = g[g["verdict"] != "one law has no setting"]
        counts = both["verdict"].value_counts().to_dict()
        holds = bool(len(both)) and bool((both["verdict"] == "proposed lower").all())
        out[measure] = {"budgets_with_both_laws": [int(b) for b in both["event_budget_per_follower"]],
                        "proposed_lower": int(counts.get("proposed lower", 0)),
                        "alg37_lower": int(counts.get("Alg 37 lower", 0)),
                        "within_spread": int(counts.get("within spread", 0)),
                        "claim_holds": holds}
    return out


def figure(flights: pd.DataFrame, settings: pd.DataFrame, path: Path) -> Path:
    from analysis.plotting import new_figure, save_figure, styled

    with styled():
        fig = new_figure(7.5, 3.0, layout="constrained")
        axes = fig.subplots(1, 2)
        for ax, (measure, title) in zip(axes, MEASURES.items()):
            for law in LAWS:
                L = registry.law(law)
                f = flights[(flights["algorithm"] == law) & flights["completed"]]
                s = settings[(settings["algorithm"] == law) & settings["complete"]].sort_values("events_per_follower")
                ax.scatter(f["events_per_follower"], f[measure], s=6, color=L.colour, alpha=0.35, linewidths=0)
                lo = s[measure] - f.groupby("cell")[measure].min().reindex(s["cell"]).to_numpy()
                hi = f.groupby("cell")[measure].max().reindex(s["cell"]).to_numpy() - s[measure]
                ax.errorbar(s["events_per_follower"], s[measure], yerr=[lo, hi], fmt=L.marker, color=L.colour,
                            ms=4, lw=0.8, capsize=2, label=f"{L.label} (setting mean, repeat range)")
                # the front: best error within each budget, as a step
                ev = s["events_per_follower"].to_numpy()
                best = np.minimum.accumulate(s[measure].to_numpy())
                ax.step(ev, best, where="post", color=L.colour, lw=0.8, alpha=0.8)
            ax.set_xlabel("events per follower (mean over followers)")
            ax.set_ylabel(f"{title} (m)")
            ax.set_title(f"{title}: each dot one flight")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper right")
        fig.suptitle(f"Equal-events fronts in flight (SITL, paper flight, {int(flights['repeat'].max()) + 1} seeded "
                     "repeats per setting)")
        save_figure(fig, path)
    return path


def _md(df: pd.DataFrame, cols: list[str]) -> list[str]:
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in df[cols].itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    return lines


def report(flights: pd.DataFrame, settings: pd.DataFrame, budget: pd.DataFrame, verdict: dict,
           manifest: dict) -> str:
    n_flights, done = len(flights), int(flights["completed"].sum())
    lines = [f"# Equal-events fronts in flight: study `{manifest.get('name')}`", "",
             f"{n_flights} flights ({done} completed), {settings['cell'].nunique()} settings per law x "
             f"{int(flights['repeat'].max()) + 1} repeats (spawn points and turbulence seeded per repeat). "
             "Events per follower and errors are means over the followers; per setting, the mean over its "
             "repeats and the range (max - min) between them. Rule: missions/study_fronts.toml.", "",
             "## Settings", ""]
    cols = ["algorithm", "label", "repeats", "complete", "events_per_follower", "events_per_follower_range",
            "mean_consensus_error_m", "mean_consensus_error_m_range", "fan_zone_mean_error_m",
            "fan_zone_mean_error_m_range"]
    lines += _md(settings.sort_values(["algorithm", "events_per_follower"]), cols)
    for measure, title in MEASURES.items():
        b = budget[budget["measure"] == measure]
        lines += ["", f"## Best {title} within an event budget", ""]
        lines += _md(b, ["event_budget_per_follower", "proposed_best_error_m", "proposed_setting",
                         "proposed_range_m", "alg37_best_error_m", "alg37_setting", "alg37_range_m",
                         "difference_m", "spread_m", "verdict"])
        v = verdict[measure]
        lines += ["", f"*{title}:* of {len(v['budgets_with_both_laws'])} budgets with a setting of both laws, the "
                  f"proposed law is lower by more than the spread at {v['proposed_lower']}, Alg 37 at "
                  f"{v['alg37_lower']}, and the difference is within the spread at {v['within_spread']}: "
                  f"\"fewer events at equal error\" {'holds' if v['claim_holds'] else 'does not hold'} on this "
                  "measure by the study's rule."]
    eq = equal_error(settings)
    lines += ["", "## At equal error", "",
              "Each law's best error over all its settings, and the fewest events per follower at which the other "
              "law's setting (repeat means) reaches it (`fronts_equal_error.csv`):", ""]
    lines += _md(eq, ["measure", "law", "best_error_m", "setting", "events_per_follower", "other_law",
                      "other_fewest_events_per_follower", "other_setting", "other_error_m"])
    lines += ["", "![fronts](fronts.png)", "",
              "*fronts.png: each law's flights on the events-error plane (left: mean consensus error; right: the "
              "fan-zone error), one small dot per flight, the setting's repeat mean with its range as a bar, and "
              "the step line each law's best error within a budget.*"]
    return "\n".join(lines) + "\n"


def write_fronts(run_dir: str | Path, out: str | Path, *, plots: bool = True) -> Path:
    run_dir, out = Path(run_dir), Path(out)
    manifest = read_manifest(run_dir)
    flights = flight_table(run_dir)
    settings = setting_table(flights)
    budget = budget_table(settings)
    verdict = verdicts(budget)
    out.mkdir(parents=True, exist_ok=True)
    flights.to_csv(out / "fronts_flights.csv", index=False, float_format="%.10g")   # the others follow from it
    settings.to_csv(out / "fronts_settings.csv", index=False, float_format="%.6g")
    budget.to_csv(out / "fronts_budget.csv", index=False, float_format="%.6g")
    equal_error(settings).to_csv(out / "fronts_equal_error.csv", index=False, float_format="%.6g")
    (out / "fronts.json").write_text(json.dumps(
        {"study": manifest.get("name"), "flights": len(flights), "completed": int(flights["completed"].sum()),
         "budgets_per_follower": list(BUDGETS), "verdict": verdict}, indent=2) + "\n")
    if plots:
        figure(flights, settings, out / "fronts.png")
    (out / "report.md").write_text(report(flights, settings, budget, verdict, manifest))
    return out / "report.md"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.sitl_fronts", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help=f"a SITL sweep's run folder (its {FLIGHTS}/ and rows/)")
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/fronts)")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = args.out or args.run_dir / "fronts"
    return print_report(lambda: write_fronts(args.run_dir, out, plots=not args.no_plots))


if __name__ == "__main__":
    sys.exit(main())
