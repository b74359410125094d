"""The numerical engines take what they know of a law from the registry: a law without a compiled kernel runs on
the numpy engine, and the kernel refuses a layout its named indices do not read."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.numerics import batch, kernels
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario

NUMERICAL_STUDY = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"


def _fourth_law() -> registry.Law:
    """Alg 37 again under another name, sharing its [alg37] table, without a compiled kernel: a fourth law
    added to the registry."""
    return dataclasses.replace(registry.law("alg37"), name="alg37_ref", title="Alg 37, reference", label="Alg 37 ref",
                               colour="tab:purple", marker="D", section="alg37", kernel=None, paper=None)


def test_a_fourth_law_without_a_kernel_runs_on_the_numpy_engine(monkeypatch):
    """The engines dispatch on the law, not its name: a kernel-less law is stepped by numpy even when numba is
    asked, and gives exactly what the numpy engine gives Alg 37 (the same functions)."""
    monkeypatch.setitem(registry.LAWS, "alg37_ref", _fourth_law())
    sc = dataclasses.replace(load_scenario(NUMERICAL_STUDY), time=TimeSpec(0.001, 0.3))
    ref = simulate(sc, "alg37_ref", engine="numba")
    want = simulate(sc, "alg37", engine="numpy")
    assert ref.algorithm == "alg37_ref"
    np.testing.assert_array_equal(ref.xt, want.xt)
    np.testing.assert_array_equal(ref.event, want.event)
    with pytest.raises(ConfigError, match=r"alg37_ref: the law has no compiled kernel .*engine 'numpy'"):
        batch.run_batch([sc], "alg37_ref")
    with pytest.raises(ConfigError, match="has no compiled kernel"):
        kernels.simulate_recorded(sc, "alg37_ref")


def test_the_kernel_refuses_a_layout_it_does_not_read(monkeypatch):
    """A layout changed in the registry without the kernel's named indices is an error at once (numba would
    otherwise run its cached machine code on the old indices)."""
    x = registry.law("alg37")
    swapped = dataclasses.replace(x.kernel, layout=("eta", "K2", "K1", "rho_b", "tanh", "beta"))
    monkeypatch.setitem(registry.LAWS, "alg37", dataclasses.replace(x, kernel=swapped))
    with pytest.raises(ConfigError, match=r"alg37: the registry's kernel layout .* is not what numerics/kernels.py "
                                          r"reads \(A37_ETA, A37_K1, A37_K2"):
        kernels._check_layouts()
    monkeypatch.setitem(registry.LAWS, "alg37", x)
    kernels._check_layouts()
