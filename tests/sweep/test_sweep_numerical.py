"""The numerical study kind: the shipped study loads and plans its chunks; bad files are refused with messages
naming key, value and what is accepted; what it records in the run folder."""

import re

import pytest
from sweep_helpers import ROOT, TINY, write_study

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sweep.numerical import NumericalStudy
from etasmc_sitl.sweep.scenarios import max_abs_disturbance
from etasmc_sitl.sweep.study import load_study


def refused(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_study(write_study(tmp_path, text))


def test_the_shipped_study_loads_and_plans_chunks_of_one_follower_count():
    study, _ = load_study(ROOT / "missions" / "study_robustness.toml")
    assert isinstance(study, NumericalStudy)
    assert study.scenarios == 1000 and study.algorithms == ["proposed", "alg37", "alg27"]
    assert study.scenario.n_followers == 5 and study.scenario.time.n_samples == 30001
    chunks = study.plan()
    assert sorted(i for c in chunks for i in c.indices) == list(range(1000))
    assert all(len(c.indices) <= study.chunk_size for c in chunks)
    assert {c.n_followers for c in chunks} == {4, 5, 6, 7, 8}
    for c in chunks[:3]:
        assert {study.draw(i).scenario.n_followers for i in c.indices} == {c.n_followers}
    assert max_abs_disturbance(study.scenario) == pytest.approx(0.6404, abs=1e-4)
    assert study.varied() == ["alg37_D_factor", "extra_edges", "initial_distance_m", "leader_links", "n_followers"]
    assert study.default_workers() >= 1 and not study.retryable and study.mode == "numerical"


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
    (TINY.replace("seed = 7", "seed = -7"), r"seed = -7: expected an integer >= 0"),
    (TINY.replace("duration_s = 2.0", "duration_s = 0.0"), r"duration_s = 0.0: expected a finite number > 0"),
    (TINY.replace("duration_s = 2.0", "transient_s = inf"), r"transient_s = inf: expected a finite number > 0"),
    (TINY.replace("[vary]\n", "[vary]\nalg37_D = 0.5\n"), r"alg37_D and alg37_D_factor are both given"),
    (TINY.replace("[vary]\n", "[vary]\nalg37_rho_b_fraction = [0.5, 1.0]\n"),
     r"alg37_rho_b_fraction = \[0.5, 1.0\]: value 1.0 is not accepted; accepted: numbers in \(0, 1\)"),
    (TINY.replace("tau = {min = 0.2, max = 0.5}", "tau = {min = 0, max = 0.5, log = true}"),
     r"min 0 is not accepted|log = true needs .* min > 0"),
    (TINY.replace("distance_m = {min = 0.3, max = 1.5}", "formation_radius_m = 0"),
     r"\[vary.initial_state\]: formation_radius_m = 0: expected a finite number > 0"),
    (TINY.replace("numerical_study.toml", "no_such_scenario.toml"), r"base = .*no_such_scenario.toml.*no such file"),
    (TINY.replace("[vary]\n", "[vary]\namplitude = [0.0, 0.2]\n"),
     r"alg37_D_factor with a disturbance amplitude that can be 0"),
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


def test_the_base_is_recorded_resolved_and_fingerprinted(tiny_study, tmp_path):
    study, raw = tiny_study
    name, text = study.base_record()
    assert name == "base_scenario.toml" and 'duration_s = 2.0' in text       # the study's duration applied
    assert study.fingerprint(raw) == study.fingerprint(dict(raw))
    assert study.fingerprint({**raw, "seed": 8}) != study.fingerprint(raw)
    # the base file's text is part of the fingerprint: a changed base scenario is another study
    base = tmp_path / "base.toml"
    base.write_text((ROOT / "missions" / "numerical_study.toml").read_text() + "\n# changed\n")
    other, _ = load_study(write_study(tmp_path, TINY.replace(str(ROOT / "missions" / "numerical_study.toml"),
                                                             str(base)), "other.toml"))
    assert other.fingerprint(raw) != study.fingerprint(raw)
