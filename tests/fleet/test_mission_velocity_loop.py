"""[sim] velocity_loop: which profile each shipped mission flies, the default, the refusal of an unknown name,
and how the simulator gets it (the command line `fly` builds, resolved by the simulator's own parser)."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import pytest
import tomli_w

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.mission import SimSpec, load_mission
from etasmc_sitl.fleet.sitl import sim_args
from etasmc_sitl.plant import DEFAULT_VELOCITY_LOOP, VELOCITY_LOOPS
from etasmc_sitl.sim import cli as sim_cli

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.mark.parametrize("name, profile", [
    # the missions meant to carry to real vehicles fly a stock PX4 velocity loop
    ("paper_experiment", "px4_default"), ("paper_experiment_nowind", "px4_default"),
    ("paper_experiment_mocap", "px4_default"),
    # a SITL demonstration (eight vehicles), kept on the stiff loop and saying so
    ("formation_8", "stiff"),
])
def test_shipped_missions_name_their_profile(name, profile):
    assert load_mission(MISSIONS / f"{name}.toml").sim.velocity_loop == profile
    assert "velocity_loop" in tomllib.loads((MISSIONS / f"{name}.toml").read_text())["sim"]


def test_default_is_the_plants():
    assert SimSpec().velocity_loop == DEFAULT_VELOCITY_LOOP == "stiff"


def _mission(tmp_path: Path, **sim) -> Path:
    data = tomllib.loads((MISSIONS / "paper_experiment.toml").read_text())
    data["sim"].update(sim, wind=str(MISSIONS.parent / "aircraft" / "wind" / "fan.toml"))
    p = tmp_path / "m.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def test_unknown_profile_refused_naming_the_key_and_the_accepted_ones(tmp_path):
    with pytest.raises(ConfigError, match=r"\[sim\]: velocity_loop = 'PX4': accepted values are 'px4_default', "
                                          r"'stiff'"):
        load_mission(_mission(tmp_path, velocity_loop="PX4"))
    with pytest.raises(ConfigError, match=r"velocity_loop = 3: accepted values are"):
        SimSpec(velocity_loop=3)


def _simulator_params(mission, tmp_path: Path) -> dict[str, float]:
    """The initial parameters the simulator would give its vehicles, from the command line `fly` builds."""
    ap = argparse.ArgumentParser()
    sim_cli.register(ap.add_subparsers())
    args = ap.parse_args(["sim", *sim_args(mission, tmp_path, 5.0, "proposed")])
    return dict(sim_cli.options_from_args(args).params)


@pytest.mark.parametrize("profile", sorted(VELOCITY_LOOPS))
def test_the_simulator_gets_the_profile_and_sim_params_override_one(tmp_path, profile):
    m = load_mission(_mission(tmp_path, velocity_loop=profile, params={"MPC_XY_VEL_I_ACC": 0.6}))
    p = _simulator_params(m, tmp_path)                 # the profile's values as parameters, the mission's on top
    assert p == dict(VELOCITY_LOOPS[profile]) | {"MPC_XY_VEL_I_ACC": 0.6}


def test_the_resolved_mission_keeps_its_profile(tmp_path):
    m = load_mission(_mission(tmp_path, velocity_loop="px4_default"))
    again = tmp_path / "again.toml"
    again.write_text(m.to_toml())
    assert load_mission(again).sim.velocity_loop == "px4_default"
