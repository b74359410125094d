"""Speed of the numerical study. Prints its figures and writes benchmarks/results/table1.json.

1. `etasmc-sitl table1` end to end (3 algorithms, 5 followers, 30001 samples, figures and parquet
   included), wall time of the whole command, median of --repeat runs (goal: <= 2 s).
2. Batched throughput of the compiled engine: B scenarios x 5 followers x 30001 samples of the proposed
   law, follower-steps per second (goal: >= 1e7 for B >= 256).
3. Cost against the number of followers (5 .. 1000) on a sparse random graph with a spanning tree:
   seconds per step and per (follower + edge), to show linear growth.

Run: .venv/bin/python benchmarks/table1.py [--repeat 5] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from etasmc_sitl.laws.graph import random_spanning_graph
from etasmc_sitl.numerics import kernels
from etasmc_sitl.numerics.scenario import GraphSpec, FollowersSpec, TimeSpec, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "missions" / "numerical_study.toml"


def end_to_end(repeat: int) -> list[float]:
    exe = Path(sys.executable).with_name("etasmc-sitl")
    times = []
    for _ in range(repeat + 1):  # the first run warms numba's cache and the OS file cache
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            subprocess.run([str(exe), "table1", "--out", d], check=True, stdout=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times[1:]


def single_arrays(scenario, algorithm="proposed"):
    H = scenario.graph.graph.coupling(scenario.params(algorithm).mu)
    indptr, indices, weights = kernels.csr_coupling(H)
    return (kernels.pack_params(scenario, algorithm)[None], indptr[None], indices[None], weights[None],
            scenario.initial_relative_state()[None], kernels.dist_params(scenario)[None])


def batched(batch: int, repeat: int) -> list[float]:
    sc = load_scenario(SCENARIO)
    P, ip, ix, w, x0, dist = single_arrays(sc)
    rng = np.random.default_rng(0)
    x0b = x0 + rng.normal(0, 0.5, size=(batch,) + x0.shape[1:])
    args = [np.repeat(a, batch, axis=0) for a in (P, ip, ix, w)] + [x0b, np.repeat(dist, batch, axis=0)]
    kernels.run_batch_stats("proposed", *args, n_samples=100, dt_s=sc.time.dt_s)  # load / compile
    rates = []
    T = sc.time.n_samples
    for _ in range(repeat):
        t0 = time.perf_counter()
        kernels.run_batch_stats("proposed", *args, n_samples=T, dt_s=sc.time.dt_s)
        rates.append(batch * sc.n_followers * T / (time.perf_counter() - t0))
    return rates


def versus_n(sizes: list[int], steps: int, repeat: int) -> list[dict]:
    base = load_scenario(SCENARIO)
    rows = []
    for n in sizes:
        rng = np.random.default_rng(n)
        g = random_spanning_graph(n, rng, extra_edges=n, leader_links=max(1, n // 20))
        sc = dataclasses.replace(
            base, time=TimeSpec(dt_s=0.001, duration_s=steps * 0.001),
            graph=GraphSpec(g.adjacency.tolist(), g.leader.tolist()),
            followers=FollowersSpec(np.zeros((n, 3)).tolist(), rng.normal(0, 1, (n, 3)).tolist()))
        args = single_arrays(sc)
        kernels.run_batch_stats("proposed", *args, n_samples=10, dt_s=0.001)
        per = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            kernels.run_batch_stats("proposed", *args, n_samples=steps + 1, dt_s=0.001)
            per.append((time.perf_counter() - t0) / (steps + 1))
        edges = int(np.count_nonzero(g.adjacency))
        s = statistics.median(per)
        rows.append({"followers": n, "edges": edges, "s_per_step": s, "ns_per_follower_plus_edge": 1e9 * s / (n + edges)})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()

    e2e = end_to_end(args.repeat)
    print(f"table1 end to end: median {statistics.median(e2e):.3f} s wall over {len(e2e)} runs "
          f"(all: {', '.join(f'{t:.2f}' for t in e2e)}); goal <= 2 s")
    rates = batched(args.batch, args.repeat)
    print(f"batched proposed law, {args.batch} scenarios x 5 followers x 30001 samples: median "
          f"{statistics.median(rates):.3g} follower-steps/s (goal >= 1e7)")
    scale = versus_n([5, 20, 50, 100, 200, 500, 1000], steps=2000, repeat=args.repeat)
    for r in scale:
        print(f"  N = {r['followers']:5d}, edges = {r['edges']:5d}: {1e6 * r['s_per_step']:8.2f} us/step, "
              f"{r['ns_per_follower_plus_edge']:6.1f} ns per (follower + edge)")
    result = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "table1_end_to_end_s": {"median": statistics.median(e2e), "runs": e2e},
        "batched_follower_steps_per_s": {"median": statistics.median(rates), "runs": rates, "batch": args.batch,
                                         "followers": 5, "samples": 30001},
        "cost_vs_followers": scale,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table1.json").write_text(json.dumps(result, indent=2))
    print(f"written {args.out / 'table1.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
