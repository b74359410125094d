"""The flight path under faults: the impairment matrix and the signal cases. Prints its figures and writes
benchmarks/results/faults.json.

1. Impairment matrix: `missions/paper_experiment.toml` (JSBSim QAV250s, fan on) flown by `fly_all` with the
   simulator's link impairment (each way: loss, one-way latency, jitter) in four cells -- clean; 20 % loss
   + 50 ms; 5 % + 100 ms; 200 ms + 20 ms jitter -- x both algorithms x N seeds (the simulator's seed draws
   the losses and delays). At speed 1: the latency is the network's (wall time), as on the paper's Wi-Fi.
   Per cell and algorithm: flights that got through take-off, offboard, the law phase and landing (every
   vehicle landed and disarmed), where the others ended, and the consensus error (median over seeds of
   the mean over followers), events per follower. The matrix flies with the divergence watchdog relaxed
   (RELAXED) so that every law phase runs to its end; how many flights the mission's default watchdog
   would have stopped (saturated at the speed limit 5 s, or 2 m off for 3 s) is computed from the records.
2. Signal cases: `etasmc-sitl fly` as a subprocess, SIGINT / SIGTERM / SIGHUP sent once the law phase has
   written records; the exit code, the wall time from the signal to every vehicle landed and disarmed
   (outcome.json's time_to_land_s) and to the process's exit, and whether the simulator's stop record shows
   every vehicle landed and disarmed.

Run: .venv/bin/python benchmarks/faults.py [--seeds 5] [--speed 1] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import tomli_w

from etasmc_sitl.fleet.mission import SafetySpec, load_mission
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "paper_experiment.toml"
CELLS = {"clean": (0.0, 0.0, 0.0), "loss20_lat50": (0.20, 50.0, 0.0), "loss5_lat100": (0.05, 100.0, 0.0),
         "lat200_jit20": (0.0, 200.0, 20.0)}
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# the matrix flies with the divergence watchdog out of the way, so that every flight goes through the whole
# law phase and the law's accuracy at that latency is measured; whether the mission's own watchdog
# (SafetySpec defaults) would have ended the flight is computed from the records afterwards
RELAXED = {"max_saturation_s": 600.0, "max_error_m": 50.0, "divergence_time_s": 60.0}


def longest_run_s(t, flag) -> float:
    """The longest stretch of consecutive samples with `flag` true, in seconds of `t`."""
    best, start = 0.0, None
    for ti, f in zip(t, flag):
        if f and start is None:
            start = ti
        elif not f and start is not None:
            best, start = max(best, ti - start), None
    if start is not None:
        best = max(best, t[-1] - start)
    return float(best)


def watchdog_verdict(records, safety) -> str | None:
    """What the mission's divergence watchdog would have said of this flight (None: nothing)."""
    import numpy as np

    for f, g in records.groupby("follower"):
        t = g["t_s"].to_numpy()
        err = np.sqrt(g["xt_x_m"] ** 2 + g["xt_y_m"] ** 2 + g["xt_z_m"] ** 2).to_numpy()
        sat = longest_run_s(t, g["saturated"].to_numpy(bool))
        over = longest_run_s(t, err > safety.max_error_m)
        if sat >= safety.max_saturation_s:
            return f"follower {f}: saturated for {sat:.1f} s"
        if over >= safety.divergence_time_s:
            return f"follower {f}: over {safety.max_error_m:g} m for {over:.1f} s"
    return None


def mission_file(d: Path, loss: float, latency_ms: float, jitter_ms: float, seed: int, safety=None,
                 **sequence) -> Path:
    data = tomllib.loads(MISSION.read_text())
    data["sim"]["wind"] = str((MISSION.parent / data["sim"]["wind"]).resolve())
    data["sim"].update(loss=loss, latency_ms=latency_ms, jitter_ms=jitter_ms, seed=seed)
    data["sequence"].update(sequence)
    data.setdefault("safety", {}).update(safety or {})
    p = d / f"m-{seed}.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def matrix(seeds: int, speed: float) -> dict:
    out = {}
    for cell, (loss, lat, jit) in CELLS.items():
        per_alg: dict[str, dict] = {a: {"flights": 0, "completed": 0, "ended": [], "error_m": [], "events": [],
                                        "watchdog_would_stop": []} for a in ("proposed", "alg37")}
        defaults = SafetySpec()
        for seed in range(1, seeds + 1):
            with tempfile.TemporaryDirectory() as d:
                mission = load_mission(mission_file(Path(d), loss, lat, jit, seed, RELAXED))
                for alg in ("proposed", "alg37"):       # each on its own simulator; one failure does not stop the other
                    t0 = time.perf_counter()
                    r = fly_all(mission, [alg], Path(d) / f"run-{alg}", speed=speed, progress=False)
                    (o,) = r.outcomes
                    a = per_alg[alg]
                    a["flights"] += 1
                    ok = o.completed and all(o.landed.values())
                    a["completed"] += ok
                    if not ok:
                        a["ended"].append({"seed": seed, "phase": o.phase, "reason": o.reason[:300]})
                    if r.summary is not None and len(r.summary):
                        a["error_m"].append(float(r.summary["mean_consensus_error_m"].mean()))
                        a["events"].append(float(r.summary["events"].mean()))
                        trip = watchdog_verdict(read_records(Path(d) / f"run-{alg}"), defaults)
                        if trip:
                            a["watchdog_would_stop"].append({"seed": seed, "why": trip})
                    print(f"{cell:>13} seed {seed} {alg:>8}: {'ok' if ok else 'FAILED in ' + o.phase:>18}  "
                          f"error {a['error_m'][-1] if a['error_m'] else float('nan'):.3f} m  "
                          f"({time.perf_counter() - t0:.0f} s)", flush=True)
        for alg, a in per_alg.items():
            a["completion_rate"] = a["completed"] / a["flights"]
            a["median_mean_error_m"] = statistics.median(a["error_m"]) if a["error_m"] else None
            a["median_events_per_follower"] = statistics.median(a["events"]) if a["events"] else None
        out[cell] = {"loss": loss, "latency_ms": lat, "jitter_ms": jit, **per_alg}
    return out


def signal_case(sig: signal.Signals, alg: str, speed: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        mission = mission_file(Path(d), 0.0, 0.0, 0.0, 0, form_up_s=600.0)
        out = Path(d) / "run"
        proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(mission), "--algorithm", alg,
                                 "--speed", repr(speed), "--out", str(out), "--no-progress"], cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while not (out / "records.parquet").exists() or not list((out / "records.parquet").glob("part-*")):
            if time.monotonic() > deadline or proc.poll() is not None:
                proc.kill()
                return {"signal": sig.name, "algorithm": alg, "error": "the law phase never started"}
            time.sleep(0.1)
        t_sig = time.monotonic()
        proc.send_signal(sig)
        code = proc.wait(timeout=180)
        t_exit = time.monotonic() - t_sig
        (o,) = json.loads((out / "outcome.json").read_text())
        stop = json.loads((out / f"sim-{alg}.json").read_text())
        return {"signal": sig.name, "algorithm": alg, "exit_code": code, "expected_exit_code": 128 + int(sig),
                "time_to_land_s": o["time_to_land_s"], "time_to_exit_s": round(t_exit, 2),
                "landed_before_sim_stop": all(v["landed"] and not v["armed"] for v in stop["per_vehicle"]),
                "phase": o["phase"], "interrupted": o["interrupted"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--skip-matrix", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    signals = [signal_case(s, alg, args.speed) for s in SIGNALS for alg in ("proposed", "alg37")]
    for s in signals:
        print(s, flush=True)
    cells = {} if args.skip_matrix else matrix(args.seeds, args.speed)
    result = {"benchmark": "faults", "mission": str(MISSION.relative_to(ROOT)), "speed": args.speed,
              "seeds": args.seeds, "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "date": time.strftime("%Y-%m-%d"), "wall_s": round(time.perf_counter() - t0, 1),
              "matrix": cells, "signals": signals}
    print("\ncell           algorithm  completed  median error m  events/follower  default watchdog would stop")
    for cell, c in cells.items():
        for alg in ("proposed", "alg37"):
            a = c[alg]
            err = a["median_mean_error_m"]
            print(f"{cell:>13}  {alg:>9}  {a['completed']}/{a['flights']:<7}  "
                  f"{err if err is None else round(err, 4)!s:>14}  {a['median_events_per_follower']!s:>15}  "
                  f"{len(a['watchdog_would_stop'])}/{a['flights']}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out / 'faults.json'}")
    ok_signals = all(s.get("exit_code") == s.get("expected_exit_code") and s.get("landed_before_sim_stop")
                     for s in signals)
    ok_cells = all(c[a]["completion_rate"] == 1.0 for c in cells.values() for a in ("proposed", "alg37"))
    return 0 if ok_signals and ok_cells else 1


if __name__ == "__main__":
    raise SystemExit(main())
