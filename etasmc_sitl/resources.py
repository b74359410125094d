"""Where the project's data folders are: `missions/` (scenario and mission files) and `aircraft/` (the JSBSim
models and wind tables).

From a checkout (or an editable install) they are the repository's top-level folders; from a wheel they are
installed as package data (`etasmc_sitl/data/missions`, `etasmc_sitl/data/aircraft`: the same tree, so the
missions' relative paths such as `../aircraft/wind/fan.toml` hold in both). The search path for a file a
user names, e.g. `etasmc-sitl fly missions/paper_experiment.toml`: the path as given (relative to the
working directory), then the installed `missions/` folder by the file's name.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from etasmc_sitl.errors import ConfigError

_CHECKOUT = Path(__file__).resolve().parents[1]
FOLDERS = ("missions", "aircraft")


def data_dir(name: str) -> Path:
    """The `missions` or `aircraft` folder: the checkout's when running from one, else the installed copy."""
    if name not in FOLDERS:
        raise ConfigError(f"data folder {name!r}: accepted are {', '.join(FOLDERS)}")
    checkout = _CHECKOUT / name
    if checkout.is_dir():
        return checkout
    installed = Path(str(resources.files("etasmc_sitl") / "data" / name))
    if installed.is_dir():
        return installed
    raise ConfigError(f"the {name}/ folder is neither in the checkout ({checkout}) nor installed with the package "
                      f"({installed}): reinstall etasmc-sitl")


def find_mission_file(path: Path) -> Path:
    """`path` if it exists, else the installed missions/ file of that name (the stated search path)."""
    p = Path(path)
    if p.is_file():
        return p
    candidate = data_dir("missions") / p.name
    if candidate.is_file() and p.parent.name in ("missions", ""):
        return candidate
    return p       # the loader's own "no such file" names what was asked for


def default_scenario() -> Path:
    return data_dir("missions") / "numerical_study.toml"
