"""Monte Carlo studies on Dask: many scenarios of the numerical comparison, or many SITL flights.

protocol.py   the `Study` protocol both study kinds implement; `Chunk`; per-scenario seeds
values.py     values of study files: one [vary] entry (Dimension, Choice), integers, the algorithms list
study.py      study files: TOML -> a study of the kind `mode` names (load_study)
numerical.py  the numerical kind: NumericalStudy (its keys and checks, its plan and its chunks' rows)
scenarios.py  numerical scenarios: what [vary] may change, scenario i drawn from its seed, chunks of one N
execute.py    a chunk where it runs (run_chunk, the task of every kind); the numerical chunk: batched kernels
sitl.py       the SITL kind: SitlStudy (base mission + [set], algorithms, grid, one flight per scenario)
flights.py    SITL scenarios: what [vary] may change, the grid, scenario i's mission drawn from its seed
fanjet.py     a base fan table scaled to another outlet speed and diameter (free-jet similarity)
ports.py      blocks of UDP ports, locked per machine, for side-by-side simulators
fly.py        one SITL task: a scenario's flights (fleet.sitl.fly_all) on its port block, retries, its rows
dataset.py    the run folder while it is written: parts atomically, resume, another study refused
runner.py     LocalCluster or a remote scheduler, or in-process; progress bar
cli.py        `etasmc-sitl sweep`

Import direction: cli -> runner -> dataset, execute -> protocol; study -> numerical, sitl; numerical ->
scenarios, execute; sitl -> fanjet, flights, fly -> ports; flights -> fanjet. The formats of the run folder (rows, manifest) belong to
`etasmc_sitl.runlog.sweep`, its report to `analysis.sweep_report`.
"""
