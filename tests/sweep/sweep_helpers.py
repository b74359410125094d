"""Tiny studies for the sweep tests (2-3 s scenarios of the paper's numerical study; two short SITL flights),
the in-process reference rows, and a stand-in for fleet.sitl.fly_all."""

import math
from pathlib import Path

import pandas as pd

from etasmc_sitl.runlog.sweep import sort_rows

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "missions" / "numerical_study.toml"
MISSIONS = ROOT / "missions"
FAN = ROOT / "aircraft" / "wind" / "fan.toml"

TINY = f"""
name = "tiny"
base = "{BASE}"
algorithms = ["proposed", "alg37"]
scenarios = 12
seed = 7
chunk_size = 3
duration_s = 2.0

[vary]
n_followers = [3, 5]
tau = {{min = 0.2, max = 0.5}}
alg37_D_factor = [0.5, 1.0, 2.0]

[vary.graph]
leader_links = [1, 2]
extra_edges = {{min = 0, max = 3}}

[vary.initial_state]
distance_m = {{min = 0.3, max = 1.5}}
"""

# two short windless flights of both algorithms, in lockstep at speed max (the sweep's flights fly through
# fly_all, whose SITL default is lockstep): what they record does not depend on the machine's load
def _short_nowind(name: str, top: str, vary: str) -> str:
    """A SITL study of the short windless mission (2 s form-up, 1 s hover) at speed max, with `top` keys after
    the common ones and a [vary] table."""
    return f"""
mode = "sitl"
name = "{name}"
mission = "{MISSIONS / 'paper_experiment_nowind.toml'}"
algorithms = ["proposed", "alg37"]
design = "grid"
seed = 3
speed = "max"
{top}
[set.sequence]
form_up_s = 2.0
hover_s = 1.0

# two flights side by side on 2 cores: at speed 5 the mission's 1 s neighbour timeout is 0.2 s of wall time, and
# under that load a follower sometimes finds its neighbour stale at its first tick and holds (then it records
# nothing and its rows say completed = False); this test is about the sweep, so give the link more slack
[set.safety]
neighbour_timeout_s = 3.0

[vary]
{vary}spawn_distance_m = {{min = 0.4, max = 0.8}}
"""


TWO = _short_nowind("two", "", "alg37_D = [0.3, 0.6]\n")

# the fan scaled per scenario (sweep.fanjet): calm air and a 3 m/s jet from a 1 m outlet, each algorithm flown on
# its own; the same short windless mission as TWO
FAN_TWO = _short_nowind("fan-two", f'independent_flights = true\nfan_table = "{FAN}"\n',
                        "fan_outlet_speed_m_s = [0.0, 3.0]\nfan_outlet_diameter_m = 1.0\n")


def write_study(tmp_path: Path, text: str = TINY, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def rows_in_process(study) -> pd.DataFrame:
    """Every row of a numerical study computed here, without Dask: the reference the runs are checked against."""
    frames = [study.run(c) for c in study.plan()]
    return sort_rows(pd.concat(frames, ignore_index=True), study.algorithms)


class FakeFly:
    """Stands in for fleet.sitl.fly_all: writes a run folder and a summary; `fail`: what to raise, per call."""

    def __init__(self, fail=()):
        self.calls, self.fail = [], list(fail)

    def __call__(self, mission, algorithms, out, *, speed, base_port, progress, **clock):
        from etasmc_sitl.fleet.outcome import FlightOutcome
        from etasmc_sitl.fleet.sitl import FlyResult

        self.calls.append((mission.name, base_port, mission.alg37.disturbance_bound))
        self.clocks = getattr(self, "clocks", []) + [(speed, clock)]
        out.mkdir(parents=True, exist_ok=True)
        (out / "mission.toml").write_text(mission.to_toml())
        if self.fail:
            exc = self.fail.pop(0)
            if exc is not None:
                raise exc
        rows = [{"algorithm": a, "follower": f, "events": 10 + f, "setpoint_messages": 100, "max_inter_event_s": 1.0,
                 "min_inter_event_s": 0.02, "mean_consensus_error_m": 0.1 * f, "max_consensus_error_m": 0.5,
                 "fan_zone_mean_error_m": math.nan} for a in algorithms for f in (1, 2, 3)]
        return FlyResult([FlightOutcome(a, True, "completed", wall_s=2.0) for a in algorithms], pd.DataFrame(rows))

    def task(self):
        """A `chunk_fn` for run_sweep: the study's own run, flying with this stand-in."""
        return lambda study, chunk, run_dir: study.run(chunk, run_dir, fly=self)
