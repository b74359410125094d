"""Event-triggered broadcast of the followers' states: the paper's "future work" (issue 14).

The paper's laws read every neighbour's state at every sample: the event trigger (14)-(16) saves control
updates, not messages between the agents. With `mode = "event"` each follower i sends its relative state
xt_i to the followers that hear it only when its broadcast trigger fires, the rule of Seyboth, Dimarogonas
and Johansson (Automatica 49(1), 2013, "Event-based broadcasting for multi-agent average consensus",
trigger (8)):

    broadcast when  |xt_i(t) - xb_i| > c0 + c1 exp(-alpha t)      (and at t = 0)

xb_i being the state it sent last; its neighbours hold xb_i until the next one (no prediction). Follower i's
consensus term (7) then reads its own state and its neighbours' broadcasts:

    q_i = -(H_ii xt_i + sum_{j != i} H_ij xb_j),     H = Omega (L + B)

What is sent is the relative state xt_j = x_j - x0 + delta_j, not the position: every follower knows the
virtual leader's path x0(t) and its own offset, and at consensus xt_j stays near 0 while the formation moves,
so a moving leader costs no broadcasts.

Zeno: with c0 > 0 the inter-broadcast time of follower i is at least c0 / sup |dxt_i/dt| (the broadcast error
starts at 0 and grows no faster than xt_i moves, and the threshold is at least c0); with c0 = 0 Seyboth et
al. exclude it for average consensus of single integrators with 0 < alpha < lambda_2, which is not this
system (a leader, disturbances, a sliding-mode law): `docs/broadcast.md` says what is and is not kept of
the paper's Theorems 1 and 2. Pure numpy, like every law here.
"""

from __future__ import annotations

import numpy as np

COMMUNICATION_MODES = ("continuous", "event")


def threshold(c0_m: float, c1_m: float, alpha_1_s: float, t_s) -> np.ndarray | float:
    """The broadcast trigger's threshold c0 + c1 exp(-alpha t) (m) at t_s (a number or an array)."""
    return c0_m + c1_m * np.exp(-alpha_1_s * np.asarray(t_s, float))


def due(xt: np.ndarray, xb: np.ndarray, sent: np.ndarray, thr_m: float) -> np.ndarray:
    """Which followers broadcast now: (..., N) bool, xt and xb (..., N, n), `sent` (..., N) whether each has
    broadcast before (the first sample always does)."""
    err = np.sqrt(np.sum((xt - xb) ** 2, axis=-1))
    return (err > thr_m) | ~sent


def heard_consensus_term(coupling: np.ndarray, xt: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """q of (7) with the neighbours' broadcasts: -(diag(H) xt + (H - diag(H)) xb), xt and xb (..., N, n),
    H (N, N). With xb = xt it is `graph.consensus_term`."""
    diag = np.diagonal(coupling)[..., None]
    off = coupling - np.diag(np.diagonal(coupling))
    return -(diag * xt + np.matmul(off, xb))


def listened(adjacency: np.ndarray) -> np.ndarray:
    """(N,) bool: follower j is heard by some follower (a_ij > 0 for some i). One no one hears sends nothing:
    its broadcasts are not counted, and in continuous mode it sends no message either."""
    return np.any(np.asarray(adjacency) > 0, axis=0)
