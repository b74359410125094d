"""The communication graph of the followers and the consensus term q_i of (7).

`a[i, j] > 0`: follower i hears follower j (information flows j -> i). `b[i] > 0`: follower i hears
the leader. L = D - A (D the in-degree matrix), B = diag(b). n_i, the number of neighbours of i, counts
the leader when b_i > 0, so that 1 <= n_i <= N holds for every follower of a graph with a spanning tree
(the paper's bound under (7)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from etasmc_sitl.errors import GraphError


@dataclass(frozen=True)
class Graph:
    adjacency: np.ndarray  # (N, N), a_ij
    leader: np.ndarray     # (N,), b_i

    edges_src: np.ndarray = field(init=False, repr=False)  # j of each edge (sorted by i)
    edges_dst: np.ndarray = field(init=False, repr=False)  # i of each edge
    edges_w: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a = np.array(self.adjacency, dtype=float)
        b = np.array(self.leader, dtype=float)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
            raise GraphError(f"graph.adjacency: shape {a.shape} given, expected a square (N, N) matrix, N >= 1")
        n = a.shape[0]
        if b.shape != (n,):
            raise GraphError(f"graph.leader: shape {b.shape} given, expected ({n},) to match the adjacency")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise GraphError("graph: every weight must be finite")
        if np.any(a < 0) or np.any(b < 0):
            raise GraphError("graph: weights a_ij and b_i must be >= 0")
        if np.any(np.diag(a) != 0):
            bad = [int(i) + 1 for i in np.flatnonzero(np.diag(a))]
            raise GraphError(f"graph.adjacency: self-loops on followers {bad}; the diagonal must be zero")
        unreachable = _unreachable(a, b)
        if unreachable:
            raise GraphError(
                f"graph: the leader does not reach followers {unreachable} (1-based); a directed spanning tree "
                "rooted at the leader is required: each follower must hear the leader (leader[i] > 0) or a "
                "follower that the leader reaches"
            )
        a.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "adjacency", a)
        object.__setattr__(self, "leader", b)
        dst, src = np.nonzero(a)  # row-major: sorted by dst (i)
        for name, arr in (("edges_src", src), ("edges_dst", dst), ("edges_w", a[dst, src])):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_followers(self) -> int:
        return self.adjacency.shape[0]

    @property
    def n_neighbours(self) -> np.ndarray:
        """n_i: followers heard by i, plus one when i hears the leader."""
        return np.count_nonzero(self.adjacency, axis=1) + (self.leader > 0)

    @property
    def laplacian(self) -> np.ndarray:
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @property
    def l_plus_b(self) -> np.ndarray:
        return self.laplacian + np.diag(self.leader)

    def coupling(self, mu: np.ndarray | float) -> np.ndarray:
        """H = Omega (L + B) with Omega = diag(mu_i / (n_i + 1)), so that q = -H xt (7)."""
        omega = np.broadcast_to(np.asarray(mu, dtype=float), (self.n_followers,)) / (self.n_neighbours + 1)
        return omega[:, None] * self.l_plus_b

    @classmethod
    def from_edges(cls, n: int, edges: list[tuple[int, int]] | list[tuple[int, int, float]],
                   leader: list[int] | dict[int, float]) -> "Graph":
        """Build from 1-based (i hears j[, weight]) pairs and the followers that hear the leader."""
        a = np.zeros((n, n))
        for e in edges:
            i, j = int(e[0]), int(e[1])
            if not (1 <= i <= n and 1 <= j <= n):
                raise GraphError(f"graph edge {e}: follower numbers must be in 1..{n}")
            a[i - 1, j - 1] = float(e[2]) if len(e) > 2 else 1.0
        b = np.zeros(n)
        items = leader.items() if isinstance(leader, dict) else ((i, 1.0) for i in leader)
        for i, w in items:
            if not 1 <= int(i) <= n:
                raise GraphError(f"graph leader link to {i}: follower numbers must be in 1..{n}")
            b[int(i) - 1] = float(w)
        return cls(a, b)


def _unreachable(a: np.ndarray, b: np.ndarray) -> list[int]:
    reached = b > 0
    frontier = reached.copy()
    while frontier.any():
        # i becomes reached when it hears (a_ij > 0) some newly reached j
        new = (a[:, frontier] > 0).any(axis=1) & ~reached
        reached |= new
        frontier = new
    return [int(i) + 1 for i in np.flatnonzero(~reached)]


def consensus_term(coupling: np.ndarray, xt: np.ndarray) -> np.ndarray:
    """q_i of (7) for all followers: q = -H xt, xt of shape (..., N, n), H of shape (N, N) or (..., N, N).

    The paper's first line of (7) writes delta_i inside the x_j term; the second line (with xt_j) is
    the intended one and is what this computes (ALGORITHM.md, item 1).
    """
    return -np.matmul(coupling, xt)


def consensus_term_sparse(graph: Graph, mu: np.ndarray | float, xt: np.ndarray) -> np.ndarray:
    """q of (7) in O(N + edges) from the edge list, for large sparse graphs; equals `consensus_term`.
    xt has shape (N, n)."""
    n = graph.n_followers
    omega = np.broadcast_to(np.asarray(mu, dtype=float), (n,)) / (graph.n_neighbours + 1)
    in_weight = np.bincount(graph.edges_dst, weights=graph.edges_w, minlength=n) + graph.leader
    heard = np.zeros_like(xt)
    np.add.at(heard, graph.edges_dst, graph.edges_w[:, None] * xt[graph.edges_src])
    return -omega[:, None] * (in_weight[:, None] * xt - heard)


def random_spanning_graph(n: int, rng: np.random.Generator, *, extra_edges: int = 0,
                          leader_links: int = 1) -> Graph:
    """A random directed graph with a spanning tree rooted at the leader: followers are shuffled, the
    first `leader_links` hear the leader, every other follower hears one follower earlier in the order
    (the tree), then `extra_edges` more random edges are added (no self-loops, no duplicates)."""
    if n < 1 or not 1 <= leader_links <= n:
        raise GraphError(f"random graph: n = {n}, leader_links = {leader_links}: need n >= 1, 1 <= leader_links <= n")
    order = rng.permutation(n)
    a = np.zeros((n, n))
    b = np.zeros(n)
    b[order[:leader_links]] = 1.0
    for pos in range(1, n):
        if pos < leader_links and rng.random() < 0.5:
            continue
        parent = order[rng.integers(0, pos)]
        a[order[pos], parent] = 1.0
    free = n * (n - 1) - int(np.count_nonzero(a))
    extra = min(extra_edges, free)
    while extra > 0:
        i, j = rng.integers(0, n, size=2)
        if i != j and a[i, j] == 0:
            a[i, j] = 1.0
            extra -= 1
    return Graph(a, b)
