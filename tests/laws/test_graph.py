"""The communication graph: Laplacian, n_i, spanning-tree validation, and the consensus term q_i of (7).

The hand example used throughout (3 followers, weighted):
    follower 1 hears follower 3 (a_13 = 1)
    follower 2 hears follower 1 (a_21 = 2)
    follower 3 hears followers 1 and 2 (a_31 = a_32 = 1) and the leader (b_3 = 0.5)
so the leader reaches 3 -> 1 -> 2.
"""

import re

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError, GraphError
from etasmc_sitl.laws.graph import Graph, consensus_term, consensus_term_sparse

A = np.array([[0.0, 0.0, 1.0],
              [2.0, 0.0, 0.0],
              [1.0, 1.0, 0.0]])
B = np.array([0.0, 0.0, 0.5])
XT = np.array([[1.0, 0.0, -2.0],
               [0.5, 1.0, 0.0],
               [-1.0, 2.0, 1.0]])


@pytest.fixture
def g():
    return Graph(A, B)


def test_laplacian_by_hand(g):
    # L = diag(row sums of a) - a, row sums (1, 2, 2)
    np.testing.assert_array_equal(g.laplacian, [[1, 0, -1],
                                                [-2, 2, 0],
                                                [-1, -1, 2]])
    np.testing.assert_array_equal(g.l_plus_b, [[1, 0, -1],
                                               [-2, 2, 0],
                                               [-1, -1, 2.5]])
    assert g.n_followers == 3


def test_n_neighbours_counts_the_leader(g):
    # follower 1: {3}; follower 2: {1}; follower 3: {1, 2, leader} (b_3 > 0 counts as a neighbour)
    np.testing.assert_array_equal(g.n_neighbours, [1, 1, 3])


def test_n_neighbours_counts_links_not_weights():
    g = Graph(np.array([[0.0, 0.0], [7.5, 0.0]]), np.array([0.2, 3.0]))
    # follower 1: leader only; follower 2: follower 1 (weight 7.5) and the leader (weight 3)
    np.testing.assert_array_equal(g.n_neighbours, [1, 2])


def test_q_of_7_by_hand(g):
    # q_i = -(mu/(n_i+1)) (sum_j a_ij (xt_i - xt_j) + b_i xt_i), mu = 0.1, n = (1, 1, 3)
    # q_1 = -(0.1/2) * 1*(xt_1 - xt_3) = -0.05 * (2, -2, -3)          = (-0.1, 0.1, 0.15)
    # q_2 = -(0.1/2) * 2*(xt_2 - xt_1) = -0.05 * 2*(-0.5, 1, 2)        = (0.05, -0.1, -0.2)
    # q_3 = -(0.1/4) * ((xt_3-xt_1) + (xt_3-xt_2) + 0.5 xt_3)
    #     = -0.025 * ((-2, 2, 3) + (-1.5, 1, 1) + (-0.5, 1, 0.5)) = -0.025 * (-4, 4, 4.5) = (0.1, -0.1, -0.1125)
    expected = np.array([[-0.1, 0.1, 0.15],
                         [0.05, -0.1, -0.2],
                         [0.1, -0.1, -0.1125]])
    np.testing.assert_allclose(consensus_term(g.coupling(0.1), XT), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(consensus_term_sparse(g, 0.1, XT), expected, rtol=1e-12, atol=1e-15)


def test_coupling_by_hand_with_per_follower_mu(g):
    # H = diag(mu_i/(n_i+1)) (L+B): mu = (0.2, 0.4, 0.8) -> Omega = (0.1, 0.2, 0.2)
    H = g.coupling(np.array([0.2, 0.4, 0.8]))
    np.testing.assert_allclose(H, [[0.1, 0, -0.1],
                                   [-0.4, 0.4, 0],
                                   [-0.2, -0.2, 0.5]], rtol=1e-12)


def test_q_is_zero_at_consensus_and_batches(g):
    H = g.coupling(0.1)
    np.testing.assert_array_equal(consensus_term(H, np.zeros((3, 3))), np.zeros((3, 3)))
    batch = np.stack([XT, 2 * XT, -XT])  # (batch, N, n): q is linear in xt
    q = consensus_term(H, batch)
    q1 = consensus_term(H, XT)
    np.testing.assert_allclose(q, np.stack([q1, 2 * q1, -q1]), rtol=1e-12)


def test_from_edges_matches_matrices(g):
    h = Graph.from_edges(3, [(1, 3), (2, 1, 2.0), (3, 1), (3, 2)], leader={3: 0.5})
    np.testing.assert_array_equal(h.adjacency, A)
    np.testing.assert_array_equal(h.leader, B)
    # a list of leader links gets weight 1
    k = Graph.from_edges(2, [(2, 1)], leader=[1])
    np.testing.assert_array_equal(k.adjacency, [[0, 0], [1, 0]])
    np.testing.assert_array_equal(k.leader, [1, 0])


@pytest.mark.parametrize("edges, leader, match", [
    ([(4, 1)], [1], r"graph edge \(4, 1\): follower numbers must be in 1\.\.3"),
    ([(0, 1)], [1], r"graph edge \(0, 1\): follower numbers must be in 1\.\.3"),
    ([(2, 1)], [0], r"graph leader link to 0: follower numbers must be in 1\.\.3"),
])
def test_from_edges_refuses_bad_numbers(edges, leader, match):
    with pytest.raises(GraphError, match=match):
        Graph.from_edges(3, edges, leader)


@pytest.mark.parametrize("adjacency, leader, unreachable", [
    # nobody hears anybody, only 1 hears the leader
    (np.zeros((3, 3)), [1, 0, 0], "[2, 3]"),
    # 2 and 3 hear each other, but neither hears the leader or follower 1
    ([[0, 0, 0], [0, 0, 1], [0, 1, 0]], [1, 0, 0], "[2, 3]"),
    # direction matters: 1 hears 2 (a_12), but 2 hears nobody
    ([[0, 1], [0, 0]], [1, 0], "[2]"),
    # no leader link at all
    ([[0, 1], [1, 0]], [0, 0], "[1, 2]"),
])
def test_spanning_tree_refusal_names_the_followers(adjacency, leader, unreachable):
    match = r"the leader does not reach followers " + re.escape(unreachable) + r" \(1-based\)"
    with pytest.raises(GraphError, match=match):
        Graph(np.array(adjacency, dtype=float), np.array(leader, dtype=float))


def test_spanning_tree_accepts_reversed_direction():
    g = Graph(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([1.0, 0.0]))  # 2 hears 1, 1 hears the leader
    assert g.n_followers == 2


def test_graph_error_is_a_config_error():
    with pytest.raises(ConfigError):
        Graph(np.zeros((2, 2)), np.zeros(2))


@pytest.mark.parametrize("adjacency, leader, match", [
    (np.zeros((2, 3)), np.ones(2), r"graph\.adjacency: shape \(2, 3\) given, expected a square"),
    (np.zeros((0, 0)), np.ones(0), r"N >= 1"),
    (np.zeros((2, 2)), np.ones(3), r"graph\.leader: shape \(3,\) given, expected \(2,\)"),
    ([[0, -1], [0, 0]], [1, 1], r"weights a_ij and b_i must be >= 0"),
    ([[0, 0], [0, 0]], [1, -1], r"weights a_ij and b_i must be >= 0"),
    ([[0, 0], [np.nan, 0]], [1, 1], r"every weight must be finite"),
    ([[1, 0], [0, 0]], [1, 1], r"self-loops on followers \[1\]; the diagonal must be zero"),
])
def test_malformed_graphs_refused(adjacency, leader, match):
    with pytest.raises(GraphError, match=match):
        Graph(np.array(adjacency, dtype=float), np.array(leader, dtype=float))


def test_graph_arrays_are_read_only(g):
    with pytest.raises(ValueError):
        g.adjacency[0, 0] = 1.0


def _random_sparse_graph(rng: np.random.Generator, n: int, extra_edges: int) -> Graph:
    """A random spanning tree rooted at the leader plus random extra edges, random weights."""
    order = rng.permutation(n)
    a = np.zeros((n, n))
    b = np.zeros(n)
    b[order[0]] = rng.uniform(0.5, 2.0)
    for k in range(1, n):
        child, parent = order[k], order[rng.integers(0, k)]
        a[child, parent] = rng.uniform(0.5, 2.0)
    for _ in range(extra_edges):
        i, j = rng.integers(0, n, size=2)
        if i != j:
            a[i, j] = rng.uniform(0.5, 2.0)
    b[rng.integers(0, n, size=n // 10)] = 1.0
    return Graph(a, b)


def test_sparse_consensus_term_equals_dense_on_a_random_sparse_graph():
    rng = np.random.default_rng(20261212)
    g = _random_sparse_graph(rng, 300, 600)
    mu = rng.uniform(0.05, 0.2, size=300)
    xt = rng.normal(size=(300, 3))
    assert len(g.edges_src) < 300 * 300 // 50  # it is sparse
    np.testing.assert_allclose(consensus_term_sparse(g, mu, xt), consensus_term(g.coupling(mu), xt),
                               rtol=1e-12, atol=1e-14)
