"""Communication graph of the followers and the leader's pinning gains.

The followers form an undirected weighted graph with adjacency ``a_ij`` and Laplacian
``L = diag(sum_j a_ij) - [a_ij]``; the leader is pinned to follower i with gain
``gamma_i >= 0`` (``Gamma = diag(gamma)``). The paper requires the graph to be connected and
at least one follower to be pinned, so that ``L + Gamma`` is positive definite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import BadGraph, BadShape, BadValue


def ring_edges(n: int) -> list[tuple[int, int]]:
    """Edges of a ring of ``n`` followers (a path for n = 2, none for n = 1)."""
    if n > 2:
        return [(i, (i + 1) % n) for i in range(n)]
    return [(0, 1)] if n == 2 else []


def path_edges(n: int) -> list[tuple[int, int]]:
    """Edges of a path 0 - 1 - ... - (n - 1)."""
    return [(i, i + 1) for i in range(n - 1)]


def complete_edges(n: int) -> list[tuple[int, int]]:
    """Every pair of the ``n`` followers."""
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


GRAPH_KINDS = {"ring": ring_edges, "path": path_edges, "complete": complete_edges}
"""Named graph shapes: name -> function of N giving the edge list."""


@dataclass(frozen=True)
class Graph:
    """A validated follower graph.

    Attributes:
        adjacency: (N, N) symmetric non-negative weights with a zero diagonal.
        pinning: (N,) non-negative pinning gains ``gamma_i``, at least one positive.
    """

    adjacency: np.ndarray
    pinning: np.ndarray

    def __post_init__(self):
        adj = np.array(self.adjacency, dtype=float)
        pin = np.array(self.pinning, dtype=float).reshape(-1)
        if adj.ndim != 2 or adj.shape[0] != adj.shape[1]:
            raise BadShape(f"adjacency must be a square (N, N) matrix, got shape {adj.shape}")
        n = adj.shape[0]
        if n < 1:
            raise BadValue("the graph needs at least one follower, got N = 0")
        if not np.all(np.isfinite(adj)):
            raise BadValue("adjacency has a non-finite weight")
        if not np.allclose(adj, adj.T, atol=1e-12):
            i, j = np.argwhere(~np.isclose(adj, adj.T, atol=1e-12))[0]
            raise BadValue(
                f"the graph must be undirected: a[{i},{j}] = {adj[i, j]} but "
                f"a[{j},{i}] = {adj[j, i]}"
            )
        if np.any(adj < 0):
            i, j = np.argwhere(adj < 0)[0]
            raise BadValue(f"weights must be non-negative: a[{i},{j}] = {adj[i, j]}")
        if np.any(np.diag(adj) != 0):
            i = int(np.flatnonzero(np.diag(adj))[0])
            raise BadValue(f"self-loops are not allowed: a[{i},{i}] = {adj[i, i]}")
        if pin.shape != (n,):
            raise BadShape(f"pinning must have shape ({n},) for {n} followers, got {pin.shape}")
        if not np.all(np.isfinite(pin)) or np.any(pin < 0):
            raise BadValue(f"pinning gains must be finite and >= 0, got {pin.tolist()}")
        if not np.any(pin > 0):
            raise BadGraph(
                "no follower is pinned to the leader: at least one pinning gain gamma_i must be "
                "> 0"
            )
        comps = connected_components(adj)
        if len(comps) > 1:
            raise BadGraph(
                f"the follower graph is not connected: components {comps} "
                "(followers numbered from 0)"
            )
        adj.setflags(write=False)
        pin.setflags(write=False)
        object.__setattr__(self, "adjacency", adj)
        object.__setattr__(self, "pinning", pin)

    # -- constructors --------------------------------------------------------------------
    @classmethod
    def from_laplacian(cls, laplacian, pinning) -> Graph:
        """From a Laplacian ``L`` (rows sum to zero, off-diagonal <= 0)."""
        lap = np.array(laplacian, dtype=float)
        if lap.ndim != 2 or lap.shape[0] != lap.shape[1]:
            raise BadShape(f"laplacian must be a square (N, N) matrix, got shape {lap.shape}")
        rows = lap.sum(axis=1)
        if not np.allclose(rows, 0.0, atol=1e-9):
            i = int(np.argmax(np.abs(rows)))
            raise BadValue(f"laplacian row {i} sums to {rows[i]}, not 0")
        adj = -lap.copy()
        np.fill_diagonal(adj, 0.0)
        return cls(adj, pinning)

    @classmethod
    def from_edges(cls, n: int, edges, pinning, weights=None) -> Graph:
        """From an undirected edge list ``[(i, j), ...]`` over followers ``0..n-1``."""
        adj = np.zeros((n, n))
        weights = [1.0] * len(edges) if weights is None else list(weights)
        if len(weights) != len(edges):
            raise BadShape(f"{len(edges)} edges but {len(weights)} weights")
        for (i, j), w in zip(edges, weights, strict=True):
            if not (0 <= i < n and 0 <= j < n):
                raise BadValue(f"edge ({i}, {j}) names a follower outside 0..{n - 1}")
            if i == j:
                raise BadValue(f"edge ({i}, {j}) is a self-loop")
            adj[i, j] = adj[j, i] = float(w)
        return cls(adj, pinning)

    @classmethod
    def ring(cls, n: int, pinned=(0,), weight: float = 1.0, gamma: float = 1.0) -> Graph:
        """A ring (a path for n = 2, a single node for n = 1) with the given followers pinned."""
        edges = ring_edges(n)
        pin = np.zeros(n)
        for p in pinned:
            if not 0 <= p < n:
                raise BadValue(f"pinned follower {p} is outside 0..{n - 1}")
            pin[p] = gamma
        return cls.from_edges(n, edges, pin, [weight] * len(edges))

    # -- derived quantities -------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.adjacency.shape[0]

    @property
    def laplacian(self) -> np.ndarray:
        """(N, N) Laplacian ``L``."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @property
    def h_matrix(self) -> np.ndarray:
        """(N, N) ``L + Gamma``, positive definite for a valid graph."""
        return self.laplacian + np.diag(self.pinning)

    def neighbours(self, i: int) -> np.ndarray:
        """Indices j with ``a_ij > 0``."""
        return np.flatnonzero(self.adjacency[i] > 0)


def connected_components(adjacency: np.ndarray) -> list[list[int]]:
    """Connected components of an undirected graph, each a sorted list of node indices."""
    n = adjacency.shape[0]
    seen = np.zeros(n, dtype=bool)
    comps = []
    for start in range(n):
        if seen[start]:
            continue
        stack, comp = [start], []
        seen[start] = True
        while stack:
            k = stack.pop()
            comp.append(k)
            for j in np.flatnonzero(adjacency[k] > 0):
                if not seen[j]:
                    seen[j] = True
                    stack.append(int(j))
        comps.append(sorted(comp))
    return comps
