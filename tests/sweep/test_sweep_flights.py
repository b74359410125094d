"""SITL scenarios: the grid's cells in order, per-scenario draws from the seed (spawn points, ranges), the
base mission changed only where the study says."""

import math

import numpy as np
import pytest
from sweep_helpers import FAN, FAN_TWO, MISSIONS, TWO, write_study

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import load_wind
from etasmc_sitl.sweep.flights import wind_label
from etasmc_sitl.sweep.study import load_study


def test_the_shipped_grid_flies_every_cell_once():
    study, _ = load_study(MISSIONS / "study_sitl.toml")
    flights = [study.draw(i) for i in range(8)]
    cells = [(f.params["wind"], f.params["alg37_D"]) for f in flights]
    assert sorted(cells) == sorted((w, d) for w in ("calm", "fan") for d in (0.15, 0.3, 0.6, 1.2))
    assert [f.params["cell"] for f in flights] == list(range(8)) and {f.params["repeat"] for f in flights} == {0}
    for f in flights:
        assert 0.4 <= f.params["spawn_distance_m"] <= 0.9
        assert (f.mission.sim.wind == "") == (f.params["wind"] == "calm")
        assert f.mission.alg37.disturbance_bound == f.params["alg37_D"]
        assert f.mission.name == f"sitl-s{f.index:05d}"
    again = study.draw(5)                                    # seeded per scenario
    assert again.mission.sim.spawn == flights[5].mission.sim.spawn and again.seed == flights[5].seed


def test_a_grid_with_repeats_numbers_its_cells_and_repeats(tmp_path):
    study, _ = load_study(write_study(tmp_path, TWO.replace('design = "grid"', 'design = "grid"\nrepeats = 2')))
    p = [study.draw(i).params for i in range(study.scenarios)]
    assert study.scenarios == 4
    assert [(x["cell"], x["repeat"], x["alg37_D"]) for x in p] == [(0, 0, 0.3), (1, 0, 0.6), (0, 1, 0.3), (1, 1, 0.6)]
    assert len({x["spawn_distance_m"] for x in p}) == 4      # every scenario draws its own spawn points


def test_spawn_points_lie_at_the_drawn_distance_from_the_slots(two_flights):
    study, _ = two_flights
    base = study.base_mission
    slots = np.asarray(base.sequence.leader_start, float)[None, :2] - np.asarray(base.formation.delta, float)[:, :2]
    for i in range(study.scenarios):
        f = study.draw(i)
        d = np.linalg.norm(np.asarray(f.mission.sim.spawn, float) - slots, axis=-1)
        assert np.all((d >= 0.4 - 1e-12) & (d <= 0.8 + 1e-12))
        assert f.params["spawn_distance_m"] == d.mean()


def test_random_design_and_set_overrides(tmp_path):
    text = TWO.replace('design = "grid"', 'design = "random"\nscenarios = 5').replace(
        "alg37_D = [0.3, 0.6]", f'alg37_D = {{min = 0.2, max = 0.8}}\nrate_hz = [20.0, 50.0]\nwind = ["", "{FAN}"]')
    study, _ = load_study(write_study(tmp_path, text))
    assert study.scenarios == 5
    f = [study.draw(i) for i in range(5)]
    assert all(0.2 <= x.params["alg37_D"] <= 0.8 for x in f) and len({x.params["alg37_D"] for x in f}) == 5
    assert {x.params["rate_hz"] for x in f} <= {20.0, 50.0}
    assert all(x.mission.law.rate_hz == x.params["rate_hz"] for x in f)
    assert all(x.mission.sequence.form_up_s == 2.0 and x.mission.sequence.hover_s == 1.0 for x in f)
    assert all(x.params["cell"] == -1 and x.params["speed"] == math.inf for x in f)
    assert {x.params["wind"] for x in f} <= {"calm", "fan"}


def test_unvaried_keys_keep_the_base_missions_values(two_flights):
    study, _ = two_flights
    f = study.draw(0)
    base = study.base_mission
    assert f.params["tau"] == base.proposed.tau and f.params["rate_hz"] == base.law.rate_hz
    assert f.params["loss"] == base.sim.loss and f.params["wind"] == "calm" and f.params["aircraft"] == "qav250"


def test_wind_labels():
    assert (wind_label(""), wind_label("/a/b/fan.toml"), wind_label("gust")) == ("calm", "fan", "gust")


def test_fan_dimensions_make_calm_air_or_a_scaled_table_that_prepare_writes(tmp_path):
    study, _ = load_study(write_study(tmp_path, FAN_TWO))
    calm, fan = study.draw(0), study.draw(1)
    assert (calm.params["wind"], calm.mission.sim.wind, calm.wind_table) == ("calm", "", None)
    assert calm.prepare(tmp_path / "calm") is calm.mission and not (tmp_path / "calm").exists()
    assert fan.params["wind"] == "fan_3ms_1m" and fan.mission.sim.wind == "fan_3ms_1m.toml"
    name, text = fan.wind_table
    assert name == "fan_3ms_1m.toml" and "outlet speed 3 m/s" in text
    flown = fan.prepare(tmp_path / "s1")
    assert flown.sim.wind == str((tmp_path / "s1" / name).resolve()) and (tmp_path / "s1" / name).read_text() == text
    assert flown.to_toml() != fan.mission.to_toml() and flown.alg37 == fan.mission.alg37
    assert study.draw(1).wind_table == fan.wind_table                       # drawn again, the same table


def test_a_fan_dimension_left_out_keeps_the_base_fans_value(tmp_path):
    text = FAN_TWO.replace("fan_outlet_diameter_m = 1.0\n", "").replace("[0.0, 3.0]", "[0.0, 3.0, 6.0]")
    study, _ = load_study(write_study(tmp_path, text))
    assert [study.draw(i).params["wind"] for i in range(3)] == ["calm", "fan_3ms_0.5m", "fan_6ms_0.5m"]
    text = FAN_TWO.replace("fan_outlet_speed_m_s = [0.0, 3.0]\n", "").replace(
        "fan_outlet_diameter_m = 1.0", "fan_outlet_diameter_m = [0.5, 1.0]")
    study, _ = load_study(write_study(tmp_path, text))
    assert [study.draw(i).params["wind"] for i in range(2)] == ["fan_6ms_0.5m", "fan_6ms_1m"]


def test_fan_ranges_are_drawn_per_scenario(tmp_path):
    text = FAN_TWO.replace('design = "grid"', 'design = "random"\nscenarios = 4').replace(
        "fan_outlet_speed_m_s = [0.0, 3.0]", "fan_outlet_speed_m_s = {min = 1.0, max = 12.0}")
    study, _ = load_study(write_study(tmp_path, text))
    labels = [study.draw(i).params["wind"] for i in range(4)]
    assert len(set(labels)) == 4 and all(w.startswith("fan_") and w.endswith("ms_1m") for w in labels)


PAIRED = TWO.replace('design = "grid"', 'design = "paired"\nrepeats = 2\nsim_seed = "scenario"').replace(
    "alg37_D = [0.3, 0.6]\n",
    "tau = [0.05, 0.1, 0.2]\nproposed_beta = 1.5\nalg37_k1_factor = [1.5, 2.0, 3.0]\n"
    "alg37_rho_b_fraction = [0.2, 0.5, 0.8]\nalg37_beta = 5.0\n")


def test_a_paired_design_reads_its_lists_side_by_side_and_repeats_them(tmp_path):
    study, _ = load_study(write_study(tmp_path, PAIRED))
    assert study.scenarios == 6                               # 3 cells (not 27) x 2 repeats
    f = [study.draw(i) for i in range(6)]
    got = [(x.params["cell"], x.params["repeat"], x.mission.proposed.tau, x.mission.alg37.k1_factor,
            x.mission.alg37.rho_b_fraction) for x in f]
    assert got == [(0, 0, 0.05, 1.5, 0.2), (1, 0, 0.1, 2.0, 0.5), (2, 0, 0.2, 3.0, 0.8),
                   (0, 1, 0.05, 1.5, 0.2), (1, 1, 0.1, 2.0, 0.5), (2, 1, 0.2, 3.0, 0.8)]
    assert all(x.mission.proposed.beta == 1.5 and x.mission.alg37.beta == 5.0 for x in f)
    D = study.base_mission.alg37.disturbance_bound
    np.testing.assert_allclose([x.params["alg37_rho_b"] for x in f[:3]],
                               [0.2 * 0.5 * D, 0.5 * 1.0 * D, 0.8 * 2.0 * D])
    assert [x.params["alg37_rho_b"] for x in f[:3]] == [x.mission.alg37.rho_b for x in f[:3]]


def test_sim_seed_scenario_gives_every_repeat_its_own_simulator_seed(tmp_path):
    study, _ = load_study(write_study(tmp_path, PAIRED))
    seeds = [study.draw(i).mission.sim.seed for i in range(study.scenarios)]
    assert len(set(seeds)) == study.scenarios
    assert seeds == [study.draw(i).seed & 0x7FFFFFFF for i in range(study.scenarios)]
    kept, _ = load_study(write_study(tmp_path, PAIRED.replace('sim_seed = "scenario"', ""), name="kept.toml"))
    assert {kept.draw(i).mission.sim.seed for i in range(kept.scenarios)} == {kept.base_mission.sim.seed}


def test_a_paired_design_refuses_lists_of_different_lengths_and_unknown_seed_sources(tmp_path):
    bad = PAIRED.replace("alg37_k1_factor = [1.5, 2.0, 3.0]", "alg37_k1_factor = [1.5, 2.0]")
    with pytest.raises(ConfigError, match=r"paired.*one length.*tau \(3\).*alg37_k1_factor \(2\)"):
        load_study(write_study(tmp_path, bad))
    with pytest.raises(ConfigError, match="sim_seed"):
        load_study(write_study(tmp_path, PAIRED.replace('"scenario"', '"per-flight"'), name="b.toml"))
    with pytest.raises(ConfigError, match="alg37_rho_b_fraction.*accepted"):
        load_study(write_study(tmp_path, PAIRED.replace("[0.2, 0.5, 0.8]", "[0.2, 0.5, 1.0]"), name="c.toml"))
    with pytest.raises(ConfigError, match="alg37_k1_factor.*accepted"):
        load_study(write_study(tmp_path, PAIRED.replace("[1.5, 2.0, 3.0]", "[1.0, 2.0, 3.0]"), name="d.toml"))


def test_study_turbulence_is_added_to_each_flights_wind_table_which_prepare_writes(tmp_path):
    text = PAIRED.replace("[set.sequence]", '[turbulence]\nmodel = "milspec"\nwindspeed_at_20ft_m_s = 2.0\n'
                          "severity = 3\n\n[set.sequence]") + f'wind = "{FAN}"\n'
    study, _ = load_study(write_study(tmp_path, text))
    f = study.draw(0)
    name, table = f.wind_table
    assert name == "fan_turbulence.toml" == f.mission.sim.wind and f.params["wind"] == "fan_turbulence"
    assert "[turbulence]" in table and "[fan]" in table
    field = load_wind(f.prepare(tmp_path / "s0").sim.wind)
    assert field.turbulence.windspeed_at_20ft_m_s == 2.0 and field.turbulence.severity == 3
    assert field.fan is not None
    calm, _ = load_study(write_study(tmp_path, text.replace(f'wind = "{FAN}"\n', 'wind = ""\n'), name="calm.toml"))
    assert calm.draw(0).wind_table[0] == "calm_turbulence.toml"
    with pytest.raises(ConfigError, match=r"turbulence.*severity"):
        load_study(write_study(tmp_path, text.replace("severity = 3", "severity = 9"), name="bad.toml"))
    with pytest.raises(ConfigError, match=r"turbulence.*unknown key 'gust'"):
        load_study(write_study(tmp_path, text.replace("severity = 3", "severity = 3\ngust = 1"), name="bad2.toml"))


def test_jitter_is_a_dimension_of_the_link(tmp_path):
    text = PAIRED.replace("tau = [0.05, 0.1, 0.2]", "tau = [0.05, 0.1, 0.2]\nlatency_ms = [0.0, 50.0, 100.0]\n"
                          "jitter_ms = [0.0, 10.0, 20.0]")
    study, _ = load_study(write_study(tmp_path, text))
    f = study.draw(2)
    assert (f.mission.sim.latency_ms, f.mission.sim.jitter_ms, f.params["jitter_ms"]) == (100.0, 20.0, 20.0)
    with pytest.raises(ConfigError, match="jitter_ms.*accepted"):
        load_study(write_study(tmp_path, text.replace("[0.0, 10.0, 20.0]", "[0.0, -1.0, 20.0]"), name="b.toml"))


def test_repeat_draws_give_every_cell_of_a_repeat_the_same_spawn_points_and_simulator_seed(tmp_path):
    text = PAIRED.replace('sim_seed = "scenario"', 'sim_seed = "repeat"\nspawn_per = "repeat"')
    study, _ = load_study(write_study(tmp_path, text))
    f = [study.draw(i) for i in range(study.scenarios)]       # 3 cells x 2 repeats
    for rep in (0, 1):
        same = [x for x in f if x.params["repeat"] == rep]
        assert len({x.mission.sim.seed for x in same}) == 1
        assert all(x.mission.sim.spawn == same[0].mission.sim.spawn for x in same)
        assert len({x.mission.proposed.tau for x in same}) == 3
    assert f[0].mission.sim.seed != f[3].mission.sim.seed and f[0].mission.sim.spawn != f[3].mission.sim.spawn
    assert f[0].mission.sim.seed not in {x.seed & 0x7FFFFFFF for x in f}     # not any scenario's own seed
    per_scenario, _ = load_study(write_study(tmp_path, PAIRED, name="own.toml"))
    assert per_scenario.draw(0).mission.sim.spawn != per_scenario.draw(1).mission.sim.spawn
    with pytest.raises(ConfigError, match="needs design"):
        load_study(write_study(tmp_path, text.replace('design = "paired"', 'design = "random"\nscenarios = 2')
                               .replace("repeats = 2\n", ""), name="random.toml"))
    with pytest.raises(ConfigError, match="spawn_per"):
        load_study(write_study(tmp_path, text.replace('spawn_per = "repeat"', 'spawn_per = "cell"'), name="b.toml"))
