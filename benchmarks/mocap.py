"""The paper's mocap setup measured. Prints its figures and writes benchmarks/results/mocap.json.

1. Positions end to end, mocap exposure to the law's tick, in two measured parts:
   a. exposure -> arrival at the ground station: the simulator (`etasmc-sitl sim`, 3 vehicles, speed 1,
      the mission's mocap rate and latency) multicasts NatNet frames; a listener in a child process joins
      the group as the ground station's client does and takes, per frame, its arrival (time.monotonic())
      minus its mid-exposure stamp (the simulator's time.monotonic(), one clock on one machine). The
      `motioncapture` library reads the same frames but does not expose the stamps, hence this listener
      (the simulator's own NatNet decoder, etasmc_sitl.sim.natnet).
   b. arrival -> the tick's setpoint handed to MAVSDK: every tick's `ground_latency_wall_s` in the flight
      records of the mocap mission (the position's arrival to the end of the tick).
   The end to end figure is the sum of independent draws from the two (they are measured apart): median
   and p95.
2. Flight results: `missions/paper_experiment_mocap.toml` against `missions/paper_experiment.toml`, both
   algorithms, --repeat flights each (the simulator's seed varied), at --speed: per algorithm and mission
   the mean consensus error and the events per follower (medians over the flights), and how many completed.
   At speed 1 by default: the simulator's link latency (the mocap mission's Wi-Fi, 10 +- 5 ms) is wall time,
   so at speed S it is S times longer in vehicle time (at speed 5 the proposed law oscillates on it).

Run: .venv/bin/python benchmarks/mocap.py [--repeat 3] [--speed 1] [--listen-s 20] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.ports import free_pair as free_udp_pair
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT / "missions" / "paper_experiment_mocap.toml"
GPS = ROOT / "missions" / "paper_experiment.toml"

LISTENER = r"""
import json, socket, struct, sys, time
from etasmc_sitl.sim import natnet
group, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("", port))
s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton("127.0.0.1"))
s.settimeout(5.0)
out, end = [], time.monotonic() + seconds
while time.monotonic() < end:
    data = s.recv(65535)
    now = time.monotonic()
    f = natnet.decode_frame_of_data(data)
    out.append([f.frame_number, f.stamps.timestamp_s, now - f.stamps.mid_exposure_ticks / 1e6])
print(json.dumps(out))
"""


def pct(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if len(values) else float("nan")


def exposure_to_arrival(seconds: float, rate_hz: float, latency_ms: float, tmp: Path) -> dict:
    port = free_udp_pair()
    args = ["--aircraft", "kinematic", "--speed", "1", "--mocap-port", str(port), "--mocap-rate-hz", repr(rate_hz),
            "--mocap-latency-ms", repr(latency_ms), "--exit-with-parent"]
    with running_sim(args, 3, tmp / "sim.log") as sim:
        group = sim.ready["mocap"]["group"]
        data_port = sim.ready["mocap"]["data_port"]
        done = subprocess.run([sys.executable, "-c", LISTENER, group, str(data_port), repr(seconds)],
                              capture_output=True, text=True, check=True, timeout=seconds + 60)
    frames = json.loads(done.stdout)
    lat_ms = [1e3 * f[2] for f in frames]
    numbers = [f[0] for f in frames]
    stamps = [f[1] for f in frames]
    missing = (numbers[-1] - numbers[0] + 1) - len(numbers) if numbers else 0
    return {"frames": len(frames), "missing_frames": int(missing),
            "rate_hz_measured": (len(frames) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 1 else float("nan"),
            "configured_latency_ms": latency_ms, "median_ms": pct(lat_ms, 50), "p95_ms": pct(lat_ms, 95),
            "max_ms": max(lat_ms) if lat_ms else float("nan"), "samples_ms": lat_ms}


def fly(path: Path, seed: int, speed: float, tmp: Path) -> tuple[pd.DataFrame, pd.DataFrame, bool]:
    mission = load_mission(path)
    mission = dataclasses.replace(mission, sim=dataclasses.replace(mission.sim, seed=seed))
    out = tmp / f"{path.stem}-{seed}"
    # real time (--realtime): the latencies measured are the wall clock's, which lockstep takes out of the flight
    result = fly_all(mission, list(mission.algorithms), out, speed=speed, progress=False, lockstep=False)
    ok = len(result.outcomes) == len(mission.algorithms) and all(o.completed for o in result.outcomes)
    return result.summary, read_records(out), ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--speed", type=float, default=1.0)   # the Wi-Fi latency is wall time: speed 1 keeps it
    ap.add_argument("--listen-s", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    mocap_mission = load_mission(MOCAP)
    rng = np.random.default_rng(0)

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        part_a = exposure_to_arrival(args.listen_s, mocap_mission.sim.mocap.rate_hz,
                                     mocap_mission.sim.mocap.latency_ms, tmp)
        print(f"mocap exposure -> ground arrival: median {part_a['median_ms']:.2f} ms, p95 {part_a['p95_ms']:.2f} ms "
              f"(configured {part_a['configured_latency_ms']:g} ms; {part_a['frames']} frames at "
              f"{part_a['rate_hz_measured']:.1f} Hz, {part_a['missing_frames']} missing)")

        flights, tick_ms = [], []
        for path in (MOCAP, GPS):
            for k in range(args.repeat):
                summary, records, ok = fly(path, 1000 + k, args.speed, tmp)
                if path == MOCAP and not records.empty:
                    tick_ms += list(1e3 * records["ground_latency_wall_s"].dropna())
                for alg, g in summary.groupby("algorithm"):
                    flights.append({"mission": path.stem, "seed": 1000 + k, "algorithm": alg, "completed": ok,
                                    "mean_consensus_error_m": float(g["mean_consensus_error_m"].mean()),
                                    "fan_zone_mean_error_m": float(g["fan_zone_mean_error_m"].mean()),
                                    "events_per_follower": float(g["events"].mean())})
                print(f"{path.stem} seed {1000 + k}: " + ", ".join(
                    f"{r['algorithm']} {r['mean_consensus_error_m']:.3f} m / {r['events_per_follower']:.0f} events"
                    for r in flights[-summary['algorithm'].nunique():]) + ("" if ok else "  (NOT all completed)"))

    part_b = {"ticks": len(tick_ms), "median_ms": pct(tick_ms, 50), "p95_ms": pct(tick_ms, 95)}
    a = rng.choice(np.asarray(part_a["samples_ms"]), 200_000)
    b = rng.choice(np.asarray(tick_ms), 200_000) if tick_ms else np.full(1, np.nan)
    total = a + b
    end_to_end = {"median_ms": pct(total, 50), "p95_ms": pct(total, 95)}
    print(f"ground arrival -> setpoint handed to MAVSDK: median {part_b['median_ms']:.2f} ms, p95 {part_b['p95_ms']:.2f} ms "
          f"({part_b['ticks']} ticks, speed {args.speed:g})")
    print(f"positions end to end (exposure -> tick done): median {end_to_end['median_ms']:.2f} ms, "
          f"p95 {end_to_end['p95_ms']:.2f} ms")

    table = (pd.DataFrame(flights).groupby(["mission", "algorithm"])
             .agg(flights=("seed", "count"), completed=("completed", "sum"),
                  mean_consensus_error_m=("mean_consensus_error_m", "median"),
                  fan_zone_mean_error_m=("fan_zone_mean_error_m", "median"),
                  events_per_follower=("events_per_follower", "median")).reset_index())
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))

    part_a.pop("samples_ms")
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "speed": args.speed, "repeat": args.repeat,
              "exposure_to_arrival": part_a, "arrival_to_setpoint": part_b, "end_to_end": end_to_end,
              "flights": flights, "table": table.to_dict(orient="records")}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mocap.json").write_text(json.dumps(result, indent=2))
    print(f"written: {args.out / 'mocap.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
