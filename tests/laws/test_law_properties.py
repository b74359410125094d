"""Properties of the laws (Hypothesis): relabelling followers permutes the outputs; zero disagreement and
zero disturbance give zero command; the applied control changes only at events."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from etasmc_sitl.laws import baselines, proposed, registry
from etasmc_sitl.laws.baselines import Alg27Params, Alg37Params, HoldMemory, SmcMemory
from etasmc_sitl.laws.graph import Graph, consensus_term, consensus_term_sparse
from etasmc_sitl.laws.proposed import ProposedMemory, ProposedParams
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import load_scenario

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
DT = 0.001
PROPERTY = settings(deadline=None, max_examples=60)

weights = st.floats(0.1, 3.0, allow_nan=False)
values = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


@st.composite
def graphs(draw, max_n=6):
    """A random directed graph with a spanning tree rooted at the leader, plus extra random edges."""
    n = draw(st.integers(1, max_n))
    order = draw(st.permutations(range(n)))
    a = np.zeros((n, n))
    b = np.zeros(n)
    b[order[0]] = draw(weights)
    for k in range(1, n):
        a[order[k], order[draw(st.integers(0, k - 1))]] = draw(weights)
    for i, j in draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=2 * n)):
        if i != j:
            a[i, j] = draw(weights)
    for i in draw(st.lists(st.integers(0, n - 1), max_size=n)):
        b[i] = draw(weights)
    return Graph(a, b)


@st.composite
def relabelled(draw):
    g = draw(graphs())
    n = g.n_followers
    perm = np.array(draw(st.permutations(range(n))), dtype=int)
    xt = draw(arrays(float, (n, 3), elements=values))
    # new follower k is old follower perm[k]
    h = Graph(g.adjacency[np.ix_(perm, perm)], g.leader[perm])
    return g, h, perm, xt


@PROPERTY
@given(relabelled(), st.floats(0.01, 1.0))
def test_relabelling_followers_permutes_q(case, mu):
    g, h, perm, xt = case
    q = consensus_term(g.coupling(mu), xt)
    np.testing.assert_allclose(consensus_term(h.coupling(mu), xt[perm]), q[perm], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(consensus_term_sparse(h, mu, xt[perm]), q[perm], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(h.n_neighbours, g.n_neighbours[perm])


def _permute(nt, perm):
    return type(nt)(*(np.asarray(f)[perm] for f in nt))


def _assert_same(a, b):
    for name, x, y in zip(type(a)._fields, a, b):
        np.testing.assert_array_equal(x, y, err_msg=name)


@st.composite
def law_inputs(draw):
    """(graph, xt, q, permutation, random proposed / alg37 / alg27 memories)."""
    g, h, perm, xt = draw(relabelled())
    n = g.n_followers
    vec = arrays(float, (n, 3), elements=values)
    pos = arrays(float, (n,), elements=st.floats(0.01, 5.0))
    started = draw(arrays(bool, (n,)))
    mem_p = ProposedMemory(integral=draw(vec), K=draw(arrays(float, (n, 3), elements=st.floats(0.01, 5.0))),
                           xh=draw(vec), dh=draw(vec), G=draw(pos), held=draw(vec), started=started, vm=draw(vec),
                           vc=draw(vec))
    mem_37 = SmcMemory(draw(vec), draw(vec), started)
    mem_27 = HoldMemory(draw(vec), started)
    return g, perm, xt, mem_p, mem_37, mem_27


LAWS = {
    "proposed": (ProposedParams(), registry.law("proposed").step),
    "proposed-sign": (ProposedParams(switching="sign"), registry.law("proposed").step),
    "alg37": (Alg37Params(), registry.law("alg37").step),
    "alg27": (Alg27Params(), registry.law("alg27").step),
}


@pytest.mark.parametrize("law", LAWS)
@PROPERTY
@given(law_inputs())
def test_relabelling_followers_permutes_every_law_output(law, case):
    g, perm, xt, mem_p, mem_37, mem_27 = case
    params, step = LAWS[law]
    memory = {"proposed": mem_p, "proposed-sign": mem_p, "alg37": mem_37, "alg27": mem_27}[law]
    q = consensus_term(g.coupling(params.mu), xt)
    out, new = step(params, memory, xt, q, DT)
    out_p, new_p = step(params, _permute(memory, perm), xt[perm], q[perm], DT)
    _assert_same(out_p, _permute(out, perm))
    _assert_same(new_p, _permute(new, perm))


proposed_params = st.builds(
    ProposedParams,
    tau=st.floats(0.01, 2.0),
    Lambda=st.floats(0.01, 1.0),
    K_init=st.lists(st.floats(0.01, 5.0), min_size=3, max_size=3),
    switching=st.sampled_from(["tanh", "sign"]),
    beta=st.floats(0.5, 100.0),
    eta=st.sampled_from(["5/7", "7/9", "3/5", "9/11"]),
)
alg37_params = st.builds(
    Alg37Params,
    disturbance_bound=st.floats(0.01, 3.0),
    k1_factor=st.floats(1.01, 5.0),
    rho_b_fraction=st.floats(0.01, 0.99),
    K2=st.floats(0.01, 1.0),
    switching=st.sampled_from(["tanh", "sign"]),
)
alg27_params = st.builds(Alg27Params, gamma=st.floats(0.1, 5.0), eps=st.floats(0.01, 1.0),
                         beta=st.floats(0.1, 1.0), alpha=st.sampled_from(["5/7", "1/3", "3/5"]))


def _zero_run(params, init, step, g, steps=20):
    """xt = 0 everywhere (zero disagreement) and no disturbance: every command is exactly zero."""
    n = g.n_followers
    xt = np.zeros((n, 3))
    memory = init(xt)
    H = g.coupling(params.mu)
    for k in range(steps):
        q = consensus_term(H, xt)
        out, memory = step(params, memory, xt, q, DT)
        np.testing.assert_array_equal(out.ideal, np.zeros((n, 3)))
        np.testing.assert_array_equal(out.applied, np.zeros((n, 3)))
        if k == 0:
            assert out.event.all()          # the first sample fires, and applies the zero ideal control
        else:
            assert not out.event.any()
        xt = xt + (out.applied + 0.0) * DT  # d = 0
    return memory


@PROPERTY
@given(proposed_params, graphs())
def test_zero_disagreement_zero_disturbance_zero_command_proposed(params, g):
    # S = 0 and dh = 0 from fresh memory: ut = 0^eta - rho sw(0) - Lambda 0 - 0 = 0 with sign or tanh
    memory = _zero_run(params, lambda xt: proposed.init_memory(params, xt), registry.law("proposed").step, g)
    np.testing.assert_array_equal(memory.dh, 0.0)       # the observer sees E = 0 and stays at rest


@PROPERTY
@given(alg37_params, graphs())
def test_zero_disagreement_zero_disturbance_zero_command_alg37(params, g):
    _zero_run(params, lambda xt: baselines.alg37_init(params, xt), registry.law("alg37").step, g)


@PROPERTY
@given(alg27_params, graphs())
def test_zero_disagreement_zero_command_alg27(params, g):
    # q = 0 -> q^alpha = 0 -> ut = 0; the threshold is 0 too, and |e| = 0 >= 0 fires every sample
    n = g.n_followers
    xt = np.zeros((n, 3))
    memory = baselines.alg27_init(params, xt)
    for _ in range(5):
        out, memory = registry.law("alg27").step(params, memory, xt, consensus_term(g.coupling(params.mu), xt), DT)
        np.testing.assert_array_equal(out.ideal, 0.0)
        np.testing.assert_array_equal(out.applied, 0.0)


_BASE = None


def _short_scenario(duration_s=0.6):
    global _BASE
    if _BASE is None:
        _BASE = load_scenario(MISSION)
    return dataclasses.replace(_BASE, time=dataclasses.replace(_BASE.time, duration_s=duration_s))


@pytest.mark.parametrize("algorithm", ["proposed", "alg37", "alg27"])
@settings(deadline=None, max_examples=8)
@given(tau=st.floats(0.05, 0.5), switching=st.sampled_from(["tanh", "sign"]),
       offsets=arrays(float, (5, 3), elements=st.floats(-1.0, 1.0)))
def test_applied_changes_only_at_events_numpy_engine(algorithm, tau, switching, offsets):
    base = _short_scenario()
    scenario = dataclasses.replace(
        base,
        followers=dataclasses.replace(
            base.followers,
            initial_position=(np.asarray(base.followers.initial_position) + offsets).tolist()),
        proposed=dataclasses.replace(base.proposed, tau=tau, switching=switching),
        alg37=dataclasses.replace(base.alg37, switching=switching),
        alg27=dataclasses.replace(base.alg27, eps=tau),
    )
    rec = simulate(scenario, algorithm, "numpy")
    assert rec.event[0].all()                                       # the first sample always fires
    np.testing.assert_array_equal(rec.applied[0], rec.ideal[0])
    ev = rec.event[1:]
    same = np.all(rec.applied[1:] == rec.applied[:-1], axis=-1)
    # between events the applied control is exactly the held one ...
    assert np.all(same[~ev])
    # ... and at an event it is the ideal control of that sample
    np.testing.assert_array_equal(rec.applied[1:][ev], rec.ideal[1:][ev])
    # an event is exactly a crossing of the threshold by |held - ideal|
    crossed = rec.e_norm[1:] >= rec.threshold[1:] if algorithm == "alg27" else rec.e_norm[1:] > rec.threshold[1:]
    np.testing.assert_array_equal(ev, crossed)
    # e = held - ideal (for Alg 27 in units of q^alpha; the study's gamma = 1 makes that the applied control)
    assert scenario.alg27.gamma == 1.0
    np.testing.assert_allclose(rec.e_norm[1:], np.linalg.norm(rec.applied[:-1] - rec.ideal[1:], axis=-1),
                               rtol=1e-12, atol=1e-15)
