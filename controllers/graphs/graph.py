"""Communication graph of the followers and the leader's pinning gains.

The followers form a weighted graph with adjacency ``a_ij``, the weight with which follower
i hears follower j, and Laplacian ``L = diag(sum_j a_ij) - [a_ij]`` (row i over the followers
i hears: the in-degree Laplacian); the leader is pinned to follower i with gain
``gamma_i >= 0`` (``Gamma = diag(gamma)``). The paper's graphs are undirected
(``a_ij = a_ji``), connected, with at least one follower pinned, so that ``L + Gamma`` is
positive definite. A directed graph (``directed=True``) must have a spanning tree rooted at
the leader: the leader reaches every follower through the pins and the directed links
(:func:`reachable_from_leader`). Either requirement can be lifted for a graph that a
switching schedule visits for a while (``rooted=False``): then the graph may leave followers
out of the leader's reach, and says so (:attr:`Graph.unreachable`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import BadGraph, BadShape, BadValue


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


def _as_bool_pair(adjacency, pinned) -> tuple[np.ndarray, np.ndarray]:
    """``(adjacency (N, N) bool, pinned (N,) bool)``, shapes checked."""
    adj = np.asarray(adjacency)
    pin = np.asarray(pinned).reshape(-1)
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1]:
        raise BadShape(f"adjacency must be a square (N, N) matrix, got shape {adj.shape}")
    if pin.shape != (adj.shape[0],):
        raise BadShape(f"pinned must have shape ({adj.shape[0]},), got {pin.shape}")
    return adj != 0, pin != 0


def reachable_from_leader(adjacency, pinned) -> np.ndarray:
    """(N,) bool: which followers the leader reaches.

    Follower i is reached when it is pinned or when it hears a reached follower: the leader's
    information flows along the pins and then along the links, from the sender j to the
    receiver i of every ``adjacency[i, j]``.

    Args:
        adjacency: (N, N) bool (or weights, nonzero meaning a link), ``adjacency[i, j]``:
            i hears j. Symmetric for an undirected graph.
        pinned: (N,) bool (or gains, nonzero meaning pinned): who hears the leader.
    """
    adj, reached = _as_bool_pair(adjacency, pinned)
    reached = reached.copy()
    while True:  # at most N rounds: each adds a follower or stops
        grown = reached | (adj & reached[None, :]).any(axis=1)
        if np.array_equal(grown, reached):
            return reached
        reached = grown


def has_rooted_spanning_tree(adjacency, pinned) -> bool:
    """Whether the graph with the leader has a spanning tree rooted at the leader, i.e. the
    leader reaches every follower (:func:`reachable_from_leader`; same arguments)."""
    return bool(reachable_from_leader(adjacency, pinned).all())


@dataclass(frozen=True)
class Graph:
    """A validated follower graph.

    Attributes:
        adjacency: (N, N) non-negative weights with a zero diagonal, ``adjacency[i, j]`` the
            weight with which i hears j; symmetric unless ``directed``.
        pinning: (N,) non-negative pinning gains ``gamma_i``.
        directed: the links may be one-way.
        rooted: the graph was required to have a spanning tree rooted at the leader (an
            undirected graph: connected with a follower pinned; a directed one: the leader
            reaches every follower). False only for a graph a switching schedule is allowed to
            visit with followers out of the leader's reach (:attr:`unreachable` lists them).
    """

    adjacency: np.ndarray
    pinning: np.ndarray
    directed: bool = False
    rooted: bool = True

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
        if not isinstance(self.directed, bool) or not isinstance(self.rooted, bool):
            raise BadValue(f"directed and rooted must be true or false, got "
                           f"{self.directed!r}, {self.rooted!r}")
        if not self.directed and not np.allclose(adj, adj.T, atol=1e-12):
            i, j = np.argwhere(~np.isclose(adj, adj.T, atol=1e-12))[0]
            raise BadValue(
                f"the graph must be undirected: a[{i},{j}] = {adj[i, j]} but "
                f"a[{j},{i}] = {adj[j, i]} (a directed graph says directed = true)"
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
        if self.rooted:
            _require_rooted(adj, pin, self.directed)
        adj.setflags(write=False)
        pin.setflags(write=False)
        object.__setattr__(self, "adjacency", adj)
        object.__setattr__(self, "pinning", pin)

    # -- constructors --------------------------------------------------------------------
    @classmethod
    def from_laplacian(cls, laplacian, pinning, directed: bool = False,
                       rooted: bool = True) -> Graph:
        """From a Laplacian ``L`` (rows sum to zero, off-diagonal <= 0; row i over the
        followers i hears)."""
        lap = np.array(laplacian, dtype=float)
        if lap.ndim != 2 or lap.shape[0] != lap.shape[1]:
            raise BadShape(f"laplacian must be a square (N, N) matrix, got shape {lap.shape}")
        rows = lap.sum(axis=1)
        if not np.allclose(rows, 0.0, atol=1e-9):
            i = int(np.argmax(np.abs(rows)))
            raise BadValue(f"laplacian row {i} sums to {rows[i]}, not 0")
        adj = -lap.copy()
        np.fill_diagonal(adj, 0.0)
        return cls(adj, pinning, directed, rooted)

    @classmethod
    def from_edges(cls, n: int, edges, pinning, weights=None, directed: bool = False,
                   rooted: bool = True) -> Graph:
        """From an edge list ``[(i, j), ...]`` over followers ``0..n-1``: undirected (i and j
        hear each other) or, with ``directed``, j hears i."""
        adj = np.zeros((n, n))
        weights = [1.0] * len(edges) if weights is None else list(weights)
        if len(weights) != len(edges):
            raise BadShape(f"{len(edges)} edges but {len(weights)} weights")
        for (i, j), w in zip(edges, weights, strict=True):
            if not (0 <= i < n and 0 <= j < n):
                raise BadValue(f"edge ({i}, {j}) names a follower outside 0..{n - 1}")
            if i == j:
                raise BadValue(f"edge ({i}, {j}) is a self-loop")
            adj[j, i] = float(w)
            if not directed:
                adj[i, j] = float(w)
        return cls(adj, pinning, directed, rooted)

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
        """Indices j with ``a_ij > 0``: the followers i hears."""
        return np.flatnonzero(self.adjacency[i] > 0)

    def receivers(self, j: int) -> np.ndarray:
        """Indices i with ``a_ij > 0``: the followers that hear j (its neighbours when the
        graph is undirected)."""
        return np.flatnonzero(self.adjacency[:, j] > 0)

    @property
    def unreachable(self) -> list[int]:
        """The followers the leader does not reach (empty for a rooted graph)."""
        return np.flatnonzero(~reachable_from_leader(self.adjacency, self.pinning)).tolist()


def _require_rooted(adj: np.ndarray, pin: np.ndarray, directed: bool) -> None:
    """Raise :class:`BadGraph` unless the leader reaches every follower: for an undirected
    graph, at least one follower pinned and the graph connected; for a directed one, naming
    the followers the leader cannot reach."""
    if not np.any(pin > 0):
        raise BadGraph(
            "no follower is pinned to the leader: at least one pinning gain gamma_i must be "
            "> 0"
        )
    if not directed:
        comps = connected_components(adj)
        if len(comps) > 1:
            raise BadGraph(
                f"the follower graph is not connected: components {comps} "
                "(followers numbered from 0)"
            )
        return
    lost = np.flatnonzero(~reachable_from_leader(adj, pin)).tolist()
    if lost:
        raise BadGraph(
            f"the directed graph has no spanning tree rooted at the leader: it cannot reach "
            f"followers {lost} (numbered from 0) through the pinned followers "
            f"{np.flatnonzero(pin > 0).tolist()} and the links (an edge [i, j] means j hears i)"
        )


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
