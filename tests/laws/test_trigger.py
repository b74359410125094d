"""The shared event trigger with zero-order hold, (14)-(16)."""

import numpy as np

from etasmc_sitl.laws.trigger import zoh_trigger


def _ramp_run(rates, tau, steps, *, inclusive=False):
    """Ideal controls ramping along x at `rates` (per sample, one per follower) from 0; returns the
    event flags (steps, N) and the applied controls (steps, N, 3)."""
    n = len(rates)
    held = np.zeros((n, 3))
    started = np.zeros(n, dtype=bool)
    events, applied = [], []
    for k in range(steps):
        ideal = np.zeros((n, 3))
        ideal[:, 0] = k * np.asarray(rates)
        app, ev, e_norm = zoh_trigger(held, ideal, tau, started, inclusive=inclusive)
        np.testing.assert_array_equal(e_norm, np.abs(held[:, 0] - ideal[:, 0]))
        events.append(ev)
        applied.append(app)
        held, started = app, np.ones(n, dtype=bool)
    return np.array(events), np.array(applied)


def test_event_fires_exactly_when_e_crosses_tau():
    # Exact binary numbers: follower 1 ramps 1/64 per sample, follower 2 1/32; tau = 1/4.
    # Follower 1: first sample fires (k = 0); |e| = k/64 reaches 1/4 at k = 16 (equal: no event, the
    # test is strict), exceeds it at k = 17 -> event, held = 17/64; the next at 17 + 17 = 34.
    # Follower 2: |e| = k/32 equals 1/4 at k = 8, exceeds at k = 9; then 18, 27, 36.
    events, applied = _ramp_run([1 / 64, 1 / 32], 0.25, 40)
    assert np.flatnonzero(events[:, 0]).tolist() == [0, 17, 34]
    assert np.flatnonzero(events[:, 1]).tolist() == [0, 9, 18, 27, 36]


def test_applied_is_held_between_events():
    events, applied = _ramp_run([1 / 64, 1 / 32], 0.25, 40)
    for i in range(2):
        idx = np.flatnonzero(events[:, i])
        for start, stop in zip(idx, list(idx[1:]) + [40]):
            # constant from one event up to the sample before the next, equal to the ideal value at the event
            np.testing.assert_array_equal(applied[start:stop, i], np.broadcast_to(applied[start, i], (stop - start, 3)))
    np.testing.assert_array_equal(applied[17:34, 0, 0], 17 / 64)
    np.testing.assert_array_equal(applied[16, 0], [0.0, 0.0, 0.0])


def test_inclusive_trigger_fires_at_equality():
    # Algorithm 27's ">=": follower 1 fires at k = 16 (|e| = 1/4 exactly), then 32
    events, _ = _ramp_run([1 / 64], 0.25, 40, inclusive=True)
    assert np.flatnonzero(events[:, 0]).tolist() == [0, 16, 32]


def test_equality_in_three_dimensions():
    # e = (0.75, 1, 0): |e| = sqrt(0.5625 + 1) = 1.25 exactly
    held = np.array([[0.75, 1.0, 0.0]])
    ideal = np.zeros((1, 3))
    started = np.array([True])
    app, ev, e_norm = zoh_trigger(held, ideal, 1.25, started)
    assert e_norm[0] == 1.25 and not ev[0]
    np.testing.assert_array_equal(app, held)
    app, ev, _ = zoh_trigger(held, ideal, 1.25, started, inclusive=True)
    assert ev[0]
    np.testing.assert_array_equal(app, ideal)


def test_first_sample_always_fires_even_with_zero_error():
    held = np.zeros((2, 3))
    app, ev, e_norm = zoh_trigger(held, np.zeros((2, 3)), 0.35, np.array([False, True]))
    np.testing.assert_array_equal(ev, [True, False])
    np.testing.assert_array_equal(e_norm, [0.0, 0.0])


def test_per_follower_threshold_and_batch_shape():
    held = np.zeros((2, 3, 3))                 # batch of 2 scenarios, 3 followers
    ideal = np.zeros((2, 3, 3))
    ideal[..., 1] = [[0.1, 0.2, 0.3], [0.3, 0.2, 0.1]]
    threshold = np.array([[0.15, 0.15, 0.25], [0.25, 0.25, 0.25]])
    app, ev, _ = zoh_trigger(held, ideal, threshold, np.ones((2, 3), dtype=bool))
    np.testing.assert_array_equal(ev, [[False, True, True], [True, False, False]])
    np.testing.assert_array_equal(app[ev], ideal[ev])
    np.testing.assert_array_equal(app[~ev], held[~ev])
