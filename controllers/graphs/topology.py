"""The graph in force at one instant: who hears whom now, as the radio decided.

Unlike the configured :class:`controllers.graphs.graph.Graph` (validated once: undirected,
connected, pinned), a :class:`Topology` is whatever the links are at an instant: it may be directed
(unequal ranges), disconnected, or have nobody pinned (every link to the leader lost). It is
a value: the radio (:mod:`controllers.network.radio`) makes a new one every control step.

Convention (the project's): ``weights[i, j] > 0`` means **i hears j** (j's broadcasts reach
i, and i's law pulls it towards j with weight ``a_ij``); ``pins[i] > 0`` means i hears the
leader, with gain ``gamma_i``. The Laplacian is ``L = diag(sum_j a_ij) - [a_ij]`` by rows,
so ``-(L + Gamma) x + Gamma 1 x0`` is every agent's local disagreement (3.15) on this graph.

Reachability runs along the direction information flows: from the leader to each pinned
agent, and from j to every i that hears j. The leader reaches everyone exactly when the graph
with the leader as node 0 has a spanning tree rooted at the leader, the condition under which
leader-follower consensus on a fixed directed graph is possible at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import has_rooted_spanning_tree, reachable_from_leader


@dataclass(frozen=True)
class Topology:
    """Links in force at one instant (module docstring for the convention).

    Attributes:
        weights: (N, N) non-negative ``a_ij`` in force, zero diagonal; need not be symmetric.
        pins: (N,) non-negative ``gamma_i`` in force; may all be zero.
    """

    weights: np.ndarray
    pins: np.ndarray

    def __post_init__(self):
        w = np.array(self.weights, dtype=float)
        p = np.array(self.pins, dtype=float).reshape(-1)
        if w.ndim != 2 or w.shape[0] != w.shape[1]:
            raise BadShape(f"topology weights must be (N, N), got shape {w.shape}")
        n = w.shape[0]
        if p.shape != (n,):
            raise BadShape(f"topology pins must have shape ({n},), got {p.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(p))):
            raise BadValue("topology weights and pins must be finite")
        if np.any(w < 0) or np.any(p < 0):
            raise BadValue("topology weights and pins must be >= 0")
        if np.any(np.diag(w) != 0):
            raise BadValue("a robot does not hear itself: the diagonal of the weights must be 0")
        w.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "pins", p)


    @property
    def n(self) -> int:
        return self.weights.shape[0]

    @property
    def hears(self) -> np.ndarray:
        """(N, N) bool, ``hears[i, j]``: i hears j now."""
        return self.weights > 0

    @property
    def pinned(self) -> np.ndarray:
        """(N,) bool: who hears the leader now."""
        return self.pins > 0

    @property
    def degree(self) -> np.ndarray:
        """(N,) ``q_i = sum_j a_ij + gamma_i``: how strongly i is pulled now (0: by nobody)."""
        return self.weights.sum(axis=1) + self.pins

    @property
    def laplacian(self) -> np.ndarray:
        """(N, N) the in-degree Laplacian ``diag(sum_j a_ij) - [a_ij]`` (rows sum to 0)."""
        return np.diag(self.weights.sum(axis=1)) - self.weights

    @property
    def directed(self) -> bool:
        """True when some link goes one way only (or with unequal weights)."""
        return not np.array_equal(self.weights, self.weights.T)

    @property
    def n_links(self) -> int:
        """Directed links in force (i hears j counts once; a two-way pair twice)."""
        return int(np.count_nonzero(self.weights))

    def neighbours(self, i: int) -> np.ndarray:
        """Indices j that i hears now."""
        return np.flatnonzero(self.weights[i] > 0)

    def reachable_from_leader(self) -> np.ndarray:
        """(N,) bool: who the leader's information reaches now."""
        return reachable_from_leader(self.hears, self.pinned)

    def has_rooted_spanning_tree(self) -> bool:
        """True when the leader reaches every robot now."""
        return has_rooted_spanning_tree(self.hears, self.pinned)
