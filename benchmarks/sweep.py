"""Speed of the Monte Carlo sweeps. Prints its figures and writes benchmarks/results/sweep.json.

A 1,000-scenario study (default: the shipped missions/study_robustness.toml: 30 s scenarios of 4-8 followers,
3 algorithms), run end to end by `sweep.runner.run_sweep` into a fresh folder (planning, cluster start, all
chunks, parquet parts):
1. in-process (no Dask; numba's threads over each chunk's scenarios);
2. on a LocalCluster of 2 worker processes (one thread each), and of 1 worker: the scaling from 1 to 2.
Scenarios per second = scenarios / wall time, median of --repeat runs. The cluster's start and stop alone
are timed too (they are inside the end-to-end figures).

Run: .venv/bin/python benchmarks/sweep.py [--repeat 3] [--study FILE] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "missions" / "study_robustness.toml"


def one_run(study, raw, **kw) -> float:
    from etasmc_sitl.sweep.runner import run_sweep

    with tempfile.TemporaryDirectory() as d:
        outcome = run_sweep(study, raw, Path(d) / "run", progress=False, **kw)
    assert outcome.complete and outcome.scenarios_computed == study.scenarios
    return outcome.wall_s


def cluster_start_stop(workers: int) -> float:
    from etasmc_sitl.sweep.runner import check_workers_import, dask_client

    t0 = time.perf_counter()
    with dask_client(None, workers) as client:
        check_workers_import(client)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--study", type=Path, default=STUDY)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()

    from etasmc_sitl.sweep.study import load_study

    study, raw = load_study(args.study)
    # warm numba's on-disk cache and the OS file cache (workers load the compiled kernels from it)
    from etasmc_sitl.sweep.execute import run_chunk
    run_chunk(study, study.plan()[0])

    configs = {"in_process": {"in_process": True}, "local_cluster_2_workers": {"workers": 2},
               "local_cluster_1_worker": {"workers": 1}}
    results = {}
    load_before = os.getloadavg()
    for name, kw in configs.items():
        walls = [one_run(study, raw, **kw) for _ in range(args.repeat)]
        rates = [study.scenarios / w for w in walls]
        results[name] = {"wall_s": walls, "scenarios_per_s": rates, "median_scenarios_per_s": statistics.median(rates),
                         "median_wall_s": statistics.median(walls)}
        print(f"{name:26s}: median {statistics.median(rates):6.2f} scenarios/s "
              f"({statistics.median(walls):.1f} s for {study.scenarios}; runs: "
              f"{', '.join(f'{r:.2f}' for r in rates)})", flush=True)
    starts = {n: statistics.median([cluster_start_stop(n) for _ in range(args.repeat)]) for n in (1, 2)}
    for n, s in starts.items():
        print(f"LocalCluster({n}) start + import check + stop alone: median {s:.2f} s")
    r2 = results["local_cluster_2_workers"]["median_scenarios_per_s"]
    r1 = results["local_cluster_1_worker"]["median_scenarios_per_s"]
    rin = results["in_process"]["median_scenarios_per_s"]
    print(f"scaling 1 -> 2 workers: x{r2 / r1:.2f}; LocalCluster(2) / in-process: x{r2 / rin:.2f}")

    sc = study.scenario
    out = {
        "benchmark": "sweep",
        "when": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_average_1_5_15_min_before": load_before, "load_average_after": os.getloadavg(),
                    "note": "a shared machine: other work runs beside the benchmark; see the load averages"},
        "study": {"file": str(args.study.relative_to(ROOT)) if args.study.is_relative_to(ROOT) else str(args.study),
                  "scenarios": study.scenarios, "algorithms": study.algorithms, "chunk_size": study.chunk_size,
                  "samples_per_scenario": sc.time.n_samples, "duration_s": sc.time.duration_s},
        "method": f"run_sweep end to end into a fresh folder (cluster start included), median of {args.repeat} runs",
        "results": results,
        "cluster_start_stop_s": {str(n): s for n, s in starts.items()},
        "scaling_1_to_2_workers": r2 / r1,
        "local_cluster_2_over_in_process": r2 / rin,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(out, indent=2))
    print(f"written {args.out / 'sweep.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
