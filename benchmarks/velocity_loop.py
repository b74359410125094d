"""Identify each velocity-loop profile's closed loop from the JSBSim QAV250's step response.

    .venv/bin/python benchmarks/velocity_loop.py --out benchmarks/results   -> benchmarks/results/velocity_loop.json

For every profile of `etasmc_sitl.plant.VELOCITY_LOOPS` ("px4_default", "stiff") the plant is flown directly
(no MAVLink, no link delay, no law): hover at 1 m in OFFBOARD on a zero-velocity setpoint, then a velocity
setpoint step (default 0 -> 1 m/s) north, east and up, 6 s of vehicle time sampled at 100 Hz. Each response is
fitted with a first-order lag plus dead time K e^{-L s} / (T s + 1) (`etasmc_sitl.plant.identify`, importable:
`fit_first_order_dead_time`, `two_point_fit`, `step_figures`, `fly_step_response`) and its 90 % rise time,
10-90 % rise, overshoot and 2 % settling time are read off the samples. The flights are deterministic: one
run per case is the figure.

The JSON's "profiles" -> NAME -> "params" are the profile's parameter values, "axes" -> AXIS -> "fit" (T, L,
K, RMS residual as a fraction of the step, the model's 90 % rise), "two_point" (Smith's 28.3/63.2 % method,
K = 1: the cross-check) and "figures" (measured on the samples).

Flights (optional): `--fly N` flies a mission (default missions/paper_experiment.toml, both of its algorithms)
N times per profile in SITL (`etasmc-sitl fly MISSION --speed S`, the profiles interleaved so that they share
the machine's load), each from a copy of the mission as resolved with `[sim] velocity_loop` set; `--summarise
RUN...` reads run folders flown before (the profile is the one their mission.toml names, checked against the
vehicles' own ULog parameters when the logs are there). The JSON's "flights" holds one row per run and
algorithm (completed, reason, means over the followers of summary.csv's mean_consensus_error_m and
fan_zone_mean_error_m, events summed over the followers, the error over the last 2 s of the hover, the speed
factor asked for and the simulator's measured real-time factor, which a loaded machine holds below it) and their
medians over the completed flights per mission, profile and algorithm. A flight is called stable when it
completed and every follower ends within 0.3 m of its slot.

    .venv/bin/python benchmarks/velocity_loop.py --fly 3 --runs-dir runs/velocity_loop
    .venv/bin/python benchmarks/velocity_loop.py --summarise 5@runs/velocity_loop/px4_default_r1 ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jsbsim
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from etasmc_sitl.plant import DEFAULT_VELOCITY_LOOP, VELOCITY_LOOPS  # noqa: E402
from etasmc_sitl.plant.identify import AXES, fly_step_response, identify  # noqa: E402
from etasmc_sitl.plant.jsbsim_vehicle import DEFAULT_PHYSICS_RATE_HZ  # noqa: E402
from etasmc_sitl.plant.params import VELOCITY_LOOP_PARAMS  # noqa: E402

END_WINDOW_S = 2.0          # the end error: the last 2 s of the hover
STABLE_END_ERROR_M = 0.3    # tests/fleet/test_fly_sitl.py's "in its slot at the end"


def identify_profiles(profiles: list[str], axes: list[str], speed_m_s: float, duration_s: float,
                      aircraft: str = "qav250") -> dict:
    out = {}
    for name in profiles:
        per_axis = {}
        for axis in axes:
            r = fly_step_response(aircraft, velocity_loop=name, axis=axis, speed_m_s=speed_m_s, duration_s=duration_s)
            per_axis[axis] = identify(r).as_dict()
        out[name] = {"params": dict(VELOCITY_LOOPS[name]), "axes": per_axis}
    return out


def fly_repeats(mission_path: Path, profiles: list[str], repeats: int, runs_dir: Path,
                speed: float, realtime: bool = False) -> list[tuple[float, Path]]:
    """Fly the mission `repeats` times per profile (interleaved), each into runs_dir/PROFILE_rK; the run folders."""
    from etasmc_sitl.fleet.mission import load_mission

    base = load_mission(mission_path)
    runs_dir.mkdir(parents=True, exist_ok=True)
    folders = []
    for k in range(1, repeats + 1):
        for name in profiles:
            m = dataclasses.replace(base, sim=dataclasses.replace(base.sim, velocity_loop=name))
            copy = runs_dir / f"{base.name}-{name}.toml"
            copy.write_text(m.to_toml())
            out = runs_dir / f"{name}_r{k}"
            t0 = time.monotonic()
            with open(runs_dir / f"{name}_r{k}.log", "w") as log:
                rc = subprocess.run([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(copy), "--speed", repr(speed),
                                     "--out", str(out), *(["--realtime"] if realtime else [])], stdout=log,
                                    stderr=subprocess.STDOUT, cwd=ROOT).returncode
            print(f"flew {out.name}: exit {rc}, {time.monotonic() - t0:.0f} s wall", flush=True)
            folders.append((speed, out))
    return folders


def _ulog_profile(run: Path) -> str | None:
    """The profile the vehicles really flew, from their ULogs' parameters (None without logs)."""
    from pyulog import ULog

    for log in sorted((run / "logs").glob("*.ulg")):
        got = {n: round(float(v), 4) for n, v in ULog(str(log)).initial_parameters.items() if n in VELOCITY_LOOP_PARAMS}
        for name, values in VELOCITY_LOOPS.items():
            if got == {n: round(float(v), 4) for n, v in values.items()}:
                return name
        return "other"
    return None


def summarise_run(run: Path, speed: float | None = None) -> list[dict]:
    """One row per algorithm of a run folder (see the module docstring); `speed`: the speed factor it was
    flown at (a run folder does not record it; the simulator's measured real-time factor is kept beside it)."""
    import pandas as pd

    from etasmc_sitl.runlog.flight import read_mission, read_records

    mission = read_mission(run)
    profile = mission.get("sim", {}).get("velocity_loop", DEFAULT_VELOCITY_LOOP)
    flew = _ulog_profile(run)
    if flew is not None and flew != profile:
        raise SystemExit(f"{run}: mission.toml names {profile!r} but the vehicles' ULogs show {flew!r}")
    outcomes = {o["algorithm"]: o for o in json.loads((run / "outcome.json").read_text())}
    summary = pd.read_csv(run / "summary.csv")
    rec = read_records(run)
    rows = []
    for alg, o in outcomes.items():
        s = summary[summary.algorithm == alg]
        g = rec[rec.algorithm == alg]
        err = np.sqrt(g.xt_x_m ** 2 + g.xt_y_m ** 2 + g.xt_z_m ** 2)
        end = [float(err[(g.follower == f) & (g.t_s > g.t_s[g.follower == f].max() - END_WINDOW_S)].mean())
               for f in sorted(g.follower.unique())]
        end_max = max(end) if end else math.nan
        stop = run / f"sim-{alg}.json"
        rtf = json.loads(stop.read_text()) if stop.is_file() else {}
        rows.append({"run": str(run), "mission": mission.get("name", "?"), "profile": profile, "algorithm": alg,
                     "speed": speed, "real_time_factor": rtf.get("real_time_factor"), "lag_resets": rtf.get("lag_resets"), "completed": bool(o["completed"]),
                     "reason": o.get("reason", ""),
                     "mean_consensus_error_m": float(s.mean_consensus_error_m.mean()),
                     "fan_zone_mean_error_m": float(s.fan_zone_mean_error_m.mean()),
                     "events": int(s.events.sum()),
                     "end_error_max_m": end_max,
                     "stable": bool(o["completed"]) and end_max < STABLE_END_ERROR_M})
    return rows


def flight_medians(rows: list[dict]) -> dict:
    """Per "mission/profile" and algorithm: medians over the completed flights, how many flights there were,
    completed and stable, and why the others stopped (a divergence abort is the law's; a silent neighbour on
    a loaded machine is not)."""
    out: dict = {}
    for r in rows:
        speed = "?" if r["speed"] is None else f"{r['speed']:g}"
        out.setdefault(f"{r['mission']}/{r['profile']}/speed {speed}", {}).setdefault(r["algorithm"], []).append(r)
    med = {}
    for key, algs in sorted(out.items()):
        med[key] = {}
        for alg, rs in sorted(algs.items(), reverse=True):
            done = [r for r in rs if r["completed"]]
            med[key][alg] = {
                "runs": len(rs), "completed": len(done), "stable": sum(r["stable"] for r in rs),
                **{k: statistics.median(r[k] for r in done) if done else math.nan
                   for k in ("mean_consensus_error_m", "fan_zone_mean_error_m", "events", "end_error_max_m")},
                "real_time_factor": statistics.median(r["real_time_factor"] for r in rs
                                                      if r["real_time_factor"] is not None) if rs else math.nan,
                "not_completed": [r["reason"] for r in rs if not r["completed"]]}
    return med


def _flight_table(med: dict) -> str:
    head = (f"{'mission/profile/speed':46s} {'algorithm':9s} {'runs':>4s} {'done':>4s} {'stable':>6s} {'mean err m':>10s} "
            f"{'fan-zone m':>10s} {'events':>6s} {'end err m':>9s} {'RTF':>5s}")
    lines = [head, "-" * len(head)]
    for profile, algs in med.items():
        for alg, m in algs.items():
            lines.append(f"{profile:46s} {alg:9s} {m['runs']:4d} {m['completed']:4d} {m['stable']:6d} "
                         f"{m['mean_consensus_error_m']:10.3f} {m['fan_zone_mean_error_m']:10.3f} {m['events']:6.0f} "
                         f"{m['end_error_max_m']:9.3f} {m['real_time_factor']:5.2f}")
    return "\n".join(lines)


def _table(result: dict) -> str:
    head = (f"{'profile':12s} {'axis':6s} {'T s':>6s} {'L s':>6s} {'K':>6s} {'rms':>6s} | {'T2 s':>6s} {'L2 s':>6s} | "
            f"{'rise90 s':>8s} {'10-90 s':>7s} {'overshoot':>9s} {'settle2% s':>10s}")
    lines = [head, "-" * len(head)]
    for name, prof in result["profiles"].items():
        for axis, a in prof["axes"].items():
            f, tp, g = a["fit"], a["two_point"], a["figures"]
            lines.append(f"{name:12s} {axis:6s} {f['time_constant_s']:6.3f} {f['delay_s']:6.3f} {f['gain']:6.3f} "
                         f"{f['rms_residual']:6.3f} | {tp['time_constant_s']:6.3f} {tp['delay_s']:6.3f} | "
                         f"{g['rise_90_s']:8.3f} {g['rise_10_90_s']:7.3f} {100 * g['overshoot_frac']:8.1f}% "
                         f"{g['settling_2pct_s']:10.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results", help="directory for velocity_loop.json")
    ap.add_argument("--profiles", default=",".join(VELOCITY_LOOPS), help="comma-separated profile names")
    ap.add_argument("--axes", default=",".join(AXES), help=f"comma-separated axes among {', '.join(AXES)}")
    ap.add_argument("--speed", type=float, default=1.0, metavar="M_S", help="the step's size, m/s (default 1)")
    ap.add_argument("--duration", type=float, default=6.0, metavar="S", help="record after the step, s (default 6)")
    ap.add_argument("--fly", type=int, default=0, metavar="N", help="also fly --mission N times per profile in SITL")
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper_experiment.toml",
                    help="the mission --fly flies (default missions/paper_experiment.toml)")
    ap.add_argument("--speed-factor", type=float, default=5.0, metavar="S", help="simulator speed of --fly (default 5)")
    ap.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "velocity_loop", help="run folders of --fly")
    ap.add_argument("--realtime", action="store_true",
                    help="--fly in real time (fly --realtime; the README's table was flown so, before lockstep)")
    ap.add_argument("--summarise", nargs="*", default=[], metavar="[SPEED@]RUN",
                    help="run folders flown before, summarised with those of --fly; SPEED@ names the speed factor "
                         "a folder was flown at (run folders do not record it)")
    args = ap.parse_args(argv)
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    axes = [a.strip() for a in args.axes.split(",") if a.strip()]
    result = {
        "what": "closed velocity loop of the JSBSim QAV250 per velocity-loop profile: setpoint step "
                f"0 -> {args.speed:g} m/s from a zero-velocity OFFBOARD hover at 1 m, fitted with "
                "K exp(-L s) / (T s + 1) by least squares over the whole record (etasmc_sitl.plant.identify)",
        "step_m_s": args.speed,
        "duration_s": args.duration,
        "default_profile": DEFAULT_VELOCITY_LOOP,
        "profiles": identify_profiles(profiles, axes, args.speed, args.duration),
        "machine": {"python": platform.python_version(), "jsbsim": jsbsim.__version__,
                    "physics_rate_hz": DEFAULT_PHYSICS_RATE_HZ},
    }
    print(_table(result))
    print("T, L, K, rms: least-squares fit; T2, L2: two-point (28.3/63.2 %) cross-check")
    runs = [(float(a.partition("@")[0]), Path(a.partition("@")[2])) if "@" in a else (None, Path(a))
            for a in args.summarise]
    if args.fly:
        runs += fly_repeats(args.mission, profiles, args.fly, args.runs_dir, args.speed_factor, args.realtime)
    if runs:
        rows = [row for speed, run in runs for row in summarise_run(run, speed)]
        result["flights"] = {
            "what": "SITL flights (etasmc-sitl fly) per profile: per run and algorithm the means over the followers "
                    "of summary.csv's mean_consensus_error_m and fan_zone_mean_error_m, events summed over the "
                    f"followers, the largest follower error over the last {END_WINDOW_S:g} s; medians over the completed "
                    "flights; "
                    f"stable = completed and every follower within {STABLE_END_ERROR_M:g} m of its slot at the end",
            "mission": str(args.mission) if args.fly else None, "speed": args.speed_factor if args.fly else None,
            "runs": rows, "medians": flight_medians(rows)}
        print(_flight_table(result["flights"]["medians"]))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "velocity_loop.json"
    path.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
