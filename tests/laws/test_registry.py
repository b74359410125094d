"""laws.registry: each law's identity (name, labels, colour, parameter section, kernel layout, role, place in the
paper) in one place, the parameter sections of mission and scenario files found through it, and a fourth law
added in the registry alone."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pytest

from etasmc_sitl.config import build
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.laws.registry import Role


def test_every_law_has_its_own_identity():
    laws = list(registry.LAWS.values())
    for attr in ("name", "title", "label", "colour", "marker", "section"):
        values = [getattr(x, attr) for x in laws]
        assert len(set(values)) == len(values), f"two laws share a {attr}: {values}"
    assert registry.ALGORITHMS == ("proposed", "alg37", "alg27")
    assert all(x.section == x.name for x in laws)                     # [proposed], [alg37], [alg27]


def test_the_kernel_layout_is_what_the_parameters_give():
    for x in registry.LAWS.values():
        assert tuple(x.params_type().kernel_values(n=3)) == x.kernel.layout, x.name


def test_roles_and_the_paper():
    assert registry.proposed_law().name == "proposed" and registry.proposed_law().adaptive
    assert [x.name for x in registry.baselines_of_paper()] == ["alg37", "alg27"]
    assert registry.flight_baseline().name == "alg37"
    assert registry.claimed_ordering() == ("proposed", "alg37", "alg27")
    assert registry.in_paper_order(["alg37", "proposed_floor", "alg27", "proposed"]) == \
        ["proposed", "alg27", "alg37", "proposed_floor"]           # Table 1 and Fig. 9, then the others
    assert registry.in_registry_order(["x", "alg27", "proposed"]) == ["proposed", "alg27", "x"]
    assert registry.law("alg37").needs_disturbance_bound and not registry.law("alg27").has_surface
    assert registry.law("alg27").threshold_follows_state and not registry.law("alg37").threshold_follows_state


def test_labels_of_what_is_not_a_law_are_its_name():
    assert registry.label("alg37") == "Alg 37" and registry.title("alg37") == "Alg 37 (Nair et al.)"
    assert registry.label("proposed_floor") == "proposed_floor" and registry.colour("proposed_floor") == "0.5"
    assert registry.colour(float("nan"), "k") == "k" and registry.known(None) is None
    with pytest.raises(ConfigError, match=r"algorithm 'alg99': accepted are proposed, alg37, alg27"):
        registry.law("alg99")


def _fourth_law(**changes) -> registry.Law:
    """Alg 37 again under another name, without a compiled kernel: what a fourth law added to the registry is."""
    return dataclasses.replace(registry.law("alg37"), name="alg37_ref", title="Alg 37, reference", label="Alg 37 ref",
                               colour="tab:purple", marker="D", kernel=None, paper=None, **changes)


def test_a_fourth_law_gets_its_section_in_every_file(monkeypatch):
    monkeypatch.setitem(registry.LAWS, "alg37_ref", _fourth_law(section="alg37_ref"))

    @dataclass(frozen=True)
    @registry.parameter_sections
    class File:
        name: str = "f"

    f = build(File, {"name": "x", "alg37_ref": {"disturbance_bound": 0.4}, "proposed": {"tau": 0.2}}, "f.toml")
    assert f.params("alg37_ref").K1 == pytest.approx(0.6) and f.params("proposed").tau == 0.2
    assert f.params("alg37").disturbance_bound == registry.law("alg37").params_type().disturbance_bound
    g = f.with_params("alg37_ref", dataclasses.replace(f.alg37_ref, k1_factor=2.0))
    assert g.params("alg37_ref").K1 == pytest.approx(0.8) and f.params("alg37_ref").K1 == pytest.approx(0.6)
    with pytest.raises(ConfigError, match=r"f.toml: unknown key 'alg99'; accepted: alg27, alg37, alg37_ref, name"):
        build(File, {"alg99": {}}, "f.toml")
    with pytest.raises(ConfigError, match=r"f.toml \[alg37_ref\]: unknown key 'tau'; accepted: K2, beta"):
        build(File, {"alg37_ref": {"tau": 0.1}}, "f.toml")
    with pytest.raises(ConfigError, match=r"alg37_ref: parameters of type ProposedParams given, expected Alg37Params"):
        f.with_params("alg37_ref", f.proposed)


def test_a_section_is_one_field_even_when_two_laws_share_it(monkeypatch):
    monkeypatch.setitem(registry.LAWS, "alg37_ref", _fourth_law())       # section "alg37", as a variant

    @dataclass(frozen=True)
    @registry.parameter_sections
    class File:
        pass

    assert [f.name for f in dataclasses.fields(File)] == ["proposed", "alg37", "alg27"]
    assert File().params("alg37_ref") == File().alg37

    with pytest.raises(ConfigError, match=r"field 'alg37' is also the parameter section of law 'alg37'"):
        @registry.parameter_sections
        class Clash:
            alg37: int = 0


def test_the_role_decides_what_a_report_shows_of_a_law():
    """The theorems and the observer are the proposed law's; its role, not its name, says so."""
    assert [x.name for x in registry.LAWS.values() if x.role is Role.PROPOSED] == ["proposed"]
    assert all(x.role is Role.BASELINE for x in registry.baselines_of_paper())
