"""missions/design_observer.py: the flight observer's rule, and the paper missions flying what it gives."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "missions"))

import design_observer  # noqa: E402

from etasmc_sitl.fleet.mission import load_mission  # noqa: E402


def test_the_rule_puts_condition_6_at_its_margin_and_the_floor_at_the_loops_bandwidth():
    r = design_observer.rule(0.1, 0.3, 0.3, 0.67)
    lhs = 9 * 0.1**2 * r["c2"] ** 2 + 8 * r["c2"] ** 2 * 0.3
    assert lhs == pytest.approx(0.9 * 4 * 0.3 * 0.3)
    assert r["zeta"] == pytest.approx(r["c2"] / (2 * math.sqrt(0.3)))
    assert r["wn_at_floor_rad_s"] == pytest.approx(1 / 0.67)
    with pytest.raises(ValueError, match="margin"):
        design_observer.rule(0.1, 0.3, 0.3, 0.67, margin=1.0)


@pytest.mark.parametrize("name", ["paper_experiment", "paper_experiment_nowind", "paper_experiment_mocap"])
def test_the_paper_missions_fly_rule_2(name):
    """The missions' [proposed] is rule 2 of the identified loop (benchmarks/results/velocity_loop.json), to
    the rounding the mission files state it with; a re-identified loop or a changed rule shows here."""
    m = load_mission(ROOT / "missions" / f"{name}.toml")
    want = design_observer.variant(m.proposed, "rule2", m.sim.velocity_loop)
    got = m.proposed
    assert got.observer == want.observer == "loop_floor"
    for key in ("c1", "c3", "c4", "alpha_g", "G_init", "beta", "tau"):
        assert getattr(got, key) == getattr(want, key), key
    assert got.c2 == pytest.approx(want.c2, abs=5e-4) and got.G_floor == pytest.approx(want.G_floor, abs=5e-4)
    np.testing.assert_allclose(got.loop_tau_s, want.loop_tau_s, atol=5e-4)
    np.testing.assert_allclose(got.loop_delay_s, want.loop_delay_s, atol=5e-4)
