"""Scenario configuration: the one TOML loader, its refusals (matched by message) and the round trip."""

import copy
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.config import build, read_toml, to_toml
from etasmc_sitl.errors import ConfigError, GraphError
from etasmc_sitl.numerics.scenario import Scenario, TimeSpec, load_scenario, scenario_from_dict

MISSION = Path(__file__).resolve().parents[1] / "missions" / "numerical_study.toml"


@pytest.fixture(scope="module")
def base_data():
    return read_toml(MISSION)


@pytest.fixture
def data(base_data):
    return copy.deepcopy(base_data)


def _refused(data, match):
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict(data)


def test_the_mission_file_loads_with_the_papers_numbers():
    s = load_scenario(MISSION)
    assert isinstance(s, Scenario)
    assert s.n_followers == 5 and s.time.n_samples == 30001
    assert s.proposed.tau == 0.35 and s.proposed.eta_value == pytest.approx(5 / 7)
    np.testing.assert_array_equal(s.proposed.K_init, [0.25, 0.05, 0.01])
    assert (s.proposed.c1, s.proposed.c2, s.proposed.c3, s.proposed.c4) == (0.3, 0.3, 0.5, 0.5)
    assert s.disturbance.amplitude == 0.25
    assert s.alg37.K1 == pytest.approx(1.5 * 0.8660254037844386)


def test_round_trip_through_toml(tmp_path):
    s = load_scenario(MISSION)
    path = tmp_path / "config.toml"
    path.write_text(s.to_toml())
    assert path.read_text().startswith("# scenario 'numerical_study' as resolved by etasmc-sitl")
    assert load_scenario(path) == s


# --- unknown keys -----------------------------------------------------------------------------------

def test_unknown_top_level_key_names_key_and_accepted(data):
    data["folowers"] = {}
    _refused(data, r"^scenario: unknown key 'folowers'; accepted: alg27, alg37, communication, description, "
                   r"disturbance, followers, graph, leader, name, proposed, time$")


def test_unknown_key_in_a_section_names_section_key_and_accepted(data):
    data["proposed"]["tua"] = 0.35
    _refused(data, r"^scenario \[proposed\]: unknown key 'tua'; accepted: G_floor, G_init, K_init, Lambda, alpha, "
                   r"alpha_g, beta, c1, c2, c3, c4, eta, loop_delay_s, loop_tau_s, mu, observer, observer_eps, switching, "
                   r"tau$")


def test_several_unknown_keys_are_all_named(data):
    data["alg37"]["K1"] = 2.0
    data["alg37"]["rho_b"] = 0.1
    _refused(data, r"scenario \[alg37\]: unknown keys 'K1', 'rho_b'; accepted: K2, beta, disturbance_bound, "
                   r"eta, k1_factor, mu, rho_b_fraction, switching")


def test_unknown_key_deeper_in_time(data):
    data["time"]["step_s"] = 0.001
    _refused(data, r"scenario \[time\]: unknown key 'step_s'; accepted: dt_s, duration_s")


@pytest.mark.parametrize("section, value, match", [
    ("proposed", 3, r"scenario \[proposed\]: expected a table, got int 3"),
    ("time", "fast", r"scenario \[time\]: expected a table, got str 'fast'"),
])
def test_section_that_is_not_a_table(data, section, value, match):
    data[section] = value
    _refused(data, match)


def test_missing_required_section(data):
    del data["graph"]
    _refused(data, r"scenario: missing required key 'graph'")


# --- eta ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("eta, match", [
    ("4/7", r"scenario \[proposed\]: eta = '4/7': numerator and denominator must both be positive odd integers"),
    ("9/7", r"scenario \[proposed\]: eta = '9/7' = 1\.286: must lie strictly inside \(0\.5, 1\.0\)"),
    (0.7, r"scenario \[proposed\]: eta = 0\.7: expected a ratio of positive odd integers written \"p/q\" "
          r"\(e\.g\. \"5/7\"\), in \(0\.5, 1\.0\)"),
    ("1/3", r"eta = '1/3' = 0\.3333: must lie strictly inside \(0\.5, 1\.0\)"),
])
def test_eta_refused(data, eta, match):
    data["proposed"]["eta"] = eta
    _refused(data, match)


def test_eta_five_ninths_is_accepted(data):
    # 5/9 = 0.556: a ratio of odd integers inside (0.5, 1)
    data["proposed"]["eta"] = "5/9"
    assert scenario_from_dict(data).proposed.eta_value == pytest.approx(0.5556, abs=1e-4)


def test_alg37_eta_refused_in_its_section(data):
    data["alg37"]["eta"] = "6/7"
    _refused(data, r"scenario \[alg37\]: eta = '6/7': numerator and denominator must both be positive odd")


# --- gains and ranges -----------------------------------------------------------------------------

@pytest.mark.parametrize("section, key, value, match", [
    ("proposed", "tau", 0, r"scenario \[proposed\]: tau = 0: expected a finite number > 0"),
    ("proposed", "c1", -1, r"scenario \[proposed\]: c1 = -1: expected a finite number > 0"),
    ("proposed", "mu", -0.1, r"scenario \[proposed\]: mu = -0\.1: expected a finite number > 0"),
    ("proposed", "alpha", [0.1, 0.0, 0.1], r"scenario \[proposed\]: alpha = \[0\.1, 0\.0, 0\.1\]: every entry must"
                                          r" be > 0"),
    ("proposed", "K_init", [0.25, 0.05], r"scenario \[proposed\]: K_init: shape \(2,\) given, expected \(3\)"),
    ("proposed", "switching", "sat", r"scenario \[proposed\]: switching = 'sat': accepted values are 'tanh', "
                                     r"'sign'"),
    ("alg37", "k1_factor", 1.0, r"scenario \[alg37\]: k1_factor = 1\.0: must be > 1 \(Algorithm 37's rule "
                                r"lambda_min\(K1\) > D\)"),
    ("alg37", "rho_b_fraction", 1.2, r"scenario \[alg37\]: rho_b_fraction = 1\.2: expected a number in "
                                     r"\(0\.0, 1\.0\)"),
    ("alg37", "disturbance_bound", 0, r"scenario \[alg37\]: disturbance_bound = 0: expected a finite number > 0"),
    ("alg27", "beta", 1.5, r"scenario \[alg27\]: beta = 1\.5: expected a number in \(0\.0, 1\.0\]"),
    ("alg27", "eps", 0.0, r"scenario \[alg27\]: eps = 0\.0: expected a finite number > 0"),
    ("time", "dt_s", 0, r"scenario \[time\]: dt_s = 0: expected a finite number > 0"),
    ("leader", "path", "square", r"scenario \[leader\]: path = 'square': accepted values are 'static', 'line', "
                                 r"'circle'"),
    ("leader", "radius_m", -3.0, r"scenario \[leader\]: radius_m = -3\.0: expected a finite number > 0"),
    ("disturbance", "amplitude", -0.25, r"scenario \[disturbance\]: amplitude = -0\.25: expected a finite "
                                        r"number >= 0"),
])
def test_out_of_range_values_refused(data, section, key, value, match):
    data[section][key] = value
    _refused(data, match)


def test_duration_shorter_than_a_sample(data):
    data["time"] = {"dt_s": 0.01, "duration_s": 0.001}
    _refused(data, r"scenario \[time\]: duration_s = 0\.001: must be at least one sample \(dt_s = 0\.01\)")


def test_zero_disturbance_is_accepted(data):
    data["disturbance"]["amplitude"] = 0.0
    assert scenario_from_dict(data).disturbance.bound == 0.0


def test_condition_6_broken(data):
    data["proposed"].update(c1=1.0, c2=1.0, c3=0.5, c4=0.5)
    _refused(data, r"scenario \[proposed\]: observer gains c1=1\.0, c2=1\.0, c3=0\.5, c4=0\.5 break condition "
                   r"\(6\): 9 c1\^2 c2\^2 \+ 8 c2\^2 c3 = 13 must be < 4 c3 c4 = 1")


# --- graph and followers --------------------------------------------------------------------------

def test_graph_without_spanning_tree_names_the_followers(data):
    # drop the leader link to 4; follower 4 hears 2 no more; follower 5 hears only 4: 4 and 5 unreachable
    data["graph"]["leader"] = [1, 0, 0, 0, 0]
    data["graph"]["adjacency"][3] = [0, 0, 0, 0, 0]
    data["graph"]["adjacency"][4] = [0, 0, 0, 1, 0]
    with pytest.raises(GraphError, match=r"scenario \[graph\]: graph: the leader does not reach followers "
                                         r"\[4, 5\] \(1-based\)"):
        scenario_from_dict(data)


def test_graph_leader_of_wrong_length(data):
    data["graph"]["leader"] = [1, 0, 0]
    _refused(data, r"scenario \[graph\]: graph\.leader: shape \(3,\) given, expected \(5,\)")


def test_wrong_number_of_rows_in_delta(data):
    data["followers"]["delta"] = data["followers"]["delta"][:4]
    _refused(data, r"scenario \[followers\]: initial_position has 5 rows, delta has 4: one per follower")


def test_followers_do_not_match_the_graph(data):
    data["followers"]["delta"] = data["followers"]["delta"][:4]
    data["followers"]["initial_position"] = data["followers"]["initial_position"][:4]
    _refused(data, r"^scenario: followers: 4 followers given \(delta, initial_position\), but the graph has 5$")


def test_delta_with_two_columns(data):
    data["followers"]["delta"] = [row[:2] for row in data["followers"]["delta"]]
    _refused(data, r"scenario \[followers\]: delta: shape \(5, 2\) given, expected \(n, 3\)")


def test_delta_not_numbers(data):
    data["followers"]["delta"][0] = ["a", 0, 0]
    _refused(data, r"scenario \[followers\]: delta = .*: expected an array of numbers of shape \(n, 3\)")


# --- files ----------------------------------------------------------------------------------------

def test_malformed_toml_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[time]\ndt_s = [0.001,\n")
    with pytest.raises(ConfigError, match=re.escape(str(path)) + r": not valid TOML: "):
        load_scenario(path)


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ConfigError, match=re.escape(str(path)) + r": no such file"):
        load_scenario(path)


def test_errors_from_a_file_name_the_file(tmp_path, base_data):
    bad = copy.deepcopy(base_data)
    bad["proposed"]["tau"] = -1.0
    path = tmp_path / "bad.toml"
    path.write_text(to_toml(bad))
    with pytest.raises(ConfigError, match=re.escape(f"{path} [proposed]: tau = -1.0: expected a finite number > 0")):
        load_scenario(path)


def test_build_is_generic():
    assert build(TimeSpec, {"dt_s": 0.01}, "t.toml") == TimeSpec(dt_s=0.01)
    with pytest.raises(ConfigError, match=r"^t\.toml \[time\]: unknown key 'dt'; accepted: dt_s, duration_s$"):
        build(TimeSpec, {"dt": 0.01}, "t.toml", "time")


def test_scenario_is_frozen():
    s = load_scenario(MISSION)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "other"


# --- refusals found missing by these tests, now made ------------------------------------------------

def test_lambda_of_wrong_length_refused(data):
    data["proposed"]["Lambda"] = [0.1, 0.2]
    _refused(data, r"scenario \[proposed\]: Lambda: shape \(2,\) given, expected \(3\)")


@pytest.mark.parametrize("key, value, match", [
    ("adjacency", [[0, 0], [1, 0, 0], [1, 1, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 1, 0]],
     r"scenario \[graph\]: adjacency"),
    ("leader", ["a", 0, 0, 1, 0], r"scenario \[graph\]: leader = \['a', 0, 0, 1, 0\]: expected an array of numbers"),
])
def test_malformed_graph_arrays_refused_with_the_key(data, key, value, match):
    data["graph"][key] = value
    _refused(data, match)


def test_boolean_gain_refused(data):
    data["proposed"]["tau"] = True
    _refused(data, r"scenario \[proposed\]: tau = True: expected a number")
