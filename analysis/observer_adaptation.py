"""Does the observer's adaptation matter? (issue 23, item 4.) The proposed law on the paper's numerical study
(missions/numerical_study.toml) with each observer variant, and beside every adaptive variant the same observer
with its gain held fixed, so that what the adaptation of G (dG/dt = |E| - alpha_g G) adds is what differs.

A variant's gains k1..k4 come from max(G, G_floor) ("floor"; "paper" has no floor). The fixed-gain counterpart
of a variant is "floor" with G_floor = the value held and alpha_g = FIXED_ALPHA_G: G then stays near
|E| / FIXED_ALPHA_G, far below the floor, so the gains are the floor's at every sample (each row says how far
below: `G_max` against `G_floor`). Two fixed counterparts per adaptive variant:
  - `fixed_at_floor`: the variant's own floor held (for "paper", no floor: the counterpart is at G(0));
  - `fixed_at_mean`: G held at the variant's own time-mean G after the transient (2 s) where that is above the
    floor (the best single constant the adaptation might be standing in for).
The adaptation "matters" for a variant where G actually rises above its floor (`gain_above_floor_share` > 0:
the share of samples after 2 s whose gains are G's, not the floor's) and the adaptive observer beats both
fixed counterparts on the law's error after 5 s and on |d - dh|.

    .venv/bin/python -m analysis.observer_adaptation [--out analysis/examples/observer_adaptation]

Writes observer_adaptation.csv (one row per run) and report.md (the table, and the verdict computed from it).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import Scenario, load_scenario
from etasmc_sitl.runlog.stats import LATE_S, TRANSIENT_S

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "missions" / "numerical_study.toml"
DEFAULT_OUT = ROOT / "analysis" / "examples" / "observer_adaptation"
FIXED_ALPHA_G = 100.0     # a leak this fast keeps G at |E| / 100: the floor sets the gains throughout
# the adaptive variants tried: (label, observer, G_floor, alpha_g, G_init)
ADAPTIVE = (
    ("paper (as printed)", "paper", 0.0, 0.1, 0.25),
    ("paper, alpha_g 0.01", "paper", 0.0, 0.01, 0.25),
    ("paper, alpha_g 0.001", "paper", 0.0, 0.001, 0.25),
    ("floor 2 (ours)", "floor", 2.0, 0.1, 0.25),
    ("floor 2, alpha_g 0.001", "floor", 2.0, 0.001, 0.25),
    ("floor 0.5", "floor", 0.5, 0.1, 0.25),
    ("floor 0.5, alpha_g 0.001", "floor", 0.5, 0.001, 0.25),
    ("floor 0.25, alpha_g 0.001", "floor", 0.25, 0.001, 0.25),
)


def run_one(scenario: Scenario, label: str, kind: str, observer: str, G_floor: float, alpha_g: float,
            G_init: float) -> dict:
    """One run of the proposed law with the observer given: events, errors, |d - dh| and G's range."""
    p = dataclasses.replace(scenario.proposed, observer=observer, G_floor=G_floor if G_floor > 0 else 2.0,
                            alpha_g=alpha_g, G_init=G_init)
    rec = simulate(dataclasses.replace(scenario, proposed=p), "proposed")
    t = rec.t_s
    after, late = t >= TRANSIENT_S - 1e-9, t >= LATE_S - 1e-9
    err = np.linalg.norm(rec.xt, axis=-1)                              # (T, N)
    resid = np.linalg.norm(rec.disturbance[:, None, :] - rec.dh, axis=-1)
    G = rec.G[after]
    floor = p.gain_floor
    d_after = rec.disturbance[after][:, None, :]                      # (T', 1, 3), the same for every follower
    above = np.abs(d_after - rec.dh[after]) > np.abs(d_after)         # (T', N, 3)
    return {
        "variant": label, "kind": kind, "observer": observer, "G_floor": floor, "alpha_g": alpha_g,
        "G_init": G_init, "total_events": int(rec.event.sum()),
        "mean_consensus_error_m": float(err.mean()), "mean_consensus_error_after_5s_m": float(err[late].mean()),
        "mean_abs_d_minus_dh_after_2s_m_s": float(resid[after].mean()),
        "mean_abs_d_after_2s_m_s": float(np.linalg.norm(rec.disturbance[after], axis=-1).mean()),
        "G_min": float(G.min()), "G_mean": float(G.mean()), "G_max": float(G.max()),
        "G_max_from_0s": float(rec.G.max()),
        # per axis, the share of samples after 2 s (every follower) where the estimate's error exceeds the signal
        **{f"share_error_above_signal_{ax}_after_2s": float(np.mean(above[..., k])) for k, ax in enumerate("xyz")},
        # per follower, to compare runs follower by follower
        "events_by_follower": "/".join(str(int(k)) for k in rec.event.sum(axis=0)),
        "mean_error_by_follower_m": "/".join(f"{v:.6f}" for v in err.mean(axis=0)),
        "gain_above_floor_share": float(np.mean(G > floor)) if floor > 0 else 1.0,
    }


def study(scenario: Scenario) -> pd.DataFrame:
    rows = []
    for label, observer, G_floor, alpha_g, G_init in ADAPTIVE:
        a = run_one(scenario, label, "adaptive", observer, G_floor, alpha_g, G_init)
        rows.append(a)
        held = G_floor if G_floor > 0 else G_init
        rows.append(run_one(scenario, f"{label}: G held at {held:g}", "fixed_at_floor", "floor", held,
                            FIXED_ALPHA_G, G_init))
        if a["G_mean"] > held * 1.01:
            rows.append(run_one(scenario, f"{label}: G held at its mean {a['G_mean']:.3g}", "fixed_at_mean",
                                "floor", a["G_mean"], FIXED_ALPHA_G, G_init))
    return pd.DataFrame(rows)


def verdict(df: pd.DataFrame) -> list[str]:
    """Per adaptive variant: does G rise above its floor, and does the adaptive observer beat its fixed
    counterparts (error after 5 s and |d - dh|)? Computed from the table."""
    out = []
    for label in df.loc[df["kind"] == "adaptive", "variant"]:
        a = df[(df["variant"] == label)].iloc[0]
        fixed = df[df["variant"].str.startswith(f"{label}: ")]
        beats = all(a["mean_consensus_error_after_5s_m"] < f["mean_consensus_error_after_5s_m"]
                    and a["mean_abs_d_minus_dh_after_2s_m_s"] < f["mean_abs_d_minus_dh_after_2s_m_s"]
                    for f in fixed.to_dict(orient="records"))
        same = all(f["events_by_follower"] == a["events_by_follower"]
                   and f["mean_error_by_follower_m"] == a["mean_error_by_follower_m"]
                   for f in fixed[fixed["kind"] == "fixed_at_floor"].to_dict(orient="records"))
        varies = a["gain_above_floor_share"] > 0
        if a["G_floor"] > 0 and not varies:
            what = (f"G stays below its floor {a['G_floor']:g} throughout (max {a['G_max_from_0s']:.3g} from t = 0, "
                    f"{a['G_max']:.3g} after 2 s): a fixed-gain observer" +
                    (" (events and mean errors identical follower by follower to G held at the floor)" if same
                     else ""))
        elif beats:
            what = (f"G varies ({a['G_min']:.3g}-{a['G_max']:.3g}, gains above the floor at "
                    f"{a['gain_above_floor_share']:.0%} of samples) and the adaptive observer beats every fixed "
                    "counterpart on both measures: the adaptation matters")
        else:
            what = (f"G varies ({a['G_min']:.3g}-{a['G_max']:.3g}, gains above the floor at "
                    f"{a['gain_above_floor_share']:.0%} of samples) but a fixed gain does as well or better on "
                    "error after 5 s or |d - dh|: the adaptation does not help")
        out.append(f"- **{label}**: {what}.")
    helped = any("the adaptation matters" in line for line in out)
    out.append("")
    out.append("Verdict: " + ("at least one variant's adaptation matters (above)." if helped else
                              "no variant tried has an adaptation that matters: where G varies, a constant gain "
                              "does as well or better; where the observer tracks, G sits under its floor."))
    return out


def report(df: pd.DataFrame) -> str:
    cols = ["variant", "G_floor", "alpha_g", "total_events", "mean_consensus_error_m",
            "mean_consensus_error_after_5s_m", "mean_abs_d_minus_dh_after_2s_m_s", "G_min", "G_mean", "G_max",
            "G_max_from_0s", "gain_above_floor_share"]
    lines = ["# Does the observer's adaptation matter? (numerical study, proposed law)", "",
             "`.venv/bin/python -m analysis.observer_adaptation` on missions/numerical_study.toml (30 s at 1 ms, "
             "5 followers); G's statistics after the 2 s transient over every follower (G_max_from_0s: from t = 0). A fixed-gain counterpart "
             f"is `floor` with alpha_g = {FIXED_ALPHA_G:g} (G stays near |E| / {FIXED_ALPHA_G:g}, under the "
             "floor held, so the gains are the floor's throughout).", "",
             "| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in df[cols].itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    return "\n".join(lines + [""] + verdict(df)) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.observer_adaptation",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    args = parser.parse_args(argv)
    df = study(load_scenario(args.scenario))
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "observer_adaptation.csv", index=False, float_format="%.6g")
    text = report(df)
    (args.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
