"""Numerical scenarios: per-scenario seeds rebuild the same scenario; drawn scenarios follow the study; chunks are
stable and hold one follower count; the disturbance bound and the polygon offsets by hand."""

import math

import numpy as np
import pytest

from etasmc_sitl.sweep.protocol import scenario_seed
from etasmc_sitl.sweep.scenarios import max_abs_disturbance, polygon_offsets


def test_seeds_are_per_scenario_and_rebuild_the_same_scenario(tiny_study):
    study, _ = tiny_study
    seeds = [scenario_seed(study.seed, i) for i in range(study.scenarios)]
    a, b = study.draw(5), study.draw(5)
    assert a.params == b.params and a.seed == seeds[5] == a.params["seed"]
    np.testing.assert_array_equal(a.scenario.graph.graph.adjacency, b.scenario.graph.graph.adjacency)
    np.testing.assert_array_equal(a.scenario.followers.initial_position, b.scenario.followers.initial_position)
    assert a.scenario.name == "tiny-5"


def test_generated_scenarios_follow_the_study(tiny_study):
    study, _ = tiny_study
    x0, _ = study.scenario.leader.position_velocity(np.array(0.0))
    for i in range(study.scenarios):
        d = study.draw(i)
        p, sc = d.params, d.scenario
        assert p["n_followers"] in (3, 5) and sc.n_followers == p["n_followers"]
        assert 0.2 <= sc.proposed.tau <= 0.5
        assert p["alg37_D_factor"] in (0.5, 1.0, 2.0)
        assert sc.alg37.disturbance_bound == pytest.approx(p["alg37_D_factor"] * max_abs_disturbance(sc))
        assert p["leader_links"] in (1, 2) and p["leader_links"] == np.count_nonzero(sc.graph.graph.leader)
        assert p["edges"] >= sc.n_followers - p["leader_links"]   # at least the tree
        slot = x0 - np.asarray(sc.followers.delta)
        dist = np.linalg.norm(np.asarray(sc.followers.initial_position) - slot, axis=-1)
        assert np.all((dist >= 0.3 - 1e-12) & (dist <= 1.5 + 1e-12))
        assert p["initial_distance_m"] == pytest.approx(dist.mean())
    assert len({study.draw(i).params["tau"] for i in range(study.scenarios)}) == study.scenarios


def test_chunks_are_stable_and_hold_one_follower_count(tiny_study):
    study, _ = tiny_study
    chunks = study.plan()
    assert chunks == study.plan()
    assert sorted(i for c in chunks for i in c.indices) == list(range(study.scenarios))
    assert all(len(c.indices) <= study.chunk_size for c in chunks)
    for c in chunks:
        assert c.key.startswith(f"n{c.n_followers:03d}-c")
        assert {study.draw(i).params["n_followers"] for i in c.indices} == {c.n_followers}
    # keys number the chunks of each follower count from 0, in index order
    for n in {c.n_followers for c in chunks}:
        mine = [c for c in chunks if c.n_followers == n]
        assert [c.key for c in mine] == [f"n{n:03d}-c{k:05d}" for k in range(len(mine))]
        assert [i for c in mine for i in c.indices] == sorted(i for c in mine for i in c.indices)


def test_the_true_disturbance_bound_of_the_base_scenario(tiny_study):
    study, _ = tiny_study
    # (37) sampled at 1 ms over the tiny study's 2 s: the max of |d(t)| over those samples, computed directly
    sc = study.scenario
    t = np.arange(sc.time.n_samples) * sc.time.dt_s
    assert max_abs_disturbance(sc) == np.max(np.linalg.norm(sc.disturbance.at(t), axis=-1))


def test_polygon_offsets_by_hand():
    np.testing.assert_allclose(polygon_offsets(4, 2.0), [[2, 0, 0], [0, 2, 0], [-2, 0, 0], [0, -2, 0]], atol=1e-12)
    off = polygon_offsets(3, 1.0)
    np.testing.assert_allclose(off[1], [math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3), 0.0])
