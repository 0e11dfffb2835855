"""The leader-follower consensus law (3.15) with disturbance cancellation.

For follower i::

    u_i = k_i(t) [ sum_j a_ij (xhat_j(t_k^j) - xhat_i(t_k^i)) + gamma_i (x0(t) - xhat_i(t_k^i)) ]
          - E1 dhat_i(t)

``k_i(t)`` multiplies both the neighbour sum and the pinning term, as (3.18) and the Zeno
proof (3.29) show (docs/paper.md, reading 2). Agent i uses its neighbours' *broadcast* estimates,
its own last broadcast, its own live disturbance estimate and, when pinned, the live leader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.portable import SmallMatrix, mat_t


def disagreement(graph: Graph, held: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """(N, n1) local disagreement ``z_i = sum_j a_ij (h_j - h_i) + gamma_i (x0 - h_i)``.

    Args:
        held: (N, n1) broadcast estimates ``xhat_j(t_k^j)``.
        x0: (n1,) live leader state.
    """
    return mat_t(graph.adjacency, held) - graph.adjacency.sum(axis=1)[:, None] * held + (
        graph.pinning[:, None] * (x0[None, :] - held)
    )


def disagreement_views(graph: Graph, own: np.ndarray, views: np.ndarray,
                       x0: np.ndarray) -> np.ndarray:
    """(N, n1) local disagreement when each receiver holds its own copies (lossy channel):
    ``z_i = sum_j a_ij (views[i, j] - own_i) + gamma_i (x0 - own_i)``.

    Args:
        own: (N, n1) each agent's own held value (what it sent, carried by the hold).
        views: (N, N, n1) ``views[i, j]``: what receiver i holds of sender j.
        x0: (n1,) live leader state.
    """
    adj = graph.adjacency
    # the sum over senders j in order (views[:, j] the copies of sender j)
    return (np.add.reduce(adj.T[:, :, None] * np.moveaxis(views, 1, 0), axis=0)
            - adj.sum(axis=1)[:, None] * own
            + graph.pinning[:, None] * (x0[None, :] - own))


def disagreement_weighted(weights: np.ndarray, pins: np.ndarray, own: np.ndarray,
                          views: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """(N, n1) local disagreement on the graph in force at an instant (a radio that switches
    links, :mod:`controllers.network.switching`): ``z_i = sum_j w_ij (views[i, j] - own_i) +
    p_i (x0 - own_i)``.

    Args:
        weights: (N, N) the weights in force ``[receiver, sender]`` (may be directed, zero
            rows); pins: (N,) the leader's gains in force.
        own: (N, n1) each agent's own held value; views: (N, N, n1) what i holds of j.
        x0: (n1,) live leader state.
    """
    return (np.add.reduce(weights.T[:, :, None] * np.moveaxis(views, 1, 0), axis=0)
            - weights.sum(axis=1)[:, None] * own
            + pins[:, None] * (x0[None, :] - own))


@dataclass(frozen=True)
class LawTerms:
    """What the law (3.15) precomputes from a graph and its coupling gains.

    ``lap`` (N, N) ``A - diag(A 1 + gamma)``; ``pin`` (N, 1) ``gamma``; ``kcol`` (N, 1)
    constant gains that are not all one (None: all one, or gains that vary in time);
    ``lap_t3`` (N, N, 1) ``lap[i, j]`` at ``[j, i]``, the factor of the sum over ``j``.
    """

    graph: Graph
    gains: CouplingGains
    lap: np.ndarray
    pin: np.ndarray
    kcol: np.ndarray | None
    lap_t3: np.ndarray

    @classmethod
    def of(cls, graph: Graph, gains: CouplingGains) -> LawTerms:
        k = gains.constant
        lap = graph.adjacency - np.diag(graph.adjacency.sum(axis=1) + graph.pinning)
        kcol = None if k is None or np.all(k == 1.0) else k[:, None]
        return cls(graph, gains, lap, graph.pinning[:, None], kcol,
                   np.ascontiguousarray(lap.T[:, :, None]))


class ConsensusLaw:
    """Vectorised (3.15).

    Args:
        system: the agent model (only ``E1`` is used).
        graph: followers' graph and pinning gains.
        gains: the coupling gains ``k_i(t)``.
        compensate: subtract ``E1 dhat_i`` (True in the paper); False gives the baseline
            without disturbance compensation.
        compensation_limit: if given, the norm of each agent's cancellation ``E1 dhat_i`` is
            capped at this value (units of the state rate). The paper has no cap (None); a
            physical actuator whose authority is limited (a wheel on ice cannot push harder
            by spinning faster) needs one, or the estimate of an unrejectable disturbance
            winds the command up.
    """

    def __init__(
        self, system: LinearSystem, graph: Graph, gains: CouplingGains, compensate: bool = True,
        compensation_limit: float | None = None,
    ):
        if gains.n != graph.n:
            raise BadShape(f"{gains.n} coupling gains for {graph.n} followers")
        self.system = system
        self._E1T = SmallMatrix(system.E1.T)  # dhat -> dhat @ E1^T
        self.graph = graph
        self._terms = None  # what __call__ precomputes from the graph and the gains
        self.gains = gains
        self.compensate = compensate
        if compensation_limit is not None and not compensation_limit > 0:
            raise BadValue(f"compensation_limit must be > 0 or None, got {compensation_limit}")
        self.compensation_limit = compensation_limit

    def cancellation(self, dhat: np.ndarray) -> np.ndarray:
        """(N, n1) the term ``E1 dhat_i`` that the law subtracts (capped if configured)."""
        c = self._E1T(dhat)
        lim = self.compensation_limit
        if lim is not None:
            # c * min(1, lim / |c|), skipped when no row is over the cap (every factor would
            # be exactly 1): the same values as the plain formula applied to every row
            sq = c * c  # |c_i|^2, summed over the columns in order
            norm = np.add(sq[:, 0], sq[:, 1]) if c.shape[1] > 1 else sq[:, 0].copy()
            for k in range(2, c.shape[1]):
                norm += sq[:, k]
            np.sqrt(norm, out=norm)
            if True in (norm > lim).tolist():  # (a list: cheaper than an array reduction)
                c *= np.minimum(1.0, lim / np.maximum(norm, 1e-300))[:, None]
        return c

    def terms(self) -> LawTerms:
        """What the law precomputes from the graph and the gains (:class:`LawTerms`), made
        again when :attr:`graph` or :attr:`gains` is replaced (the graph is frozen, read-only
        arrays, and constant gains are read-only, so it holds while the same objects are in
        use)."""
        terms = self._terms
        if terms is None or terms.graph is not self.graph or terms.gains is not self.gains:
            terms = self._terms = LawTerms.of(self.graph, self.gains)
        return terms

    def __call__(
        self, t: float, held: np.ndarray, x0: np.ndarray, dhat: np.ndarray
    ) -> np.ndarray:
        """(N, n1) inputs at time ``t`` [s] from ``held (N, n1)``, ``x0 (n1,)``, ``dhat (N, m)``.

        The disagreement is computed as ``-(L + Gamma) held + gamma x0`` (one product with a
        matrix made once per graph): :func:`disagreement` up to rounding (checked against
        the plain references in tests/reference_impl.py), each sum over ``j`` in order from
        numpy's reduction identity ``+0``.
        """
        tm = self.terms()
        # = mat_t(lap, held): the sum over j of lap[:, j] held[j] in order
        z = np.add.reduce(tm.lap_t3 * held[:, None, :], axis=0)
        z += tm.pin * x0
        if self.gains.constant is None:
            z *= self.gains(t)[:, None]
        elif tm.kcol is not None:
            z *= tm.kcol
        if self.compensate:
            z -= self.cancellation(dhat)
        return z

    def with_weights(self, t: float, own: np.ndarray, views: np.ndarray, x0: np.ndarray,
                     dhat: np.ndarray, weights: np.ndarray, pins: np.ndarray) -> np.ndarray:
        """(N, n1) inputs on the graph in force: each agent sums over the neighbours it hears
        now, with ``weights`` (N, N) ``[receiver, sender]`` and ``pins`` (N,).

        The disagreement of :func:`disagreement_weighted`, evaluated as :meth:`__call__`
        evaluates it on the fixed graph: ``z_i = sum_j Lw[i, j] V[i, j] + p_i x0`` over
        j = 0, 1, ... in order, with ``Lw = W - diag(W 1 + p)`` and ``V[i, j]`` what i holds of
        j (``own_i`` for j = i). So when every configured link is up and every copy is its
        sender's held value, the input is the fixed graph's, bit for bit: the perfect radio
        and the radio that happens to hear everyone are the same run.
        """
        n = own.shape[0]
        lap = weights - np.diag(weights.sum(axis=1) + pins)
        V = np.moveaxis(views, 1, 0).copy()  # V[j, i]: what receiver i holds of sender j
        V[np.arange(n), np.arange(n)] = own
        z = np.add.reduce(np.ascontiguousarray(lap.T)[:, :, None] * V, axis=0)
        z += pins[:, None] * x0
        u = self.gains(t)[:, None] * z
        if self.compensate:
            u -= self.cancellation(dhat)
        return u

    def with_views(self, t: float, own: np.ndarray, views: np.ndarray, x0: np.ndarray,
                   dhat: np.ndarray) -> np.ndarray:
        """(N, n1) inputs when each receiver holds its own copies of its neighbours
        (:func:`disagreement_views`); equal to :meth:`__call__` up to rounding when every
        ``views[i, j]`` is ``own[j]``."""
        u = self.gains(t)[:, None] * disagreement_views(self.graph, own, views, x0)
        if self.compensate:
            u -= self.cancellation(dhat)
        return u
