"""Tiny studies for the sweep tests: 2-3 s scenarios of the paper's numerical study."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "missions" / "numerical_study.toml"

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


def write_study(tmp_path: Path, text: str = TINY, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path
