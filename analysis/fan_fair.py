"""The fan study by a fair measure (issue 23, item 2; missions/study_fan_fair.toml): each windy flight against its
calm twin (the calm cell of the same repeat: the same spawn points and turbulence seed), the wind-induced increase
of the fan-zone error and its ratio to calm, the onset of each law's degradation by the study's rule, and the
laws' increases compared against the spread between repeats.

    .venv/bin/python -m analysis.fan_fair RUN_DIR [--out DIR]      (RUN_DIR: the sweep's --out)

The rule (stated in the study file before its run): per repeat, law and windy cell, dE = E(cell) - E(calm) and
E(cell) / E(calm) of the fan-zone error E (mean over followers); per cell the median over repeats and the range.
A law degrades (1 m outlet) at the lowest outlet speed where the median dE exceeds INCREASE_LIMIT_M or the median
ratio exceeds RATIO_LIMIT (a flight that did not complete counts as above both). "Alg 37 degrades first" holds
when Alg 37's onset is at a lower outlet speed than the proposed law's, or it has one and the proposed law none.

Writes fan_fair_flights.csv (one row per flight, with its twin's error), fan_fair_cells.csv (per law and cell),
fan_fair.json (onsets and the verdict) and report.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.cli import print_report
from analysis.fan_study import fan_outlet
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.sweep import read_manifest, read_rows

LAWS = ("proposed", "alg37")
INCREASE_LIMIT_M = 0.25     # the study file's (a)
RATIO_LIMIT = 2.0           # the study file's (b)
JUDGED_DIAMETER_M = 1.0     # the claim is judged on the 1 m outlet


def twin_flights(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, algorithm) flight: outlet, repeat, completed, events per follower, the errors, and
    for a windy flight its calm twin's fan-zone error, the increase and the ratio."""
    g = rows[rows["algorithm"].isin(LAWS)].groupby(["scenario", "algorithm"], sort=True)
    f = g[["wind", "repeat", "seed"]].first()
    f["completed"] = g["completed"].all()
    f["events_per_follower"] = g["events"].mean()
    f["mean_consensus_error_m"] = g["mean_consensus_error_m"].mean()
    f["fan_zone_mean_error_m"] = g["fan_zone_mean_error_m"].mean()
    f = f.reset_index()
    outlet = np.array([fan_outlet(w) for w in f["wind"]], float).reshape(-1, 2)
    f["fan_outlet_speed_m_s"], f["fan_outlet_diameter_m"] = outlet[:, 0], outlet[:, 1]
    if f["fan_outlet_speed_m_s"].isna().any():
        bad = sorted(set(f.loc[f["fan_outlet_speed_m_s"].isna(), "wind"]))
        raise ConfigError(f"winds {bad}: not a scaled fan or calm air; a fair fan study varies fan_outlet_*")
    calm = f[f["fan_outlet_speed_m_s"] == 0].set_index(["repeat", "algorithm"])
    if calm.index.duplicated().any():
        raise ConfigError("more than one calm flight per repeat and law: the twins are ambiguous (a fair fan study "
                          "has one calm cell, spawn_per = \"repeat\")")
    key = list(zip(f["repeat"], f["algorithm"]))
    f["calm_fan_zone_mean_error_m"] = [calm["fan_zone_mean_error_m"].get(k, math.nan) for k in key]
    f["calm_completed"] = [bool(calm["completed"].get(k, False)) for k in key]
    f["calm_seed"] = [calm["seed"].get(k, -1) for k in key]
    f["increase_m"] = f["fan_zone_mean_error_m"] - f["calm_fan_zone_mean_error_m"]
    f["ratio"] = f["fan_zone_mean_error_m"] / f["calm_fan_zone_mean_error_m"]
    return f


def cells(f: pd.DataFrame) -> pd.DataFrame:
    """Per law and windy cell: repeats, completed, the median and range of the increase and the ratio."""
    windy = f[f["fan_outlet_speed_m_s"] > 0]
    out = []
    for (speed, diameter, alg), g in windy.groupby(["fan_outlet_speed_m_s", "fan_outlet_diameter_m", "algorithm"],
                                                   sort=True):
        ok = g[g["completed"] & g["calm_completed"]]
        inc, rat = ok["increase_m"].to_numpy(float), ok["ratio"].to_numpy(float)
        out.append({"fan_outlet_speed_m_s": speed, "fan_outlet_diameter_m": diameter, "algorithm": alg,
                    "repeats": len(g), "completed": len(ok),
                    "fan_zone_mean_error_m_median": float(ok["fan_zone_mean_error_m"].median()),
                    "calm_fan_zone_mean_error_m_median": float(ok["calm_fan_zone_mean_error_m"].median()),
                    "increase_m_median": float(np.median(inc)) if len(inc) else math.nan,
                    "increase_m_range": float(np.ptp(inc)) if len(inc) else math.nan,
                    "ratio_median": float(np.median(rat)) if len(rat) else math.nan,
                    "ratio_range": float(np.ptp(rat)) if len(rat) else math.nan,
                    "events_per_follower_median": float(ok["events_per_follower"].median())})
    return pd.DataFrame(out)


def degraded(c: pd.Series) -> bool:
    """The study's rule at one cell: an incomplete flight, or the median increase or ratio over its limit."""
    return bool(c["completed"] < c["repeats"] or c["increase_m_median"] > INCREASE_LIMIT_M
                or c["ratio_median"] > RATIO_LIMIT)


def onsets(c: pd.DataFrame, diameter: float = JUDGED_DIAMETER_M) -> dict:
    """Per law, the lowest outlet speed (of the judged diameter) where it has degraded (None: not up to the
    fastest flown)."""
    out = {}
    for alg in LAWS:
        g = c[(c["algorithm"] == alg) & (c["fan_outlet_diameter_m"] == diameter)].sort_values("fan_outlet_speed_m_s")
        hit = [float(r["fan_outlet_speed_m_s"]) for _, r in g.iterrows() if degraded(r)]
        out[alg] = hit[0] if hit else None
    return out


def comparisons(c: pd.DataFrame) -> pd.DataFrame:
    """Per windy cell: the laws' median increases, their difference (Alg 37 - proposed), the spread (the larger
    range) and what it says."""
    out = []
    for (speed, diameter), g in c.groupby(["fan_outlet_speed_m_s", "fan_outlet_diameter_m"], sort=True):
        by = g.set_index("algorithm")
        if not set(LAWS) <= set(by.index):
            continue
        d = by.loc["alg37", "increase_m_median"] - by.loc["proposed", "increase_m_median"]
        spread = max(by.loc["alg37", "increase_m_range"], by.loc["proposed", "increase_m_range"])
        say = ("within spread" if abs(d) <= spread else "Alg 37's increase larger" if d > 0
               else "proposed's increase larger")
        out.append({"fan_outlet_speed_m_s": speed, "fan_outlet_diameter_m": diameter,
                    "proposed_increase_m": by.loc["proposed", "increase_m_median"],
                    "alg37_increase_m": by.loc["alg37", "increase_m_median"], "difference_m": d,
                    "spread_m": spread, "verdict": say})
    return pd.DataFrame(out)


def claim(on: dict) -> str:
    a, p = on["alg37"], on["proposed"]
    if a is None and p is None:
        return "neither degrades"
    if a is not None and (p is None or a < p):
        return "Alg 37 degrades first"
    if p is not None and (a is None or p < a):
        return "the proposed law degrades first"
    return "both degrade at the same outlet speed"


def _md(df: pd.DataFrame) -> list[str]:
    lines = ["| " + " | ".join(df.columns) + " |", "|" + "|".join("---" for _ in df.columns) + "|"]
    for r in df.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    return lines


def write_fan_fair(run_dir: str | Path, out: str | Path) -> Path:
    run_dir, out = Path(run_dir), Path(out)
    manifest = read_manifest(run_dir)
    f = twin_flights(read_rows(run_dir))
    c = cells(f)
    on = onsets(c)
    cmp_ = comparisons(c)
    verdict = claim(on)
    out.mkdir(parents=True, exist_ok=True)
    f.to_csv(out / "fan_fair_flights.csv", index=False, float_format="%.6g")
    c.to_csv(out / "fan_fair_cells.csv", index=False, float_format="%.6g")
    cmp_.to_csv(out / "fan_fair_comparison.csv", index=False, float_format="%.6g")
    (out / "fan_fair.json").write_text(json.dumps(
        {"study": manifest.get("name"), "flights": len(f), "completed": int(f["completed"].sum()),
         "increase_limit_m": INCREASE_LIMIT_M, "ratio_limit": RATIO_LIMIT, "judged_diameter_m": JUDGED_DIAMETER_M,
         "onset_speed_m_s": on, "verdict": verdict,
         "comparison": cmp_["verdict"].tolist()}, indent=2) + "\n")
    calm = f[f["fan_outlet_speed_m_s"] == 0]
    lines = [f"# The fan study by the wind-induced increase: study `{manifest.get('name')}`", "",
             f"{len(f)} flights ({int(f['completed'].sum())} completed). Every windy flight against its calm twin "
             "(the calm flight of the same repeat: the same spawn points and turbulence seed). E = fan-zone mean "
             "consensus error, mean over followers; per cell the median over repeats and the range (max - min). "
             "Rule: missions/study_fan_fair.toml.", "",
             "Calm flights, fan-zone error per repeat: " + "; ".join(
                 f"{registry.label(a)} " + ", ".join(f"{v:.3f}" for v in calm[calm['algorithm'] == a]
                                                     .sort_values('repeat')['fan_zone_mean_error_m'])
                 for a in LAWS) + " m.", "", "## Per cell", ""]
    shown = c.assign(algorithm=c["algorithm"].map(registry.label))
    lines += _md(shown)
    lines += ["", "## The laws' increases against the spread between repeats", ""] + _md(cmp_)
    lines += ["", "## The rule's answer", "",
              f"Onset (1 m outlet; median increase > {INCREASE_LIMIT_M:g} m or median ratio > {RATIO_LIMIT:g}): "
              + "; ".join(f"{registry.label(a)} " + (f"at {on[a]:g} m/s" if on[a] is not None
                                                      else "none up to the fastest flown") for a in LAWS)
              + f". **{verdict}.**"]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.fan_fair", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/fan_fair)")
    args = parser.parse_args(argv)
    return print_report(lambda: write_fan_fair(args.run_dir, args.out or args.run_dir / "fan_fair"))


if __name__ == "__main__":
    sys.exit(main())
