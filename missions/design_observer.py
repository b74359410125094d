"""Design step for the flight observer (issue 11, item 2): a disturbance observer that follows the fan's
wind-induced disturbance on PX4's closed velocity loop, by a rule stated here before any result.

The observer (4)-(5) on the loop model (`observer = "loop"`: the model driven by the command through a
first-order model of the closed velocity loop, time constant T = `loop_tau_s`) has, with its
super-twisting terms left out, the linear estimation-error dynamics

    E' = -k2 E + (dh - d),   (dh - d)' = -k4 E - d',   k2 = c2 G, k4 = c4 G^2,

a second-order loop with natural frequency wn = sqrt(c4) G and damping ratio zeta = c2 / (2 sqrt(c4)). At
the paper's experiment gains (c1 = c2 = 0.1, c3 = c4 = 0.3) zeta = 0.09: the estimate rings (measured: it
swings at about 3 s in the fan flight, corr 0.60); and G, which only grows with |E| (dG/dt = |E| - alpha_g
G), stays near its start 0.1 while the loop model explains the motion, so wn is far below the fan's
crossing time.

THE RULE (fixed before its results; `rule()` computes it, the table below is its outcome):
  1. keep the paper's structure and its experiment gains c1, c3, c4, alpha_g, G(0);
  2. c2 as damped as the paper's own condition (6) allows with a margin: the left side of (6) at 90 % of
     its right side, c2 = sqrt(0.9 * 4 c3 c4 / (9 c1^2 + 8 c3)) (zeta = 0.33 at the paper's c1, c3, c4:
     condition (6) itself caps zeta near 1 / (2 sqrt(2)));
  3. a floor on the G the gains use (`observer = "loop_floor"`, `G_floor`) so that wn is at least the
     identified loop's bandwidth 1 / T: G_floor = 1 / (T sqrt(c4)). Slower, the observer cannot follow what
     the loop lets through; faster, it would estimate what the law cannot act on before the loop does.

RULE 1's OUTCOME AND RULE 2 (stated after rule 1's table, from its diagnosis): in the direct fan flights at
60 ms, rule 1 flew the lowest formation error of the variants but its estimate did not follow the wind
(correlation 0.24-0.69 on the jet's axis) and the follower in the jet oscillated, growing. Replaying the
recorded commands through loop models against the vehicles' true velocity showed why: the single lag T + L,
driven by the command as the law sends it, misses the vehicle's velocity by 0.09-0.10 m/s RMS on the axis
without wind, more than the whole wind-induced disturbance (0.03-0.10 m/s RMS): the observer estimates the
model's error. The identified step's own T with its dead time L plus the link's latency (60 ms, what the
design must tolerate) as a lag before it misses by 0.025 m/s. Rule 2 is rule 1 with that model, per axis
(PX4's vertical loop is faster: T 0.21 s, L 0.02 s on the stock loop, against 0.57 s and 0.10 s across; the
first SITL flight with the horizontal model on z too showed dh_z swinging by 0.13 m/s RMS): `loop_tau_s` = T
and `loop_delay_s` = L + 0.06 s of each axis's identified step (benchmarks/results/velocity_loop.json); c2 and
G_floor as rule 1's.

The script flies the paper's mission on the plant directly (JSBSim QAV250s through the mission's wind table,
the fleet's law code, each command 60 ms late: missions/tune_proposed.py's `fly_direct`, no MAVLink) for each
variant, fan on and off, and reports the formation's error, events and the observer's tracking against the
wind-induced disturbance the plant applied (runlog.observer: per follower and axis, correlation and RMS
residual beside the signal's RMS; the disturbance is the ground velocity the wind put on each vehicle
through its loop, from the loop's identified wind-step response). Variants: "mission" (the mission's
[proposed] as it is: rule 2 since it was adopted), "slow" (the missions' earlier observer, the paper's at 0.03 x
its gains), "paper" (the printed observer at the paper's experiment gains), "loop", "loop_floor" (G_floor 2,
the option's default), "rule" and "rule2" (the rules above), all at the mission's beta, tau, Lambda, K(0).

Run: .venv/bin/python missions/design_observer.py [--mission missions/paper_experiment.toml]
         [--out analysis/examples/observer_design] [--delay-ticks 3] [--variants mission,slow,paper,...]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "missions"))

from tune_proposed import PAPER_OBSERVER_GAINS, fly_direct, identified_loop, identified_loop_tau  # noqa: E402

from etasmc_sitl.fleet.mission import load_mission  # noqa: E402
from etasmc_sitl.laws.proposed import ProposedParams, check_observer_gains  # noqa: E402
from etasmc_sitl.plant.identify import wind_response  # noqa: E402
from etasmc_sitl.runlog.flight import in_zone  # noqa: E402
from etasmc_sitl.runlog.observer import observer_tracking, wind_disturbance  # noqa: E402

MARGIN = 0.9          # rule, step 2: the left side of (6) at this fraction of its right side
LINK_LATENCY_S = 0.06   # rule 2: the command latency the design tolerates (tune_proposed's 3 law periods)
VARIANTS = ("mission", "slow", "paper", "loop", "loop_floor", "rule", "rule2")
SLOW = dict(c1=0.003, c2=0.003, c3=0.009, c4=0.009)   # the missions' earlier observer: 0.03 x the paper's gains


def rule(c1: float, c3: float, c4: float, loop_tau_s: float, margin: float = MARGIN) -> dict[str, float]:
    """The rule's c2 (step 2) and G_floor (step 3), with the damping ratio and the natural frequency at the
    floor they give."""
    if not (0 < margin < 1 and loop_tau_s > 0):
        raise ValueError(f"margin {margin!r} must be in (0, 1) and loop_tau_s {loop_tau_s!r} > 0")
    c2 = math.sqrt(margin * 4.0 * c3 * c4 / (9.0 * c1**2 + 8.0 * c3))
    check_observer_gains(c1, c2, c3, c4)
    g_floor = 1.0 / (loop_tau_s * math.sqrt(c4))
    return {"c2": c2, "G_floor": g_floor, "zeta": c2 / (2.0 * math.sqrt(c4)), "wn_at_floor_rad_s": math.sqrt(c4) * g_floor}


def variant(p: ProposedParams, name: str, velocity_loop: str = "px4_default") -> ProposedParams:
    """The mission's proposed-law parameters with the observer of variant `name` (rule 2 reads the
    identified step of the vehicles' `velocity_loop` profile)."""
    c1, c2, c3, c4 = PAPER_OBSERVER_GAINS
    paper = dict(c1=c1, c2=c2, c3=c3, c4=c4, alpha_g=0.1, G_init=0.1)
    T_loop = identified_loop_tau(velocity_loop)      # the single lag T + L of rule 1 and the "loop" variants
    if name == "mission":
        return p
    if name == "slow":
        return dataclasses.replace(p, observer="paper", **{**paper, **SLOW}, loop_delay_s=0.0)
    if name == "paper":
        return dataclasses.replace(p, observer="paper", **paper, loop_delay_s=0.0)
    if name == "loop":
        return dataclasses.replace(p, observer="loop", **paper, loop_tau_s=T_loop, loop_delay_s=0.0)
    if name == "loop_floor":
        return dataclasses.replace(p, observer="loop_floor", **paper, G_floor=2.0, loop_tau_s=T_loop,
                                   loop_delay_s=0.0)
    r = rule(c1, c3, c4, T_loop)
    if name == "rule":
        return dataclasses.replace(p, observer="loop_floor", **{**paper, "c2": r["c2"]}, G_floor=r["G_floor"],
                                   loop_tau_s=T_loop, loop_delay_s=0.0)
    if name == "rule2":
        steps = [identified_loop(velocity_loop, a) for a in ("east", "north", "up")]    # paper x, y, z
        return dataclasses.replace(p, observer="loop_floor", **{**paper, "c2": r["c2"]}, G_floor=r["G_floor"],
                                   loop_tau_s=[round(T, 3) for T, _ in steps],
                                   loop_delay_s=[round(L + LINK_LATENCY_S, 3) for _, L in steps])
    raise SystemExit(f"unknown variant {name!r}; expected one of {', '.join(VARIANTS)}")


def evaluate(mission, name: str, delay_ticks: int, wind: bool) -> tuple[dict, pd.DataFrame]:
    """One direct flight: its summary row and, with wind, the observer's tracking per follower."""
    q = variant(mission.proposed, name, mission.sim.velocity_loop)
    trace: dict = {}
    r = fly_direct(dataclasses.replace(mission, proposed=q), "proposed", delay_ticks=delay_ticks, wind=wind,
                   trace=trace)
    rec = trace["records"]
    err = (rec[["xt_x_m", "xt_y_m", "xt_z_m"]] ** 2).sum(axis=1) ** 0.5
    zone = in_zone(rec["pos_x_m"].to_numpy(), rec["pos_y_m"].to_numpy(), mission.fan_zone or None)
    row = {"variant": name, "fan": wind, "observer": q.observer, "c1": q.c1, "c2": q.c2, "c3": q.c3, "c4": q.c4,
           "G_floor": q.gain_floor, "loop_tau_s": q.loop_tau_s, "loop_delay_s": q.loop_delay_s, "beta": q.beta,
           "delay_ticks": delay_ticks,
           **r, "fan_zone_mean_error_m": float(err[zone].mean()) if zone.any() else math.nan}
    tracking = pd.DataFrame()
    if wind and q.observer != "off":
        response = wind_response(mission.sim.aircraft, mission.sim.velocity_loop).as_dict()
        d_wind = wind_disturbance(trace["truth"], response)
        tracking = observer_tracking(rec, d_wind).assign(variant=name)
    return row, tracking


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper_experiment.toml")
    ap.add_argument("--out", type=Path, default=ROOT / "analysis" / "examples" / "observer_design")
    ap.add_argument("--delay-ticks", type=int, default=3, help="command latency in law periods (3 = 60 ms at 50 Hz)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    args = ap.parse_args()
    mission = load_mission(args.mission)
    c1, _, c3, c4 = PAPER_OBSERVER_GAINS
    T_loop = identified_loop_tau(mission.sim.velocity_loop)
    r = rule(c1, c3, c4, T_loop)
    print(f"rule: c2 = {r['c2']:.4f} (zeta {r['zeta']:.3f}), G_floor = {r['G_floor']:.3f} "
          f"(wn {r['wn_at_floor_rad_s']:.3f} rad/s = 1 / T, T = T + L = {T_loop:g} s of the "
          f"{mission.sim.velocity_loop} loop)", flush=True)
    rows, tracks = [], []
    for name in [v.strip() for v in args.variants.split(",") if v.strip()]:
        for wind in (True, False):
            row, tr = evaluate(mission, name, args.delay_ticks, wind)
            rows.append(row)
            tracks.append(tr)
            extra = ""
            if not tr.empty:
                extra = "  corr_y " + " ".join(f"{c:+.2f}" for c in tr["corr_d_dh_y"]) + "  rms(d-dh)_y/rms(d)_y " + \
                    " ".join(f"{a:.3f}/{b:.3f}" for a, b in zip(tr["rms_d_minus_dh_y_m_s"], tr["rms_d_y_m_s"]))
            print(f"{name:10s} fan {'on ' if wind else 'off'}: mean |xt| {row['mean_consensus_error_m']:.3f} m  "
                  f"fan zone {row['fan_zone_mean_error_m']:.3f} m  max {row['max_consensus_error_m']:.2f} m  "
                  f"events {row['events']}{extra}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out / "observer_design.csv", index=False)
    pd.concat([t for t in tracks if not t.empty], ignore_index=True).to_csv(args.out / "observer_design_tracking.csv",
                                                                              index=False)
    print(f"written {args.out / 'observer_design.csv'} and observer_design_tracking.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
