"""Study files: the shipped study loads; bad files are refused with messages naming key, value and what is
accepted; per-scenario seeds, generated scenarios and chunks."""

import re

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sweep.scenarios import make_scenario, max_abs_disturbance, plan_chunks, scenario_seed
from etasmc_sitl.sweep.study import load_study

from sweep_helpers import ROOT, TINY, write_study


def refused(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_study(write_study(tmp_path, text))


def test_the_shipped_study_loads_and_plans_chunks_of_one_follower_count():
    study, _ = load_study(ROOT / "missions" / "study_robustness.toml")
    assert study.scenarios == 1000 and study.algorithms == ["proposed", "alg37", "alg27"]
    assert study.scenario.n_followers == 5 and study.scenario.time.n_samples == 30001
    chunks = plan_chunks(study)
    assert sorted(i for c in chunks for i in c.indices) == list(range(1000))
    assert all(len(c.indices) <= study.chunk_size for c in chunks)
    assert {c.n_followers for c in chunks} == {4, 5, 6, 7, 8}
    for c in chunks[:3]:
        assert {make_scenario(study, i).scenario.n_followers for i in c.indices} == {c.n_followers}
    assert max_abs_disturbance(study.scenario) == pytest.approx(0.6404, abs=1e-4)


@pytest.mark.parametrize("text, match", [
    ("bogus = 1\n" + TINY, r"study.toml: unknown key 'bogus'; accepted: .*algorithms"),
    (TINY.replace("[vary]\n", "[vary]\ntua = 0.3\n"), r"\[vary\]: unknown key 'tua'; accepted: .*tau"),
    (TINY.replace("[vary.graph]\n", "[vary.graph]\nleader = 1\n"), r"\[vary.graph\]: unknown key 'leader'"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = []"),
     r"\[vary\]: tau = \[\]: an empty list; accepted: a number"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = {min = 0.5, max = 0.2}"),
     r"tau = \{'min': 0.5, 'max': 0.2\}: an empty range \(min 0.5 > max 0.2\); accepted: min <= max"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = {min = 0.2, max = 0.5, step = 1}"),
     r"tau = .*: a range needs exactly the keys min, max .*unknown: step"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = [0.3, -1]"),
     r"tau = \[0.3, -1\]: value -1 is not accepted; accepted: numbers in \(0, inf\)"),
    (TINY.replace("leader_links = [1, 2]", "leader_links = [1, 4]"),
     r"leader_links up to 4 with n_followers down to 3: an impossible graph"),
    (TINY.replace("n_followers = [3, 5]", "n_followers = [0, 5]"),
     r"n_followers = \[0, 5\]: value 0 is not accepted; accepted: integers in \[1, inf\)"),
    (TINY.replace("n_followers = [3, 5]", "n_followers = [3.5]"), r"n_followers = \[3.5\]: value 3.5 is not accepted"),
    (TINY.replace("extra_edges = {min = 0, max = 3}", "extra_edges = {min = -1, max = 3}"),
     r"extra_edges = .*: min -1 is not accepted; accepted: integers in \[0, inf\)"),
    (TINY.replace("algorithms = [\"proposed\", \"alg37\"]", "algorithms = [\"proposed\", \"alg99\"]"),
     r"algorithms = \['proposed', 'alg99'\]: expected a non-empty list without repeats of 'proposed'"),
    (TINY.replace("algorithms = [\"proposed\", \"alg37\"]", "algorithms = []"), r"algorithms = \[\]"),
    (TINY.replace("scenarios = 12", "scenarios = 0"), r"scenarios = 0: expected an integer >= 1"),
    (TINY.replace("chunk_size = 3", "chunk_size = 2.5"), r"chunk_size = 2.5: expected an integer >= 1"),
    (TINY.replace("[vary]\n", "[vary]\nalg37_D = 0.5\n"), r"alg37_D and alg37_D_factor are both given"),
    (TINY.replace("[vary]\n", "[vary]\nalg37_rho_b_fraction = [0.5, 1.0]\n"),
     r"alg37_rho_b_fraction = \[0.5, 1.0\]: value 1.0 is not accepted; accepted: numbers in \(0, 1\)"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = {min = 0, max = 0.5, log = true}"),
     r"min 0 is not accepted|log = true needs .* min > 0"),
    (TINY.replace("numerical_study.toml", "no_such_scenario.toml"), r"base = .*no_such_scenario.toml.*no such file"),
])
def test_bad_study_files_are_refused_with_a_message(tmp_path, text, match):
    refused(tmp_path, text, match)


def test_follower_counts_other_than_the_base_need_a_random_graph_and_initial_states(tmp_path):
    text = TINY.split("[vary.graph]")[0]
    refused(tmp_path, text, r"n_followers = 3, 5 differs from the base scenario's 5 followers.*add \[vary.graph\] "
                            r"and \[vary.initial_state\]")


def test_leader_links_beyond_the_base_follower_count_are_refused(tmp_path):
    text = TINY.replace("n_followers = [3, 5]\n", "").replace("leader_links = [1, 2]", "leader_links = 6")
    refused(tmp_path, text, re.escape("leader_links up to 6 with the base's 5 followers: an impossible graph"))


def test_seeds_are_per_scenario_and_rebuild_the_same_scenario(tiny_study):
    study, _ = tiny_study
    seeds = [scenario_seed(study.seed, i) for i in range(study.scenarios)]
    assert len(set(seeds)) == len(seeds) and all(0 <= s < 2 ** 63 for s in seeds)
    assert scenario_seed(7, 3) == scenario_seed(7, 3) != scenario_seed(8, 3)
    a, b = make_scenario(study, 5), make_scenario(study, 5)
    assert a.params == b.params and a.seed == seeds[5]
    np.testing.assert_array_equal(a.scenario.graph.graph.adjacency, b.scenario.graph.graph.adjacency)
    np.testing.assert_array_equal(a.scenario.followers.initial_position, b.scenario.followers.initial_position)


def test_generated_scenarios_follow_the_study(tiny_study):
    study, _ = tiny_study
    x0, _ = study.scenario.leader.position_velocity(np.array(0.0))
    for i in range(study.scenarios):
        d = make_scenario(study, i)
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
    assert len({make_scenario(study, i).params["tau"] for i in range(study.scenarios)}) == study.scenarios


def test_chunks_are_stable_and_hold_one_follower_count(tiny_study):
    study, _ = tiny_study
    chunks = plan_chunks(study)
    assert chunks == plan_chunks(study)
    assert sorted(i for c in chunks for i in c.indices) == list(range(study.scenarios))
    for c in chunks:
        assert c.key.startswith(f"n{c.n_followers:03d}-c")
        assert {make_scenario(study, i).params["n_followers"] for i in c.indices} == {c.n_followers}
