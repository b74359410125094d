"""A latency margin by a stated rule (issue 23, item 3; missions/study_latency.toml): each impaired flight against
its zero-latency twin (the cell without impairment of the same repeat: the same spawn points and simulator seed),
whether the formation holds, and each law's margin.

    .venv/bin/python -m analysis.latency_margin RUN_DIR [--out DIR]      (RUN_DIR: the sweep's --out)

The rule (stated in the study file before its run): a law holds at a cell when every repeat's flight completed and
its mean consensus error (mean over followers) is at most ERROR_FACTOR x its zero-latency twin's. Its margin is
the largest cell up to which it holds at every cell. The missions' design meets the target when both laws hold at
TARGET (one-way latency ms, jitter ms, loss).

Writes latency_flights.csv (one row per flight: the impairment read from the flight's own mission.toml, the twin's
error and the ratio), latency_cells.csv (per law and cell), latency.json (margins, the target's answer) and
report.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import pandas as pd

from analysis.cli import print_report
from analysis.fan_study import skipped_tick_share
from etasmc_sitl.config import read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.sweep import read_manifest, read_rows

LAWS = ("proposed", "alg37")
ERROR_FACTOR = 2.0
TARGET = (100.0, 20.0, 0.05)
REFERENCE_LOSS = 1e-6


def flights(run_dir: Path) -> pd.DataFrame:
    rows = read_rows(run_dir)
    rows = rows[rows["algorithm"].isin(LAWS)]
    out = []
    for (scenario, alg), g in rows.groupby(["scenario", "algorithm"], sort=True):
        mission = run_dir / str(g["flight_dir"].iloc[0]) / "mission.toml"
        sim = read_toml(mission).get("sim", {}) if mission.is_file() else {}
        why = g.loc[~g["completed"], "reason"]
        out.append({"scenario": int(scenario), "algorithm": alg, "cell": int(g["cell"].iloc[0]),
                    "repeat": int(g["repeat"].iloc[0]), "latency_ms": float(g["latency_ms"].iloc[0]),
                    "jitter_ms": float(sim.get("jitter_ms", math.nan)), "loss": float(g["loss"].iloc[0]),
                    "completed": bool(g["completed"].all()), "reason": why.iloc[0] if len(why) else "completed",
                    "events_per_follower": float(g["events"].mean()),
                    "mean_consensus_error_m": float(g["mean_consensus_error_m"].mean()),
                    "max_consensus_error_m": float(g["max_consensus_error_m"].max()),
                    "skipped_tick_share": skipped_tick_share(run_dir / str(g["flight_dir"].iloc[0]))})
    f = pd.DataFrame(out)
    if f.empty:
        raise ConfigError(f"{run_dir}: no flights of {', '.join(LAWS)}")
    # the reference: no latency, no jitter, loss below REFERENCE_LOSS (the study's 1e-9 keeps it on the real-time
    # clock of the impaired cells)
    zero = f[(f["latency_ms"] == 0) & (f["jitter_ms"] == 0) & (f["loss"] < REFERENCE_LOSS)]
    zero = zero.set_index(["repeat", "algorithm"])
    if zero.empty or zero.index.duplicated().any():
        raise ConfigError("a latency study needs exactly one reference cell (latency and jitter 0, loss < "
                          f"{REFERENCE_LOSS:g}) per repeat")
    key = list(zip(f["repeat"], f["algorithm"]))
    f["twin_error_m"] = [zero["mean_consensus_error_m"].get(k, math.nan) for k in key]
    f["twin_completed"] = [bool(zero["completed"].get(k, False)) for k in key]
    f["error_ratio"] = f["mean_consensus_error_m"] / f["twin_error_m"]
    f["holds"] = f["completed"] & f["twin_completed"] & (f["error_ratio"] <= ERROR_FACTOR)
    return f


def cells(f: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (cell, alg), g in f.groupby(["cell", "algorithm"], sort=True):
        out.append({"cell": int(cell), "algorithm": alg, "latency_ms": g["latency_ms"].iloc[0],
                    "jitter_ms": g["jitter_ms"].iloc[0], "loss": g["loss"].iloc[0], "repeats": len(g),
                    "completed": int(g["completed"].sum()), "holds": bool(g["holds"].all()),
                    "mean_consensus_error_m_max": float(g["mean_consensus_error_m"].max()),
                    "error_ratio_max": float(g["error_ratio"].max()),
                    "events_per_follower_median": float(g["events_per_follower"].median()),
                    "skipped_tick_share_max": float(g["skipped_tick_share"].max()),
                    "reasons": "; ".join(sorted(set(g.loc[~g["completed"], "reason"])))})
    return pd.DataFrame(out)


def margins(c: pd.DataFrame) -> dict:
    """Per law: the largest cell (by latency) up to which it holds at every cell, and the first it does not."""
    out = {}
    for alg in LAWS:
        g = c[c["algorithm"] == alg].sort_values("latency_ms")
        held, first_not = None, None
        for _, r in g.iterrows():
            if not r["holds"]:
                first_not = [r["latency_ms"], r["jitter_ms"], r["loss"]]
                break
            held = [r["latency_ms"], r["jitter_ms"], r["loss"]]
        at = g[(g["latency_ms"] == TARGET[0]) & (g["jitter_ms"] == TARGET[1]) & (g["loss"] == TARGET[2])]
        out[alg] = {"holds_up_to": held, "first_not_held": first_not,
                    "holds_at_target": bool(len(at)) and bool(at["holds"].all())}
    return out


def write_latency(run_dir: str | Path, out: str | Path) -> Path:
    run_dir, out = Path(run_dir), Path(out)
    manifest = read_manifest(run_dir)
    f = flights(run_dir)
    c = cells(f)
    m = margins(c)
    meets = all(m[a]["holds_at_target"] for a in LAWS)
    out.mkdir(parents=True, exist_ok=True)
    f.to_csv(out / "latency_flights.csv", index=False, float_format="%.6g")
    c.to_csv(out / "latency_cells.csv", index=False, float_format="%.6g")
    (out / "latency.json").write_text(json.dumps({"study": manifest.get("name"), "error_factor": ERROR_FACTOR,
                                                  "target": list(TARGET), "margins": m,
                                                  "design_meets_target": meets}, indent=2) + "\n")
    cols = list(c.columns)
    shown = c.assign(algorithm=c["algorithm"].map(registry.label))
    lines = [f"# Latency margin: study `{manifest.get('name')}`", "",
             f"{len(f)} flights ({int(f['completed'].sum())} completed). Holds = every repeat completed and its mean "
             f"consensus error <= {ERROR_FACTOR:g} x its zero-latency twin's (same spawn points and seed). Rule: "
             "missions/study_latency.toml.", "",
             "| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in shown.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    lines += [""]
    for a in LAWS:
        h, n = m[a]["holds_up_to"], m[a]["first_not_held"]
        lines.append(f"- {registry.label(a)}: holds up to "
                     + (f"{h[0]:g} ms +- {h[1]:g} ms, {100 * h[2]:g} % loss" if h else "no cell")
                     + (f"; not at {n[0]:g} ms +- {n[1]:g} ms, {100 * n[2]:g} % loss" if n else "; at every cell flown")
                     + f"; at the target {TARGET[0]:g} ms +- {TARGET[1]:g} ms, {100 * TARGET[2]:g} %: "
                     + ("holds" if m[a]["holds_at_target"] else "does not hold") + ".")
    lines += ["", f"The missions' design {'meets' if meets else 'does not meet'} the target by the study's rule."]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.latency_margin", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    return print_report(lambda: write_latency(args.run_dir, args.out or args.run_dir / "latency"))


if __name__ == "__main__":
    sys.exit(main())
