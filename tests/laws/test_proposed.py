"""The proposed law by hand: surface (8), rho (10), adaptive gains (11), observer (4)-(5), ideal control (13),
the event trigger with ZOH (14)-(16), and the configuration checks (condition (6)).

The hand example (one follower, n = 3, dt = 0.01, the paper's gains unless said):
    xt = (3, 0, 4)  -> |xt| = 5
    integral of q^eta so far = (6, 0, 0)  -> S = xt - integral = (-3, 0, 4), |S| = 5, sign(S) = (-1, 0, 1)
    q = (1, -1, 0)  -> q^(5/7) = (1, -1, 0)
    K = K(0) = (0.25, 0.05, 0.01); dh = (0.1, 0.2, -0.1)
    observer: xh = (6, 4, 4) -> E = xh - xt = (3, 4, 0), |E| = 5;  G = 4 -> sqrt(G) = 2
"""

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import proposed, registry
from etasmc_sitl.laws.proposed import ProposedMemory, ProposedParams, check_observer_gains

DT = 0.01
XT = np.array([[3.0, 0.0, 4.0]])
Q = np.array([[1.0, -1.0, 0.0]])


def hand_memory(**overrides) -> ProposedMemory:
    m = ProposedMemory(
        integral=np.array([[6.0, 0.0, 0.0]]),
        K=np.array([[0.25, 0.05, 0.01]]),
        xh=np.array([[6.0, 4.0, 4.0]]),
        dh=np.array([[0.1, 0.2, -0.1]]),
        G=np.array([4.0]),
        held=np.zeros((1, 3)),
        started=np.array([False]),
        vm=np.zeros((1, 3)),
        vc=np.zeros((1, 3)),
    )
    return m._replace(**overrides)


SIGN = ProposedParams(switching="sign", observer_eps=1e-12)


def test_surface_rho_and_ideal_control_by_hand():
    out, _ = registry.law("proposed").step(SIGN, hand_memory(), XT, Q, DT)
    # (8): S = xt - integral = (-3, 0, 4)
    np.testing.assert_allclose(out.S, [[-3.0, 0.0, 4.0]])
    # (10): rho = K0 + K1 |xt| + K2 |xt|^2 + tau = 0.25 + 0.05*5 + 0.01*25 + 0.35 = 1.1
    np.testing.assert_allclose(out.rho, [1.1], rtol=1e-12)
    # (13): ut = q^eta - rho sign(S) - Lambda S - dh
    #   x: 1 - 1.1*(-1) - 0.08*(-3) - 0.1 = 2.24
    #   y: -1 - 1.1*0 - 0.08*0 - 0.2   = -1.2
    #   z: 0 - 1.1*1 - 0.08*4 + 0.1     = -1.32
    np.testing.assert_allclose(out.ideal, [[2.24, -1.2, -1.32]], rtol=1e-12)


def test_ideal_control_with_tanh_by_hand():
    params = ProposedParams(switching="tanh", beta=0.5, observer_eps=1e-12)
    out, _ = registry.law("proposed").step(params, hand_memory(), XT, Q, DT)
    # tanh(0.5 S) = (tanh(-1.5), 0, tanh(2)) = (-0.9051482536, 0, 0.9640275801)
    #   x: 1 + 1.1*0.9051482536 + 0.24 - 0.1 = 2.1356630790
    #   z: -1.1*0.9640275801 - 0.32 + 0.1    = -1.2804303381
    np.testing.assert_allclose(out.ideal, [[2.1356630790, -1.2, -1.2804303381]], rtol=1e-9)


def test_per_axis_lambda():
    params = ProposedParams(switching="sign", Lambda=[0.08, 0.1, 0.2], observer_eps=1e-12)
    out, _ = registry.law("proposed").step(params, hand_memory(), XT, Q, DT)
    # z: 0 - 1.1*1 - 0.2*4 + 0.1 = -1.8; x as before (Lambda_x = 0.08)
    np.testing.assert_allclose(out.ideal, [[2.24, -1.2, -1.8]], rtol=1e-12)


def test_first_sample_fires_and_applies_the_ideal_control():
    out, new = registry.law("proposed").step(SIGN, hand_memory(), XT, Q, DT)
    np.testing.assert_array_equal(out.event, [True])
    np.testing.assert_array_equal(out.applied, out.ideal)
    # e_norm = |held - ideal| = |(2.24, -1.2, -1.32)| = sqrt(5.0176 + 1.44 + 1.7424) = sqrt(8.2)
    np.testing.assert_allclose(out.e_norm, [np.sqrt(8.2)], rtol=1e-12)
    np.testing.assert_array_equal(new.held, out.ideal)
    np.testing.assert_array_equal(new.started, [True])


def test_adaptive_gains_one_euler_step_by_hand():
    _, new = registry.law("proposed").step(SIGN, hand_memory(), XT, Q, DT)
    # (11): dK_j/dt = |S| |xt|^j - alpha_j K_j = 5*(1, 5, 25) - 0.1*(0.25, 0.05, 0.01) = (4.975, 24.995, 124.999)
    # K + dt dK = (0.25 + 0.04975, 0.05 + 0.24995, 0.01 + 1.24999)
    np.testing.assert_allclose(new.K, [[0.29975, 0.29995, 1.25999]], rtol=1e-12)


def test_surface_integral_one_euler_step_by_hand():
    _, new = registry.law("proposed").step(SIGN, hand_memory(), XT, Q, DT)
    # integral + dt q^eta = (6, 0, 0) + 0.01*(1, -1, 0): the continuously evaluated q, not the held control
    np.testing.assert_allclose(new.integral, [[6.01, -0.01, 0.0]], rtol=1e-12)


def test_observer_derivatives_by_hand():
    xt = np.array([[1.0, -1.0, 2.0]])
    xh = np.array([[4.0, 3.0, 2.0]])          # E = (3, 4, 0), |E| = 5
    dh = np.array([[0.1, -0.2, 0.3]])
    ut = np.array([[1.0, 0.0, -1.0]])
    G = np.array([4.0])                        # k1 = 0.3*2 = 0.6, k2 = 0.3*4 = 1.2, k3 = 0.5*4 = 2, k4 = 0.5*16 = 8
    dxh, ddh, dG = proposed.observer_derivatives(SIGN, xh, dh, G, xt, ut)
    # dxh = -k1 E/|E|^(1/2) - k2 E + dh + ut; E/sqrt(5) = (1.3416407865, 1.7888543820, 0)
    #   x: -0.6*1.3416407865 - 3.6 + 0.1 + 1 = -3.3049844719
    #   y: -0.6*1.7888543820 - 4.8 - 0.2 + 0 = -6.0733126292
    #   z: 0 - 0 + 0.3 - 1                   = -0.7
    np.testing.assert_allclose(dxh, [[-3.3049844719, -6.0733126292, -0.7]], rtol=1e-9)
    # ddh = -k3 E/|E| - k4 E = -2*(0.6, 0.8, 0) - 8*(3, 4, 0) = (-25.2, -33.6, 0)
    np.testing.assert_allclose(ddh, [[-25.2, -33.6, 0.0]], rtol=1e-9)
    # dG = |E| - alpha_g G = 5 - 0.1*4 = 4.6
    np.testing.assert_allclose(dG, [4.6], rtol=1e-12)


def test_observer_step_memory_update_by_hand():
    out, new = registry.law("proposed").step(SIGN, hand_memory(), XT, Q, DT)
    # the observer is driven by the applied control (2.24, -1.2, -1.32) (first sample: = ideal)
    # dxh = -0.6 E/sqrt(5) - 1.2 E + dh + applied, E = (3, 4, 0)
    #   x: -0.8049844719 - 3.6 + 0.1 + 2.24 = -2.0649844719
    #   y: -1.0733126292 - 4.8 + 0.2 - 1.2 = -6.8733126292
    #   z: 0 - 0 - 0.1 - 1.32              = -1.42
    # xh + dt dxh = (6 - 0.020649844719, 4 - 0.068733126292, 4 - 0.0142)
    np.testing.assert_allclose(new.xh, [[5.979350155281, 3.931266873708, 3.9858]], rtol=1e-11)
    # dh + dt ddh = (0.1 - 0.252, 0.2 - 0.336, -0.1 + 0)
    np.testing.assert_allclose(new.dh, [[-0.152, -0.136, -0.1]], rtol=1e-11)
    # G + dt dG = 4 + 0.01*4.6
    np.testing.assert_allclose(new.G, [4.046], rtol=1e-12)


def test_observer_is_driven_by_the_held_control_not_the_ideal_one():
    held = np.array([[2.24, -1.2, -1.32 + 0.3]])   # |held - ideal| = 0.3 < tau: no event
    out, new = registry.law("proposed").step(SIGN, hand_memory(held=held, started=np.array([True])), XT, Q, DT)
    np.testing.assert_array_equal(out.event, [False])
    np.testing.assert_array_equal(out.applied, held)
    # z of dxh: -0.1 + (-1.02) = -1.12 -> xh_z = 4 - 0.0112
    np.testing.assert_allclose(new.xh[0, 2], 3.9888, rtol=1e-12)
    np.testing.assert_array_equal(new.held, held)


def test_observer_guard_at_zero_error():
    xt = np.array([[1.0, 2.0, 3.0]])
    dxh, ddh, dG = proposed.observer_derivatives(ProposedParams(), xt.copy(), np.array([[0.5, 0.0, 0.0]]),
                                                 np.array([0.25]), xt, np.array([[0.0, 1.0, 0.0]]))
    # E = 0: no NaN, dxh = dh + ut, ddh = 0, dG = -alpha_g G = -0.025
    np.testing.assert_array_equal(dxh, [[0.5, 1.0, 0.0]])
    np.testing.assert_array_equal(ddh, [[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(dG, [-0.025])


def test_held_between_events_and_event_above_tau():
    # after the first event, held = ideal; offsets of the held control decide the next event
    ideal = np.array([[2.24, -1.2, -1.32]])
    started = np.array([True])
    for offset, fires in (((0.0, 0.2, 0.0), False), ((0.0, 0.34, 0.0), False), ((0.0, 0.36, 0.0), True),
                          ((0.3, 0.3, 0.0), True)):   # |(0.3, 0.3, 0)| = 0.424 > 0.35
        held = ideal + np.array([offset])
        out, new = registry.law("proposed").step(SIGN, hand_memory(held=held, started=started), XT, Q, DT)
        assert bool(out.event[0]) is fires, offset
        np.testing.assert_allclose(out.e_norm, [np.linalg.norm(offset)], rtol=1e-9)
        np.testing.assert_allclose(out.ideal, ideal, rtol=1e-12)
        np.testing.assert_array_equal(out.applied, out.ideal if fires else held)
        np.testing.assert_array_equal(new.held, out.applied)


def test_followers_are_independent_rows():
    # three followers stacked = three one-follower steps
    rng = np.random.default_rng(7)
    xt = rng.normal(size=(3, 3))
    q = rng.normal(size=(3, 3))
    mem = proposed.init_memory(SIGN, xt)._replace(dh=rng.normal(size=(3, 3)), xh=xt + rng.normal(size=(3, 3)))
    out, new = registry.law("proposed").step(SIGN, mem, xt, q, DT)
    for i in range(3):
        row = ProposedMemory(*(f[i:i + 1] for f in mem))
        o, m = registry.law("proposed").step(SIGN, row, xt[i:i + 1], q[i:i + 1], DT)
        for a, b in zip(o, out):
            np.testing.assert_allclose(a[0], b[i], rtol=1e-13)
        for a, b in zip(m, new):
            np.testing.assert_allclose(a[0], b[i], rtol=1e-13)


def test_init_memory():
    p = ProposedParams()
    xt0 = np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]])
    m = proposed.init_memory(p, xt0)
    np.testing.assert_array_equal(m.integral, np.zeros((2, 3)))   # S(0) = xt(0)
    np.testing.assert_array_equal(m.K, [[0.25, 0.05, 0.01]] * 2)
    np.testing.assert_array_equal(m.xh, xt0)
    assert not np.shares_memory(m.xh, xt0)
    np.testing.assert_array_equal(m.dh, np.zeros((2, 3)))
    np.testing.assert_array_equal(m.G, [0.25, 0.25])
    np.testing.assert_array_equal(m.held, np.zeros((2, 3)))
    np.testing.assert_array_equal(m.started, [False, False])
    batch = proposed.init_memory(p, np.zeros((4, 2, 3)))             # a batch of 4 scenarios
    assert batch.K.shape == (4, 2, 3) and batch.G.shape == (4, 2) and batch.started.shape == (4, 2)


def test_switch():
    s = np.array([-0.1, 0.0, 0.05])
    np.testing.assert_array_equal(proposed.switch(s, "sign", 10.0), [-1.0, 0.0, 1.0])
    # tanh(10 s) = (tanh(-1), 0, tanh(0.5)) = (-0.7615941560, 0, 0.4621171573)
    np.testing.assert_allclose(proposed.switch(s, "tanh", 10.0), [-0.7615941560, 0.0, 0.4621171573], rtol=1e-9)


def test_params_resolve_eta_and_lambda():
    p = ProposedParams(eta="7/9", Lambda=[0.1, 0.2, 0.3])
    assert p.eta_value == pytest.approx(7 / 9)
    np.testing.assert_array_equal(p.lambda_diag, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(ProposedParams().lambda_diag, [0.08])


def test_condition_6_refusal_names_both_sides():
    # c1 = c2 = 1, c3 = c4 = 0.5: 9*1*1 + 8*1*0.5 = 13 vs 4*0.5*0.5 = 1
    with pytest.raises(ConfigError, match=r"observer gains c1=1, c2=1, c3=0\.5, c4=0\.5 break condition \(6\): "
                                          r"9 c1\^2 c2\^2 \+ 8 c2\^2 c3 = 13 must be < 4 c3 c4 = 1$"):
        check_observer_gains(1, 1, 0.5, 0.5)
    with pytest.raises(ConfigError, match=r"break condition \(6\)"):
        ProposedParams(c1=1.0, c2=1.0)


def test_condition_6_is_strict():
    # c1 = 2, c2 = 0.5, c3 = 1, c4 = 2.75: 9*4*0.25 + 8*0.25*1 = 11 = 4*1*2.75: equality is refused
    with pytest.raises(ConfigError, match=r"= 11 must be < 4 c3 c4 = 11"):
        check_observer_gains(2.0, 0.5, 1.0, 2.75)
    check_observer_gains(2.0, 0.5, 1.0, 2.76)   # just inside
    check_observer_gains(0.3, 0.3, 0.5, 0.5)    # the paper's: 0.0729 + 0.36 = 0.4329 < 1


@pytest.mark.parametrize("kwargs, match", [
    ({"tau": 0}, r"tau = 0: expected a finite number > 0"),
    ({"tau": float("inf")}, r"tau = inf: expected a finite number > 0"),
    ({"c1": -1}, r"c1 = -1: expected a finite number > 0"),
    ({"G_init": 0.0}, r"G_init = 0\.0: expected a finite number > 0"),
    ({"beta": -2.0}, r"beta = -2\.0: expected a finite number > 0"),
    ({"mu": "fast"}, r"mu = 'fast': expected a number"),
    ({"Lambda": -0.08}, r"Lambda = -0\.08: every entry must be > 0"),
    ({"alpha": [0.1, 0.1]}, r"alpha: shape \(2,\) given, expected \(3\)"),
    ({"K_init": [0.25, 0.0, 0.01]}, r"K_init = \[0\.25, 0\.0, 0\.01\]: every entry must be > 0"),
    ({"eta": "4/7"}, r"eta = '4/7': numerator and denominator must both be positive odd integers"),
    ({"switching": "sat"}, r"switching = 'sat': accepted values are 'tanh', 'sign'"),
])
def test_params_refusals(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ProposedParams(**kwargs)


def test_batch_of_scenarios_equals_one_at_a_time():
    # the law is vectorized over a leading batch axis: (B, N, n) = B separate (N, n) steps
    rng = np.random.default_rng(11)
    xt = rng.normal(size=(4, 3, 3))
    q = rng.normal(size=(4, 3, 3))
    params = ProposedParams(Lambda=[0.08, 0.1, 0.2])
    mem = proposed.init_memory(params, xt)._replace(dh=rng.normal(size=(4, 3, 3)), xh=xt + rng.normal(size=(4, 3, 3)),
                                                    held=rng.normal(size=(4, 3, 3)),
                                                    started=rng.integers(0, 2, size=(4, 3)).astype(bool))
    out, new = registry.law("proposed").step(params, mem, xt, q, DT)
    for b in range(4):
        o, m = registry.law("proposed").step(params, ProposedMemory(*(f[b] for f in mem)), xt[b], q[b], DT)
        for x, y in zip(o, out):
            np.testing.assert_allclose(x, y[b], rtol=1e-13)
        for x, y in zip(m, new):
            np.testing.assert_allclose(x, y[b], rtol=1e-13)


def test_observer_variants_are_named_and_checked():
    assert ProposedParams().observer == "paper" and ProposedParams().gain_floor == 0.0
    assert ProposedParams(observer="floor", G_floor=3.0).gain_floor == 3.0
    assert ProposedParams(observer="off").kernel_values()["observer_on"] == 0.0
    with pytest.raises(ConfigError, match="observer = 'kalman'"):
        ProposedParams(observer="kalman")
    with pytest.raises(ConfigError, match="G_floor"):
        ProposedParams(observer="floor", G_floor=0.0)


def test_the_floor_raises_the_gains_not_G():
    """With observer = "floor" the gains k1..k4 use max(G, G_floor); G itself adapts by (5) as printed."""
    zero = np.zeros((1, 3))
    xt = np.array([[-0.1, 0.0, 0.0]])                 # E = xh - xt = (0.1, 0, 0)
    G = np.array([0.5])
    _, ddh_p, dG_p = proposed.observer_derivatives(ProposedParams(), zero, zero, G, xt, zero)
    _, ddh_f, dG_f = proposed.observer_derivatives(ProposedParams(observer="floor", G_floor=2.0), zero, zero, G, xt,
                                                   zero)
    np.testing.assert_allclose(dG_p, dG_f)                          # G's own law unchanged
    # ddh = -k3 E/|E| - k4 E with k3 = c3 G, k4 = c4 G^2: every term at least 4 times larger with G = 2
    assert abs(ddh_f[0, 0]) > 4 * abs(ddh_p[0, 0])
