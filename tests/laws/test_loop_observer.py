"""The flight observer variant `observer = "loop"`: on a plant whose velocity follows the command through a
first-order lag, it estimates the disturbance alone, where the paper's observer also reads the lag."""

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import proposed
from etasmc_sitl.laws.proposed import ProposedParams

T_LOOP = 0.4     # s, the plant's velocity loop
DT = 0.01


def _fly(observer: str, *, dead_s: float = 0.0, loop_delay_s: float = 0.0,
         seconds: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """One follower: v' = (u - v)/T (the closed velocity loop, after a true dead time `dead_s`), x' = v + d (d
    constant); the command u is a sinusoid (as a law's command moves), the leader still. The observer's model
    has the loop's T ("loop") and `loop_delay_s` (a lag standing in for the dead time). Returns (t, dh - d)."""
    loop = observer == "loop"
    params = ProposedParams(observer=observer, loop_tau_s=T_LOOP if loop else 0.0,
                            loop_delay_s=loop_delay_s if loop else 0.0, G_floor=2.0)
    d = np.array([[0.3, -0.2, 0.1]])
    x, v = np.zeros((1, 3)), np.zeros((1, 3))
    mem = proposed.init_memory(params, x)
    q = np.zeros((1, 3))
    sent = [np.zeros((1, 3))] * round(dead_s / DT)      # the commands on their way through the dead time
    ts, dhs = [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        u = np.array([[0.8 * np.sin(1.3 * t), 0.5 * np.cos(0.7 * t), 0.2 * np.sin(2.1 * t)]])
        out = proposed.decide(params, mem, x, q)
        mem = proposed.advance(params, mem, x, q, out, DT, input_applied=u, leader_velocity=np.zeros(3))
        sent.append(u)
        v = v + (sent.pop(0) - v) * (1 - np.exp(-DT / T_LOOP))
        x = x + (v + d) * DT
        ts.append(t)
        dhs.append(mem.dh[0].copy())
    return np.array(ts), np.array(dhs) - d[0]


def test_the_loop_observer_estimates_the_disturbance_not_the_lag():
    t, err_loop = _fly("loop")
    _, err_paper = _fly("paper")
    late = t > 40.0
    loop_rms = np.sqrt(np.mean(np.sum(err_loop[late] ** 2, axis=1)))
    paper_rms = np.sqrt(np.mean(np.sum(err_paper[late] ** 2, axis=1)))
    # the paper's model x' = u + d sees d + (v - u): the loop's lag (|v - u| ~ 0.3 m/s here) in its estimate
    assert loop_rms < 0.05, loop_rms
    assert paper_rms > 3 * loop_rms, (paper_rms, loop_rms)


def test_loop_needs_its_time_constant():
    with pytest.raises(ConfigError, match="observer = 'loop' needs loop_tau_s > 0"):
        ProposedParams(observer="loop")
    with pytest.raises(ConfigError, match="loop_tau_s = -1"):
        ProposedParams(loop_tau_s=-1.0)


def test_the_numerical_study_refuses_the_loop_observer():
    import dataclasses
    from pathlib import Path

    from etasmc_sitl.numerics.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml")
    with pytest.raises(ConfigError, match="single integrators"):
        dataclasses.replace(sc, proposed=dataclasses.replace(sc.proposed, observer="loop", loop_tau_s=0.4))


def test_the_loop_models_dead_time_keeps_it_out_of_the_estimate():
    t, err_delay = _fly("loop", dead_s=0.15, loop_delay_s=0.15)
    _, err_none = _fly("loop", dead_s=0.15)
    late = t > 40.0
    rms_delay = np.sqrt(np.mean(np.sum(err_delay[late] ** 2, axis=1)))
    rms_none = np.sqrt(np.mean(np.sum(err_none[late] ** 2, axis=1)))
    assert rms_delay < 0.5 * rms_none, (rms_delay, rms_none)
    # no dead time modelled on an axis: the command goes straight to its lag
    params = ProposedParams(observer="loop", loop_tau_s=[T_LOOP, T_LOOP, 0.2], loop_delay_s=[0.1, 0.1, 0.0])
    mem = proposed.init_memory(params, np.zeros((1, 3)))
    out = proposed.decide(params, mem, np.zeros((1, 3)), np.zeros((1, 3)))
    mem = proposed.advance(params, mem, np.zeros((1, 3)), np.zeros((1, 3)), out, DT, input_applied=np.ones((1, 3)))
    np.testing.assert_allclose(mem.vc[0], [1 - np.exp(-DT / 0.1)] * 2 + [1.0])
    np.testing.assert_allclose(mem.vm[0, 2], 1 - np.exp(-DT / 0.2))       # the faster vertical loop
    for bad in (-0.1, [0.1, 0.1], [0.1, np.nan, 0.1]):
        with pytest.raises(ConfigError, match="loop_delay_s = .*: expected a dead time >= 0 s, one number or three"):
            ProposedParams(loop_delay_s=bad)
