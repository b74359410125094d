"""Design step for the flight experiment: choose the proposed law's free parameters on the WINDLESS
mission, the way Algorithm 37 is designed from the windless disturbance bound.

The paper's experiment gains were tuned on its vehicles; ours is the JSBSim QAV250 with a PX4-style
velocity loop (90 % rise in 0.66 s). The paper leaves beta (tanh slope) open and its observer gains,
flown on our vehicle's lag, make the observer read the lag as a disturbance and go unstable. This
script flies the windless mission on the plant directly (JSBSim vehicles, the fleet's law code, the
mission's sequence; no MAVLink: a design loop, not the experiment) with each command reaching its
vehicle 3 law periods (60 ms) late, over a grid of beta and a common scale s of the paper's observer
gains c1..c4 = (0.1, 0.1, 0.3, 0.3) (condition (6) holds for every s <= 1 when it holds at s = 1), and
reports the mean consensus error of the proposed law alone. Nothing of Alg 37 enters the choice.

The vehicles fly the mission's velocity-loop profile ([sim] velocity_loop). `--observers` adds the flight
observer variant `loop` (the model (4) driven by a first-order model of the closed velocity loop, time
constant `--loop-tau`, by default T + L of the profile's identified step response in
benchmarks/results/velocity_loop.json) at the same scales of the paper's gains.

The rule, fixed before any result: among the designs within 10 % of the least windless mean error, the
smallest beta (the most stability margin: the switching term's loop gain is rho * beta), then the `loop`
observer before the paper's (it keeps the paper's structure without reading the loop's lag as a
disturbance), then the largest observer scale (the most of the paper's gains).

Run: .venv/bin/python missions/tune_proposed.py [--mission missions/paper_experiment_nowind.toml]
         [--out runs/tune] [--betas 0.5,1,2,3,5,10] [--scales 1,0.3,0.1,0.03] [--delay-ticks 3]
         [--observers paper,loop] [--loop-tau S]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from etasmc_sitl.fleet.law import FollowerLaw  # noqa: E402
from etasmc_sitl.laws import registry  # noqa: E402
from etasmc_sitl.fleet.leader import VirtualLeader  # noqa: E402
from etasmc_sitl.fleet.mission import Mission, load_mission  # noqa: E402
from etasmc_sitl.frames import ned_to_paper, paper_to_ned  # noqa: E402
from etasmc_sitl.plant import make_vehicle  # noqa: E402
from etasmc_sitl.plant.interface import Guidance, Setpoint  # noqa: E402
from etasmc_sitl.plant.wind import load_wind  # noqa: E402

PAPER_OBSERVER_GAINS = (0.1, 0.1, 0.3, 0.3)   # c1..c4 of the paper's flight experiment


def fly_direct(mission: Mission, algorithm: str, *, settle_s: float = 8.0, delay_ticks: int = 0,
               wind: bool = False, trace: dict | None = None) -> dict:
    """The mission's law phase on JSBSim vehicles driven directly at the law's rate (no MAVLink); each
    command reaches its vehicle `delay_ticks` law periods after the sample it was computed from (the
    link's latency the design must tolerate). `wind`: through the mission's wind table (default calm).
    `trace`: a dict that receives "records" (per tick and follower: the record columns the observer's
    diagnostics read) and "truth" (per tick and vehicle: the simulator's truth columns) as DataFrames."""
    dt = 1.0 / mission.law.rate_hz
    spawn = mission.sim.spawn or [[2.0 * i, 0.0] for i in range(mission.n_followers)]
    field = load_wind(mission.resolve(mission.sim.wind)) if wind and mission.sim.wind else None
    vehicles = [make_vehicle(mission.sim.aircraft, spawn_ned_m=tuple(map(float, paper_to_ned([x, y, 0.0]))),
                             velocity_loop=mission.sim.velocity_loop, wind=field)
                for x, y in spawn]
    rec_rows: list[list] = []
    truth_rows: list[list] = []
    try:
        for v in vehicles:
            v.arm()
            v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=mission.sequence.takeoff_alt_m)
        for v in vehicles:
            v.advance(settle_s)
        for v in vehicles:
            v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0))
            v.set_guidance(Guidance.OFFBOARD)
        laws = [FollowerLaw(registry.law(algorithm), mission.params(algorithm), mission.graph.graph, i)
                for i in range(mission.n_followers)]
        leader = VirtualLeader(mission.sequence)
        delta = np.asarray(mission.formation.delta, float)
        errors, events, t = [], 0, 0.0
        pending: list[tuple[int, int, np.ndarray]] = []
        k = 0
        while t <= leader.duration_s:
            x0, u0 = leader.state(t)
            pos = np.stack([ned_to_paper(np.asarray(v.state().pos_ned_m)) for v in vehicles])
            xt = pos - x0 + delta
            if trace is not None:
                for i, v in enumerate(vehicles):
                    st = v.state()
                    truth_rows.append([i + 1, st.time_s, *st.vel_ned_m_s, *st.wind_ned_m_s, *st.wind_force_ned_n])
            for i, law in enumerate(laws):
                tick = law.tick(xt, dt, u0, mission.safety.max_speed_m_s)
                if trace is not None:
                    rec_rows.append([algorithm, i + 1, i + 1, t, vehicles[i].time_s, *xt[i], *pos[i, :2],
                                     *tick.dh, bool(tick.event), *tick.cmd, *u0])
                if tick.event:
                    events += 1
                    pending.append((k + delay_ticks, i, tick.cmd))
            for due, i, cmd in [p for p in pending if p[0] <= k]:
                vehicles[i].set_setpoint(Setpoint(vel_ned_m_s=tuple(map(float, paper_to_ned(cmd))), yaw_rad=0.0))
            pending = [p for p in pending if p[0] > k]
            k += 1
            errors.append(np.linalg.norm(xt, axis=1))
            for v in vehicles:
                v.advance(dt)
            t += dt
        e = np.asarray(errors)
        if trace is not None:
            trace["records"] = pd.DataFrame(rec_rows, columns=[
                "algorithm", "follower", "sysid", "t_s", "vehicle_time_s", "xt_x_m", "xt_y_m", "xt_z_m",
                "pos_x_m", "pos_y_m", "dh_x_m_s", "dh_y_m_s", "dh_z_m_s", "event", "cmd_x_m_s", "cmd_y_m_s",
                "cmd_z_m_s", "leader_vel_x_m_s", "leader_vel_y_m_s", "leader_vel_z_m_s"])
            trace["truth"] = pd.DataFrame(truth_rows, columns=[
                "sysid", "vehicle_time_s", "vel_north_m_s", "vel_east_m_s", "vel_down_m_s", "wind_north_m_s",
                "wind_east_m_s", "wind_down_m_s", "wind_force_north_n", "wind_force_east_n", "wind_force_down_n"])
        return {"mean_consensus_error_m": float(e.mean()), "max_consensus_error_m": float(e.max()),
                "worst_follower_mean_error_m": float(e.mean(axis=0).max()), "events": events}
    finally:
        for v in vehicles:
            close = getattr(v, "close", None)
            if close:
                close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper_experiment_nowind.toml")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "tune")
    ap.add_argument("--betas", default="0.5,1,2,3,5,10")
    ap.add_argument("--scales", default="1,0.3,0.1,0.03")
    ap.add_argument("--delay-ticks", type=int, default=3,
                    help="command latency in law periods the design must tolerate (default 3 = 60 ms at 50 Hz)")
    ap.add_argument("--observers", default="paper",
                    help="comma-separated observer variants to try: paper, loop (default: paper)")
    ap.add_argument("--loop-tau", type=float, default=None,
                    help="the loop observer's time constant, s (default: T + L of the mission's velocity-loop "
                         "profile in benchmarks/results/velocity_loop.json)")
    args = ap.parse_args()
    base = load_mission(args.mission)
    p = base.proposed
    observers = [o.strip() for o in args.observers.split(",") if o.strip()]
    tau_loop = args.loop_tau if args.loop_tau is not None else identified_loop_tau(base.sim.velocity_loop)
    rows = []
    for observer, beta, s in itertools.product(observers, [float(b) for b in args.betas.split(",")],
                                               [float(x) for x in args.scales.split(",")]):
        c1, c2, c3, c4 = (s * c for c in PAPER_OBSERVER_GAINS)
        q = dataclasses.replace(p, beta=beta, c1=c1, c2=c2, c3=c3, c4=c4, observer=observer,
                                loop_tau_s=tau_loop if observer == "loop" else p.loop_tau_s)
        r = fly_direct(dataclasses.replace(base, proposed=q), "proposed", delay_ticks=args.delay_ticks)
        rows.append({"velocity_loop": base.sim.velocity_loop, "observer": observer, "beta": beta,
                     "observer_scale": s, "c1": q.c1, "c2": q.c2, "c3": q.c3, "c4": q.c4,
                     "loop_tau_s": q.loop_tau_s, "delay_ticks": args.delay_ticks, **r})
        print(f"{observer:5s} beta {beta:5g}  observer scale {s:4g}:  mean |xt| {r['mean_consensus_error_m']:.3f} m  "
              f"max {r['max_consensus_error_m']:.2f} m  events {r['events']}", flush=True)
    df = pd.DataFrame(rows).sort_values("mean_consensus_error_m")
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "tune_proposed.csv", index=False)
    # the rule: among the designs within 10 % of the least windless error, the one with the most
    # stability margin (the smallest tanh slope beta: the switching term's loop gain is rho * beta), then
    # the one keeping the most of the paper's observer (the law's answer to the unknown wind; a design
    # that switched it off to win in calm air would throw that away)
    ok = df[df["mean_consensus_error_m"] <= 1.10 * df["mean_consensus_error_m"].min()]
    ok = ok.assign(_paper_observer=(ok["observer"] != "loop"))
    best = ok.sort_values(["beta", "_paper_observer", "observer_scale"], ascending=[True, True, False]).iloc[0]
    print(f"\nchosen on the windless mission ({base.sim.velocity_loop} loop): observer = {best.observer}, "
          f"beta = {best.beta:g}, observer scale = {best.observer_scale:g} (c1..c4 = {best.c1:.3g}, {best.c2:.3g}, "
          f"{best.c3:.3g}, {best.c4:.3g}; loop_tau_s = {best.loop_tau_s:g}); written {args.out / 'tune_proposed.csv'}")
    return 0


def identified_loop(profile: str, axis: str = "north") -> tuple[float, float]:
    """(T, L) in s of the profile's velocity step along `axis` ("north", "east", "up"), K e^{-Ls} / (T s + 1),
    from benchmarks/results/velocity_loop.json."""
    path = ROOT / "benchmarks" / "results" / "velocity_loop.json"
    if not path.is_file():
        raise SystemExit(f"{path} is missing: run benchmarks/velocity_loop.py, or give --loop-tau")
    fit = json.loads(path.read_text())["profiles"][profile]["axes"][axis]["fit"]
    return float(fit["time_constant_s"]), float(fit["delay_s"])


def identified_loop_tau(profile: str) -> float:
    """T + L (s) of the profile's horizontal velocity step (the first-order model with the delay folded
    into the lag)."""
    T, L = identified_loop(profile)
    return round(T + L, 3)


if __name__ == "__main__":
    raise SystemExit(main())
