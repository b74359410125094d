"""Monte Carlo robustness studies of the numerical comparison, on Dask.

study.py      study files (TOML -> frozen dataclasses; unknown keys, empty ranges, impossible graphs refused)
scenarios.py  per-scenario seeds, scenario generation, chunks of one follower count
execute.py    one chunk = one batched kernel call per algorithm; `rows_in_process` (no Dask)
dataset.py    the run folder: parquet parts written atomically, one per chunk; resume
runner.py     LocalCluster or a remote scheduler; progress bar
sitl.py       SITL studies (mode = "sitl"): one flight (fleet.sitl.fly_all) per scenario and task, own ports
cli.py        `etasmc-sitl sweep`
"""
