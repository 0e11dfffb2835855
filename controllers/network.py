"""The broadcast medium: the only thing the followers share.

It holds, for every follower, the estimate it broadcast last (``xhat_i(t_k^i)``), counts every
transmission and remembers when each happened. An agent's controller reads its neighbours'
entries through :meth:`Network.held`; it never sees a neighbour's live observer.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .graph import Graph


class Network:
    """Last broadcast estimates of N followers.

    Attributes:
        graph: who hears whom.
        counts: (N,) transmissions after t = 0.
        instants: per agent, the broadcast times [s] (the first is 0).
    """

    def __init__(self, graph: Graph, xhat0: np.ndarray):
        xhat0 = np.asarray(xhat0, dtype=float)
        if xhat0.ndim != 2 or xhat0.shape[0] != graph.n:
            raise ConfigError(
                f"initial estimates must have shape ({graph.n}, n1), got {xhat0.shape}"
            )
        self.graph = graph
        self._held = xhat0.copy()
        self.counts = np.zeros(graph.n, dtype=int)
        self.instants: list[list[float]] = [[0.0] for _ in range(graph.n)]

    @property
    def held(self) -> np.ndarray:
        """(N, n1) last broadcast estimates (a read-only view)."""
        view = self._held.view()
        view.setflags(write=False)
        return view

    def broadcast_inplace(self, t: float, fire: np.ndarray, xhat: np.ndarray) -> None:
        """Agents with ``fire[i]`` publish ``xhat[i]`` at time ``t`` [s]."""
        idx = np.asarray(fire, dtype=bool).reshape(-1).nonzero()[0]
        if not idx.size:
            return
        self._held[idx] = xhat[idx]
        self.counts[idx] += 1
        t = float(t)
        for i in idx.tolist():
            self.instants[i].append(t)

    def min_inter_event_times(self) -> np.ndarray:
        """(N,) shortest time between two broadcasts of each agent (inf with fewer than two)."""
        out = np.full(self.graph.n, np.inf)
        for i, ts in enumerate(self.instants):
            if len(ts) > 1:
                out[i] = float(np.min(np.diff(ts)))
        return out
