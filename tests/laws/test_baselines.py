"""The baselines by hand: Algorithm 37 (K1, rho_b from the stated disturbance bound) and Algorithm 27."""

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import baselines, registry
from etasmc_sitl.laws.baselines import Alg27Params, Alg37Params, HoldMemory, SmcMemory

DT = 0.01
XT = np.array([[3.0, 0.0, 4.0]])
Q = np.array([[1.0, -1.0, 0.0]])          # q^(5/7) = (1, -1, 0)


# --- Algorithm 37 -------------------------------------------------------------------------------------

def test_alg37_design_rule_by_hand():
    p = Alg37Params(disturbance_bound=0.8, k1_factor=1.5, rho_b_fraction=0.5)
    # K1 = k1_factor D = 1.2 > D; rho_b = fraction (K1 - D) = 0.5*0.4 = 0.2 < K1 - D
    assert p.K1 == pytest.approx(1.2, rel=1e-12)
    assert p.rho_b == pytest.approx(0.2, rel=1e-12)


def test_alg37_design_rule_of_the_study():
    # D = 2*0.25*sqrt(3) = 0.8660254038 (the bound a designer states from (37)); K1 = 1.5 D = 1.2990381057;
    # rho_b = 0.5 (K1 - D) = 0.25 D = 0.2165063509
    p = Alg37Params(disturbance_bound=0.8660254037844386)
    assert p.K1 == pytest.approx(1.2990381057, rel=1e-9)
    assert p.rho_b == pytest.approx(0.2165063509, rel=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"k1_factor": 1}, r"k1_factor = 1: must be > 1 \(Algorithm 37's rule lambda_min\(K1\) > D\)"),
    ({"k1_factor": 0.9}, r"k1_factor = 0\.9: must be > 1"),
    ({"k1_factor": -1}, r"k1_factor = -1: expected a finite number > 0"),
    ({"rho_b_fraction": 0}, r"rho_b_fraction = 0: expected a number in \(0\.0, 1\.0\)"),
    ({"rho_b_fraction": 1.0}, r"rho_b_fraction = 1\.0: expected a number in \(0\.0, 1\.0\)"),
    ({"rho_b_fraction": 1.5}, r"rho_b_fraction = 1\.5: expected a number in \(0\.0, 1\.0\)"),
    ({"disturbance_bound": 0}, r"disturbance_bound = 0: expected a finite number > 0"),
    ({"K2": 0}, r"K2 = 0: expected a finite number > 0"),
    ({"eta": "9/7"}, r"eta = '9/7' = 1\.286: must lie strictly inside \(0\.5, 1\.0\)"),
    ({"switching": "sat"}, r"switching = 'sat': accepted values are 'tanh', 'sign'"),
])
def test_alg37_refusals(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Alg37Params(**kwargs)


def test_alg37_step_by_hand():
    p = Alg37Params(disturbance_bound=0.8, k1_factor=1.5, rho_b_fraction=0.5, K2=0.08, switching="sign")
    mem = SmcMemory(integral=np.array([[6.0, 0.0, 0.0]]), held=np.zeros((1, 3)), started=np.array([False]))
    out, new = registry.law("alg37").step(p, mem, XT, Q, DT)
    # S = xt - integral = (-3, 0, 4); ut = q^eta - K1 sign(S) - K2 S
    #   x: 1 + 1.2 + 0.24 = 2.44;  y: -1;  z: -1.2 - 0.32 = -1.52
    np.testing.assert_allclose(out.S, [[-3.0, 0.0, 4.0]])
    np.testing.assert_allclose(out.ideal, [[2.44, -1.0, -1.52]], rtol=1e-12)
    np.testing.assert_allclose(out.rho, [1.2], rtol=1e-12)
    np.testing.assert_array_equal(out.event, [True])               # first sample
    np.testing.assert_array_equal(out.applied, out.ideal)
    np.testing.assert_allclose(new.integral, [[6.01, -0.01, 0.0]], rtol=1e-12)
    np.testing.assert_array_equal(new.held, out.ideal)
    np.testing.assert_array_equal(new.started, [True])


def test_alg37_trigger_uses_rho_b():
    p = Alg37Params(disturbance_bound=0.8, k1_factor=1.5, rho_b_fraction=0.5, switching="sign")  # rho_b = 0.2
    ideal = np.array([[2.44, -1.0, -1.52]])
    for dy, fires in ((0.19, False), (0.21, True)):
        held = ideal + np.array([[0.0, dy, 0.0]])
        mem = SmcMemory(np.array([[6.0, 0.0, 0.0]]), held, np.array([True]))
        out, _ = registry.law("alg37").step(p, mem, XT, Q, DT)
        assert bool(out.event[0]) is fires
        np.testing.assert_array_equal(out.applied, out.ideal if fires else held)


def test_alg37_init():
    m = baselines.alg37_init(Alg37Params(), np.ones((4, 3)))
    np.testing.assert_array_equal(m.integral, np.zeros((4, 3)))
    np.testing.assert_array_equal(m.held, np.zeros((4, 3)))
    np.testing.assert_array_equal(m.started, [False] * 4)


# --- Algorithm 27 -------------------------------------------------------------------------------------

def test_alg27_threshold_factor():
    # beta = 1: (eps / n^0)^1 = eps, for every n
    for n in (1, 3, 7):
        assert Alg27Params(eps=0.35, beta=1.0).threshold_factor(n) == pytest.approx(0.35, rel=1e-15)
    # beta = 1/2, n = 3: (0.35 / 3^(1/4))^2 = 0.1225 / sqrt(3) = 0.0707254080
    assert Alg27Params(eps=0.35, beta=0.5).threshold_factor(3) == pytest.approx(0.0707254080, rel=1e-9)


def test_alg27_step_by_hand():
    p = Alg27Params(gamma=2.0, alpha="5/7", eps=0.5, beta=1.0)
    q = np.array([[128.0, -128.0, 0.0]])
    out, new = registry.law("alg27").step(p, baselines.alg27_init(p, XT), XT, q, DT)
    # q^(5/7) = (32, -32, 0); ut = gamma q^alpha = (64, -64, 0)
    np.testing.assert_allclose(out.ideal, [[64.0, -64.0, 0.0]], rtol=1e-12)
    np.testing.assert_array_equal(out.event, [True])
    np.testing.assert_allclose(out.applied, [[64.0, -64.0, 0.0]], rtol=1e-12)
    # the memory holds q^alpha (not gamma q^alpha)
    np.testing.assert_allclose(new.held, [[32.0, -32.0, 0.0]], rtol=1e-12)
    assert np.all(np.isnan(out.S))
    np.testing.assert_array_equal(out.rho, [0.0])


def test_alg27_threshold_by_hand():
    # threshold = eps |q|^(alpha/beta) = 0.5 (128 sqrt 2)^(5/7) = 0.5 * 32 * 2^(5/14) = 16 * 1.2808866898 = 20.494187
    p = Alg27Params(gamma=2.0, alpha="5/7", eps=0.5, beta=1.0)
    q = np.array([[128.0, -128.0, 0.0]])
    q_alpha = np.array([[32.0, -32.0, 0.0]])
    for dz, fires in ((20.4, False), (20.6, True)):
        held = q_alpha + np.array([[0.0, 0.0, dz]])
        out, new = registry.law("alg27").step(p, HoldMemory(held, np.array([True])), XT, q, DT)
        assert bool(out.event[0]) is fires
        np.testing.assert_allclose(out.e_norm, [dz], rtol=1e-12)
        np.testing.assert_allclose(out.applied, 2.0 * (q_alpha if fires else held), rtol=1e-12)


def test_alg27_trigger_is_inclusive():
    # alpha = 1/3, q = (8, 0, 0): q^alpha = (2, 0, 0); threshold = eps |q|^(1/3) = 0.5 * 2 = 1 exactly;
    # held = (3, 0, 0): |e| = 1 = threshold -> event (Algorithm 27 fires on >=)
    p = Alg27Params(gamma=1.0, alpha="1/3", eps=0.5, beta=1.0)
    q = np.array([[8.0, 0.0, 0.0]])
    out, _ = registry.law("alg27").step(p, HoldMemory(np.array([[3.0, 0.0, 0.0]]), np.array([True])), XT, q, DT)
    assert out.e_norm[0] == 1.0
    np.testing.assert_array_equal(out.event, [True])
    # the same held control with |e| = 0.5 < 1 is kept
    out, _ = registry.law("alg27").step(p, HoldMemory(np.array([[2.5, 0.0, 0.0]]), np.array([True])), XT, q, DT)
    np.testing.assert_array_equal(out.event, [False])
    np.testing.assert_array_equal(out.applied, [[2.5, 0.0, 0.0]])


@pytest.mark.parametrize("kwargs, match", [
    ({"beta": 0}, r"beta = 0: expected a number in \(0\.0, 1\.0\]"),
    ({"beta": 1.5}, r"beta = 1\.5: expected a number in \(0\.0, 1\.0\]"),
    ({"alpha": "9/7"}, r"alpha = '9/7' = 1\.286: must lie strictly inside \(0\.0, 1\.0\)"),
    ({"alpha": 0.5}, r"alpha = 0\.5: expected a ratio of positive odd integers"),
    ({"eps": 0}, r"eps = 0: expected a finite number > 0"),
    ({"gamma": -1}, r"gamma = -1: expected a finite number > 0"),
])
def test_alg27_refusals(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Alg27Params(**kwargs)


def test_alg27_accepts_alpha_below_one_half():
    assert Alg27Params(alpha="1/3").alpha_value == pytest.approx(1 / 3)
