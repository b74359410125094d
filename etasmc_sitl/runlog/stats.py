"""Table 1 statistics from sampled event flags and consensus errors: one implementation for every run
(numerical or SITL, in memory or read back from a run folder)."""

from __future__ import annotations

import numpy as np

TABLE1_COLUMNS = ["algorithm", "follower", "events", "max_inter_event_s", "min_inter_event_s",
                  "mean_consensus_error_m", "inter_event_bound_s", "broadcasts"]
# the start-up transient of the numerical study (the followers start 0.5-1.2 m off their slots): the
# smallest inter-event gap "after the transient" counts gaps that end after it, and figures shade it
TRANSIENT_S = 2.0
# the consensus error "after the start": its time mean from LATE_S on, beside the all-samples mean (Table 1's
# measure, which the start-up error from 0.5-1.2 m dominates)
LATE_S = 5.0


def follower_stats(event: np.ndarray, err_m: np.ndarray, t_s: np.ndarray, *, transient_s: float = TRANSIENT_S) -> dict:
    """Statistics of one follower. err_m is |xt_i(t)| per sample; its plain mean over the samples is the
    paper's "mean consensus error" (the samples are uniform in the numerical study)."""
    idx = np.flatnonzero(event)
    gaps = np.diff(t_s[idx])
    # gaps whose end lies after the transient, including the one that straddles it
    after = gaps[t_s[idx[1:]] > transient_s] if idx.size > 1 else gaps
    return {
        "events": int(idx.size),
        "max_inter_event_s": float(gaps.max()) if gaps.size else np.nan,
        "min_inter_event_s": float(gaps.min()) if gaps.size else np.nan,
        "mean_consensus_error_m": float(np.mean(err_m)),
        "max_consensus_error_m": float(np.max(err_m)),
        "min_inter_event_after_transient_s": float(after.min()) if after.size else np.nan,
        "mean_consensus_error_after_5s_m":      # from LATE_S on
            float(np.mean(err_m[t_s >= LATE_S - 1e-9])) if np.any(t_s >= LATE_S - 1e-9) else np.nan,
    }


def broadcast_stats(sent: np.ndarray, t_s: np.ndarray) -> dict:
    """One follower's messages to its neighbours (`RunRecord.broadcast`): how many, and the shortest and longest
    time between two (NaN with fewer than two)."""
    idx = np.flatnonzero(sent)
    gaps = np.diff(t_s[idx])
    return {"broadcasts": int(idx.size),
            "min_inter_broadcast_s": float(gaps.min()) if gaps.size else np.nan,
            "max_inter_broadcast_s": float(gaps.max()) if gaps.size else np.nan}


def pareto_front(events: np.ndarray, error: np.ndarray) -> np.ndarray:
    """True where no other point has both fewer-or-equal events and lower-or-equal error (one strictly)."""
    ev, er = np.asarray(events, float), np.asarray(error, float)
    dominated = ((ev[None, :] <= ev[:, None]) & (er[None, :] <= er[:, None])
                 & ((ev[None, :] < ev[:, None]) | (er[None, :] < er[:, None]))).any(axis=1)
    return ~dominated
