"""The virtual leader's path and the fleet's law wrapper (the same law code as the numerical study)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.fleet.law import SUBSTEP_S, FollowerLaw
from etasmc_sitl.fleet.leader import VirtualLeader
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.laws import registry

MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper_experiment.toml"


def test_leader_trapezoid_by_hand():
    m = load_mission(MISSION)
    seq = m.sequence            # 4 m at 2 m/s, ramps at 1 m/s^2: 2 s up (2 m), 0 s cruise, 2 s down (2 m)
    assert seq.move_s == pytest.approx(4.0)
    L = VirtualLeader(seq)
    x, v = L.state(seq.form_up_s - 1.0)
    np.testing.assert_allclose(x, [-2.5, 0, 0.5])
    np.testing.assert_allclose(v, 0)
    x, v = L.state(seq.form_up_s + 1.0)          # 0.5 a t^2 = 0.5 m, v = 1 m/s
    np.testing.assert_allclose(x, [-2.0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(v, [1.0, 0, 0], atol=1e-12)
    x, v = L.state(seq.form_up_s + 2.0)          # top speed at the middle
    np.testing.assert_allclose(x, [-0.5, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(v, [2.0, 0, 0], atol=1e-12)
    x, v = L.state(seq.form_up_s + 3.0)
    np.testing.assert_allclose(x, [1.0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(v, [1.0, 0, 0], atol=1e-12)
    x, v = L.state(seq.form_up_s + 10.0)
    np.testing.assert_allclose(x, [1.5, 0, 0.5])
    np.testing.assert_allclose(v, 0)
    assert L.duration_s == pytest.approx(seq.form_up_s + 4.0 + seq.hover_s)


def test_leader_cruise_phase():
    m = load_mission(MISSION)
    seq = dataclasses.replace(m.sequence, leader_accel_m_s2=4.0)   # 0.5 s ramps, 1.5 s cruise
    assert seq.move_s == pytest.approx(4.0 / 2.0 + 2.0 / 4.0)
    L = VirtualLeader(seq)
    x, v = L.state(seq.form_up_s + 1.0)      # ramp 0.5 m, then 0.5 s at 2 m/s
    np.testing.assert_allclose(x, [-2.5 + 0.5 + 1.0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(v, [2.0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("algorithm", ["proposed", "alg37", "alg27"])
def test_fleet_law_is_the_numerical_law(algorithm):
    """Without saturation, FollowerLaw.tick gives exactly what the laws' pure step gives for the same
    follower over a sequence of ticks."""
    m = load_mission(MISSION)
    graph = m.graph.graph
    params = m.params(algorithm)
    rng = np.random.default_rng(3)
    law = registry.law(algorithm)
    fleet_law = FollowerLaw(law, params, graph, index=1)
    H = graph.coupling(params.mu)
    dt = 0.02
    xt_seq = [rng.normal(0, 0.3, (3, 3)) for _ in range(30)]
    mem = law.init(params, xt_seq[0][1:2])
    u0 = np.array([0.3, -0.1, 0.0])
    for xt in xt_seq:
        tick = fleet_law.tick(xt, dt, u0)
        q = -(H[1] @ xt)
        out, mem = law.step(params, mem, xt[1:2], q[None], dt, substeps=round(dt / SUBSTEP_S),
                            leader_velocity=u0[None])
        np.testing.assert_allclose(tick.q, q)
        np.testing.assert_allclose(tick.ideal, out.ideal[0])
        np.testing.assert_allclose(tick.applied, out.applied[0])
        np.testing.assert_allclose(tick.cmd, out.applied[0] + u0)
        assert tick.event == bool(out.event[0])
        # the threshold the trigger compared |e| with, recorded as threshold_m_s: tau, rho_b, or Alg 27's of |q|
        assert tick.threshold == pytest.approx(float(law.threshold(params, q[None])[0]))
        assert out.event[0] or tick.e_norm <= tick.threshold * (1 + 1e-12)


@pytest.mark.parametrize("algorithm, expected", [("proposed", 0.05), ("alg37", 0.5 * (1.5 - 1.0) * 0.3)])
def test_a_tick_carries_the_threshold_by_hand(algorithm, expected):
    """paper_experiment.toml: tau = 0.05; Alg 37's rho_b = rho_b_fraction (K1 - D) = 0.5 (1.5 D - D), D = 0.3."""
    m = load_mission(MISSION)
    tick = FollowerLaw(registry.law(algorithm), m.params(algorithm), m.graph.graph, index=0).tick(
        np.full((3, 3), 0.2), 0.02, np.zeros(3))
    assert tick.threshold == pytest.approx(expected)


def test_saturated_command_drives_the_observer():
    """With a speed limit the vehicle gets the saturated command, and the observer is told that one:
    its estimate then differs from an observer fed the unsaturated (never flown) command."""
    m = load_mission(MISSION)
    params = dataclasses.replace(m.proposed, c1=0.1, c2=0.1, c3=0.3, c4=0.3)
    xt = np.array([[2.0, -2.0, 0.0], [1.5, 0.5, 0.0], [-2.0, 1.0, 0.0]])
    free = FollowerLaw(registry.law("proposed"), params, m.graph.graph, 0)
    capped = FollowerLaw(registry.law("proposed"), params, m.graph.graph, 0)
    for _ in range(20):
        a = free.tick(xt, 0.02, np.zeros(3))
        b = capped.tick(xt, 0.02, np.zeros(3), max_speed_m_s=0.5)
    assert np.linalg.norm(b.cmd) == pytest.approx(0.5)
    assert np.linalg.norm(a.cmd) > 1.0
    assert not np.allclose(a.dh, b.dh)


def test_a_caught_up_tick_drives_the_observer_with_what_the_vehicle_flies():
    """A tick served late (the ground station catching up) is told the command the vehicle flies on meanwhile
    (`flying_rel`): its observer is driven by that, and the same tick told nothing uses its own command. The
    law's own output (the trigger, the held command) does not depend on it."""
    m = load_mission(MISSION)
    xt = np.array([[2.0, -2.0, 0.0], [1.5, 0.5, 0.0], [-2.0, 1.0, 0.0]])
    own = FollowerLaw(registry.law("proposed"), m.proposed, m.graph.graph, 0)
    late = FollowerLaw(registry.law("proposed"), m.proposed, m.graph.graph, 0)
    flying = np.array([0.1, 0.0, 0.0])
    for _ in range(20):
        a = own.tick(xt, 0.02, np.zeros(3))
        b = late.tick(xt, 0.02, np.zeros(3), flying_rel=flying)
    np.testing.assert_allclose(a.input_rel, a.cmd)           # u0 = 0: its own command
    np.testing.assert_allclose(b.input_rel, flying)
    assert not np.allclose(a.dh, b.dh)
    first_own = FollowerLaw(registry.law("proposed"), m.proposed, m.graph.graph, 0).tick(xt, 0.02, np.zeros(3))
    first_late = FollowerLaw(registry.law("proposed"), m.proposed, m.graph.graph, 0).tick(
        xt, 0.02, np.zeros(3), flying_rel=flying)
    np.testing.assert_allclose(first_own.cmd, first_late.cmd)
    assert first_own.event == first_late.event
