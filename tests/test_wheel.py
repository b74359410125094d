"""The wheel is complete: built from this checkout and installed away from it, `etasmc-sitl table1` and
`etasmc-sitl fly missions/paper_experiment.toml` run from another directory, finding the missions and the
aircraft as package data (etasmc_sitl/resources.py).

The default test installs the wheel without its dependencies into a folder of its own and runs it with this
environment's packages (offline, ~40 s); the slow one installs it into a fresh virtual environment with
its dependencies from the package index, pinned by constraints.txt (minutes, needs the index).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = tmp_path_factory.mktemp("build")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "--wheel-dir", str(out), str(ROOT)], check=True, cwd=build, capture_output=True)
    (whl,) = out.glob("etasmc_sitl-*.whl")
    return whl


def _run(cmd: list[str], cwd: Path, env: dict, timeout: float = 240) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n" \
                                 f"stderr:\n{proc.stderr[-3000:]}"
    return proc


def _commands_work(python: str, env: dict, elsewhere: Path) -> None:
    where = _run([python, "-c", "import etasmc_sitl, analysis, etasmc_sitl.resources as r; "
                  "print(etasmc_sitl.__file__); print(r.data_dir('missions')); print(r.data_dir('aircraft'))"],
                 elsewhere, env).stdout.split()
    assert not any(str(ROOT) in w for w in where), f"ran from the checkout, not the wheel: {where}"
    t1 = _run([python, "-m", "etasmc_sitl.cli", "table1", "--no-plots", "--out", str(elsewhere / "t1")], elsewhere, env)
    assert "proposed" in t1.stdout and (elsewhere / "t1" / "table1.csv").is_file()
    _run([python, "-m", "etasmc_sitl.cli", "fly", "missions/paper_experiment.toml", "--algorithm", "proposed",
          "--speed", "2", "--velocity-loop", "stiff", "--no-progress", "--no-compare", "--out", str(elsewhere / "fly")],
         elsewhere, env)
    (o,) = json.loads((elsewhere / "fly" / "outcome.json").read_text())
    assert o["completed"], o["reason"]


@pytest.mark.timeout(600)
def test_the_wheel_runs_table1_and_fly_away_from_the_checkout(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site),
                    str(wheel)], check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    _commands_work(sys.executable, env, elsewhere)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_pip_install_into_a_fresh_venv(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / "bin" / "python")
    subprocess.run([python, "-m", "pip", "install", "--quiet", "-c", str(ROOT / "constraints.txt"), str(wheel)],
                   check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    _commands_work(python, env, elsewhere)
