"""The paper's two theorems, evaluated on a run.

Theorem 1 (17): the ultimate bound omega = sqrt( sum_j alpha_j K_j*^2 / (sigma - kappa) ),
sigma = 2 min_j { lambda_min(Lambda), alpha_j / 2 }, 0 < kappa < sigma. K_j* are the (unknown) ideal
gains of the proof; evaluated on a run we take the largest K_j(t) the run reached, the smallest
constant that the adaptation shows to be sufficient.

Theorem 2 (29): T_i >= tau_i / gamma_i. Our copy of gamma_i is garbled; its structure, rebuilt from
(30)-(35), bounds d|e_i|/dt on [t_k, t_k+1) by
    gamma_i = eta n^(3-2 eta) |Omega| |L+B| Q^(2 eta - 1)
              + (P n beta + |Lambda|) * Sdot_k                     (d/dt of rho tanh(beta S) and Lambda S)
              + Pdot sqrt(n) + Ddot                                (d/dt of rho with sign's norm, of dh)
    Sdot_k  = |q^eta(t_k)| + |rho(t_k) sw(S(t_k))| + |Lambda S(t_k)| + |dh(t_k)| + D_i + Q
where, as the proof says, P, Q, Pdot, Ddot, D_i bound |rho|, |q^eta|, |drho/dt|, |d dh/dt|, |d_i| over
the run (here: measured maxima of this follower's signals), and Sdot_k bounds |dS/dt| from (21) with
the values held at the event t_k. The bound per gap is tau_i / gamma_i(t_k).
"""

from __future__ import annotations

import numpy as np


def theorem1_omega(alpha: np.ndarray, K_star: np.ndarray, lambda_diag: np.ndarray,
                   kappa_fraction: float = 0.5) -> float:
    """omega of (17) with kappa = kappa_fraction * sigma."""
    alpha = np.asarray(alpha, dtype=float)
    sigma = 2 * min(float(np.min(lambda_diag)), float(np.min(alpha)) / 2)
    kappa = kappa_fraction * sigma
    return float(np.sqrt(np.sum(alpha * np.asarray(K_star, dtype=float) ** 2) / (sigma - kappa)))


def theorem2_gamma(*, eta: float, n: int, omega_norm: float, lpb_norm: float, beta: float,
                   lambda_norm: float, q_eta: np.ndarray, rho: np.ndarray, sw: np.ndarray,
                   S: np.ndarray, dh: np.ndarray, d: np.ndarray, lambda_diag: np.ndarray,
                   dt_s: float, events: np.ndarray) -> np.ndarray:
    """gamma_i(t_k) at each event of one follower, from its sampled signals (T, n) / (T,).

    Returns an array with one value per event (same order as np.flatnonzero(events)).
    """
    qn = np.linalg.norm(q_eta, axis=-1)
    Q = float(qn.max())
    P = float(np.max(np.abs(rho)))
    Pdot = float(np.max(np.abs(np.diff(rho)))) / dt_s if len(rho) > 1 else 0.0
    Ddot = float(np.max(np.linalg.norm(np.diff(dh, axis=0), axis=-1))) / dt_s if len(dh) > 1 else 0.0
    D = float(np.max(np.linalg.norm(d, axis=-1)))
    k = np.flatnonzero(events)
    sdot = (qn[k] + np.linalg.norm(rho[k, None] * sw[k], axis=-1)
            + np.linalg.norm(lambda_diag * S[k], axis=-1) + np.linalg.norm(dh[k], axis=-1) + D + Q)
    first = eta * n ** (3 - 2 * eta) * omega_norm * lpb_norm * Q ** (2 * eta - 1)
    return first + (P * n * beta + lambda_norm) * sdot + Pdot * np.sqrt(n) + Ddot


def inter_event_gaps(events: np.ndarray, dt_s: float) -> np.ndarray:
    """Gaps (s) between consecutive events of one follower, events a (T,) bool array."""
    idx = np.flatnonzero(events)
    return np.diff(idx) * dt_s
