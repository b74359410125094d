"""Theorem 1's ultimate bound (17) and Theorem 2's inter-event bound, by hand."""

import numpy as np
import pytest

from etasmc_sitl.laws.bounds import inter_event_gaps, theorem1_omega, theorem2_gamma


def test_theorem1_omega_by_hand():
    alpha = np.array([0.1, 0.1, 0.1])
    K_star = np.array([1.0, 2.0, 2.0])
    # sigma = 2 min(lambda_min, alpha_j/2) = 2 min(0.08, 0.05) = 0.1; kappa = sigma/2 = 0.05
    # sum alpha_j K_j^2 = 0.1 (1 + 4 + 4) = 0.9; omega = sqrt(0.9 / 0.05) = sqrt(18) = 4.2426406871
    assert theorem1_omega(alpha, K_star, np.array([0.08])) == pytest.approx(4.2426406871, rel=1e-10)
    # kappa = sigma/4 = 0.025: sqrt(0.9 / 0.075) = sqrt(12) = 3.4641016151
    assert theorem1_omega(alpha, K_star, np.array([0.08]), kappa_fraction=0.25) == pytest.approx(3.4641016151,
                                                                                              rel=1e-10)
    # Lambda limits: lambda_min = 0.02 -> sigma = 0.04, kappa = 0.02: sqrt(0.9 / 0.02) = sqrt(45) = 6.7082039325
    assert theorem1_omega(alpha, K_star, np.array([0.3, 0.02, 0.5])) == pytest.approx(6.7082039325, rel=1e-10)


def _signals(rho):
    """Three samples of one follower; everything constant except rho."""
    T = len(rho)
    return dict(
        q_eta=np.tile([0.6, 0.8, 0.0], (T, 1)),       # |q^eta| = 1 -> Q = 1
        rho=np.array(rho, dtype=float),
        sw=np.tile([1.0, 0.0, 0.0], (T, 1)),
        S=np.tile([0.0, 0.0, 1.0], (T, 1)),            # |Lambda S| = 0.08
        dh=np.tile([0.0, 0.0, 0.5], (T, 1)),           # |dh| = 0.5, Ddot = 0
        d=np.tile([0.3, 0.4, 0.0], (T, 1)),            # D = 0.5
    )


COMMON = dict(eta=0.5, n=3, omega_norm=0.05, lpb_norm=2.0, beta=10.0, lambda_norm=0.08,
              lambda_diag=np.array([0.08]), dt_s=0.1)


def test_theorem2_gamma_by_hand_constant_signals():
    # first term: eta n^(3 - 2 eta) |Omega| |L+B| Q^(2 eta - 1) = 0.5 * 3^2 * 0.05 * 2 * 1 = 0.45
    # Sdot_k = |q^eta| + |rho sw| + |Lambda S| + |dh| + D + Q = 1 + 2 + 0.08 + 0.5 + 0.5 + 1 = 5.08
    # (P n beta + |Lambda|) = 2*3*10 + 0.08 = 60.08; Pdot = Ddot = 0
    # gamma = 0.45 + 60.08 * 5.08 = 305.6564
    g = theorem2_gamma(**COMMON, **_signals([2.0, 2.0, 2.0]), events=np.array([True, False, True]))
    np.testing.assert_allclose(g, [305.6564, 305.6564], rtol=1e-12)


def test_theorem2_gamma_by_hand_varying_rho():
    # rho = (2, 2.5, 2), dt = 0.1: P = 2.5, Pdot = 0.5/0.1 = 5 -> Pdot sqrt(3) = 8.6602540378
    # (P n beta + |Lambda|) = 75.08
    # event at k=0: Sdot = 1 + 2 + 0.08 + 0.5 + 0.5 + 1 = 5.08 -> 0.45 + 75.08*5.08 + 8.6602540378 = 390.5166540378
    # event at k=1: Sdot = 5.58                               -> 0.45 + 75.08*5.58 + 8.6602540378 = 428.0566540378
    g = theorem2_gamma(**COMMON, **_signals([2.0, 2.5, 2.0]), events=np.array([True, True, False]))
    np.testing.assert_allclose(g, [390.5166540378, 428.0566540378], rtol=1e-12)


def test_inter_event_gaps():
    ev = np.array([True, False, False, True, True, False, True])
    # events at samples 0, 3, 4, 6; dt = 0.5 -> gaps 1.5, 0.5, 1.0
    np.testing.assert_allclose(inter_event_gaps(ev, 0.5), [1.5, 0.5, 1.0])
    assert inter_event_gaps(np.array([False, True, False]), 0.5).size == 0
