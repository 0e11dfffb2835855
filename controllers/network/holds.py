"""What a broadcast value stands for between two broadcasts: the hold.

The paper's law (3.15) uses ``xhat_j(t_k^j)``, the estimate agent j broadcast last, held
constant until its next broadcast: a zero-order hold (``"zoh"``). A neighbour that knows the
nominal model every agent shares (``A``) can do better: propagate the last broadcast as a team in
consensus would move, ``h_j(t) = expm(A (t - t_k^j)) xhat_j(t_k^j)`` (the model-based hold of
Garcia, Cao and Casbeer, "Decentralized event-triggered consensus with general linear
dynamics", Automatica 2014): ``"model"``. What is then left for a broadcast to tell is what
the model did not predict (slip, bumps, gusts), not the team's common motion.

Under every hold an agent knows exactly what its neighbours hold of it (they use only what it
sent and what every agent knows), so its trigger's error ``eps_i = xhat_i - h_i`` and its own term
in (3.15) use the same ``h_i``.

A third hold, ``"closed"``, also predicts what the sender's own law will do. With the gains
``k_i`` and the graph known to all, agent i's consensus input is ``k_i q_i (r_i - h_i)``, with
``q_i = sum_j a_ij + gamma_i`` and ``r_i = (sum_j a_ij h_j + gamma_i x0) / q_i`` the point its
neighbours and the leader pull it to. Agent i broadcasts ``r_i`` with ``xhat_i`` (a message of
two n1-vectors), and every holder of it propagates the pair as if nobody broadcast again:
the pull point moves with the model, ``r_i' = A r_i``, and the agent goes to it,
``h_i' = A h_i + k_i(t) q_i (r_i - h_i)``, which integrates exactly to::

    h_i(t_k + tau) = expm(A tau) [ r_i + exp(-q_i int_{t_k}^{t_k + tau} k_i) (h_i - r_i) ]
    r_i(t_k + tau) = expm(A tau) r_i

A robot that has just told its neighbours it is 2 cm off is then seen coming back, instead of
being held 2 cm off until it says so again (the model hold's behaviour, which pulls its
neighbours off with it and makes it broadcast a second time). The prediction is exact while
no neighbour of i broadcasts; when one does, i's input jumps and ``eps_i`` (which i knows) takes
up the difference. Its receivers use only what i sent, ``A``, the graph and the gains.

Every hold acts on (..., n1) arrays, vectorised over agents; the propagation matrices
``expm(A tau)`` are cached per step length ``tau``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from controllers.errors import BadShape, UnknownName
from controllers.portable import SmallMatrix, exp, expm, mat_t

if TYPE_CHECKING:
    from controllers.graphs.graph import Graph
    from controllers.model.gains import CouplingGains

#: The holds by name, each with what a broadcast stands for under it until the next one: the
#: one table the command line's help, the viewer's menu, the scenario docs and every check of
#: a hold's name read. Both plants implement all of them (the continuous simulator keeps the
#: model and closed holds' values as ODE state, controllers.sim.flat_loop).
HOLDS = {
    "zoh": "the value as sent, the paper's (3.15)",
    "model": "the value propagated with the shared A",
    "closed": "also the sender's return to the point its law pulls it to",
}
HOLD_NAMES = tuple(HOLDS)
#: The hold when a scenario names none: the paper's zero-order hold.
DEFAULT_HOLD = "zoh"


def hold_help() -> str:
    """One sentence of what each hold means, for a help text or a hint."""
    return ", ".join(f"{k} ({v})" for k, v in HOLDS.items())


def resolve_hold(name, where: str = "") -> str:
    """``name`` if it is a hold; :class:`UnknownName` naming the valid ones (after ``where``,
    e.g. ``"[network] "``) else. Every check of a hold's name goes through here."""
    if not isinstance(name, str) or name not in HOLDS:
        raise UnknownName(f"{where}unknown hold {name!r}; valid holds: {', '.join(HOLD_NAMES)}",
                          name=name, valid=HOLD_NAMES)
    return name
#: Gauss-Legendre nodes and weights on [0, 1] for the integral of a time-varying gain over a
#: step (exact for polynomials of degree 9; a 0.02 s step of sin(t)/2 to about 1e-20), in
#: closed form: numpy's leggauss solves an eigenproblem through LAPACK, whose bits depend on
#: the BLAS kernel; square roots are correctly rounded everywhere
_GL_A = math.sqrt(5.0 - 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_GL_B = math.sqrt(5.0 + 2.0 * math.sqrt(10.0 / 7.0)) / 3.0
_GL_WA = (322.0 + 13.0 * math.sqrt(70.0)) / 900.0
_GL_WB = (322.0 - 13.0 * math.sqrt(70.0)) / 900.0
_GL_X = np.array([-_GL_B, -_GL_A, 0.0, _GL_A, _GL_B])
_GL_W = np.array([_GL_WB, _GL_WA, 128.0 / 225.0, _GL_WA, _GL_WB])
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


class Hold(ABC):
    """What every hold is: a rule that carries broadcast values on between broadcasts.

    Its capabilities are declared on the type, so a caller reads them instead of probing:

    - ``name``: the word of the scenario files and the command line (one of
      :data:`HOLD_NAMES`);
    - ``moves``: whether held values change between broadcasts (False: nothing to carry on);
    - ``carries_pull``: whether a broadcast also carries the sender's pull point; such a hold
      predicts a consensus law, and also provides that law's ``graph`` and ``gains`` and
      ``pull``, ``decay``, ``propagate_pair``, ``propagate_pair_inplace`` (as
      :class:`ClosedLoopHold` does).

    Values are (..., n1) arrays, vectorised over agents; ``tau`` is in seconds.
    """

    name: ClassVar[str]
    moves: ClassVar[bool]
    carries_pull: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for attr in ("name", "moves"):
            if not hasattr(cls, attr):
                raise TypeError(f"the hold {cls.__name__} must declare {attr!r}")

    @abstractmethod
    def propagate(self, values: np.ndarray, tau: float) -> np.ndarray:
        """``values`` (..., n1) held ``tau`` [s] later (a new array)."""

    @abstractmethod
    def propagate_inplace(self, values: np.ndarray, tau: float) -> None:
        """Advance ``values`` (..., n1) by ``tau`` [s] in place."""


class ZeroOrderHold(Hold):
    """``h(t) = xhat(t_k)``: the paper's (3.15)."""

    name = "zoh"
    moves = False  # held values never change between broadcasts
    carries_pull = False  # a broadcast is the estimate alone

    def propagate(self, values: np.ndarray, tau: float) -> np.ndarray:
        """``values`` (..., n1) held ``tau`` [s] later (a new array)."""
        return np.array(values, dtype=float, copy=True)

    def propagate_inplace(self, values: np.ndarray, tau: float) -> None:
        """Advance ``values`` (..., n1) by ``tau`` [s] in place (nothing to do)."""


class ModelHold(Hold):
    """``h(t) = expm(A (t - t_k)) xhat(t_k)``, with ``A`` (n1, n1) the shared nominal model."""

    name = "model"
    moves = True
    carries_pull = False

    def __init__(self, A: np.ndarray):
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or not np.all(np.isfinite(A)):
            raise BadShape(f"the {self.name} hold needs a finite square A, got shape {A.shape}")
        self.A = A
        self._cache: dict[float, np.ndarray] = {}
        self._cache_t: dict[float, SmallMatrix] = {}
        self._last_t = None  # (tau, transition_t(tau)) of the last call

    def transition(self, tau: float) -> np.ndarray:
        """(n1, n1) ``expm(A tau)``, cached per ``tau`` (rounded to 1e-12 s)."""
        key = round(float(tau), 12)
        phi = self._cache.get(key)
        if phi is None:
            if len(self._cache) > 4096:  # irregular lags (random delays): keep it bounded
                self._cache.clear()
            phi = self._cache[key] = expm(self.A * key)
            phi.setflags(write=False)
        return phi

    def transition_t(self, tau: float) -> SmallMatrix:
        """``expm(A tau)^T`` as the map ``values (..., n1) -> values @ expm(A tau)^T``
        (kernel-independent products, :class:`controllers.portable.SmallMatrix`), cached per
        ``tau`` as :meth:`transition` is."""
        last = self._last_t
        if last is not None and last[0] == tau:  # the control loop's every step: one compare
            return last[1]
        key = round(float(tau), 12)
        phi_t = self._cache_t.get(key)
        if phi_t is None:
            if len(self._cache_t) > 4096:
                self._cache_t.clear()
            phi_t = self._cache_t[key] = SmallMatrix(self.transition(tau).T)
        self._last_t = (tau, phi_t)
        return phi_t

    def propagate(self, values: np.ndarray, tau: float) -> np.ndarray:
        """``values`` (..., n1) carried ``tau`` [s] on: ``values @ expm(A tau)^T``."""
        return self.transition_t(tau)(np.asarray(values, dtype=float))

    def propagate_inplace(self, values: np.ndarray, tau: float) -> None:
        """Advance ``values`` (..., n1) by ``tau`` [s] in place."""
        values[...] = self.transition_t(tau)(values)


class ClosedLoopHold(ModelHold):
    """The model hold plus the sender's predicted return to its pull point (module docstring).

    Args:
        A: (n1, n1) the shared nominal model.
        graph: the followers' graph: who pulls whom (``a_ij``, ``gamma_i``, ``q_i``).
        gains: the coupling gains ``k_i(t)`` of the law whose return the hold predicts.

    Attributes:
        q: (N,) ``q_i = sum_j a_ij + gamma_i``, how strongly agent i is pulled.
    """

    name = "closed"
    carries_pull = True

    def __init__(self, A: np.ndarray, graph: Graph, gains: CouplingGains):
        super().__init__(A)
        if gains.n != graph.n:
            raise BadShape(f"{gains.n} coupling gains for {graph.n} followers")
        self.graph, self.gains = graph, gains
        q = graph.adjacency.sum(axis=1) + graph.pinning
        self.q = q
        # an agent that hears nobody (q = 0) has no consensus input: its pull is its own value
        self._inv_q = _inverse(q)
        self._decay_cache: dict[float, np.ndarray] = {}  # constant gains: decay per tau
        self._last_decay = None  # (tau, decay) of the last call, constant gains only
        self._full = None  # (decay, phi_t, shape, decay and phi's diagonal at that shape)

    def pull(self, own: np.ndarray, views: np.ndarray | None, x0: np.ndarray,
             idx: np.ndarray) -> np.ndarray:
        """(len(idx), n1) pull points ``r_i`` of agents ``idx`` from what they hold.

        Args:
            own: (N, n1) each agent's held value of itself (after this instant's broadcasts).
            views: (N, N, n1) what each agent holds of the others, or None when every agent
                holds ``own`` of everyone (an ideal channel).
            x0: (n1,) the live leader (heard by the pinned agents only).
            idx: (K,) int, the senders.
        """
        g = self.graph
        adj = g.adjacency[idx]
        if views is None:
            s = mat_t(adj, own)
        else:  # sum over the senders j in order
            s = np.add.reduce(adj.T[:, :, None] * np.moveaxis(views[idx], 1, 0), axis=0)
        s += g.pinning[idx, None] * np.asarray(x0, dtype=float)[None, :]
        r = s * self._inv_q[idx, None]
        alone = self.q[idx] <= 0
        if alone.any():
            r[alone] = own[idx][alone]
        return r

    def decay(self, t: float, tau: float) -> np.ndarray:
        """(N,) ``exp(-q_i int_t^{t+tau} k_i(s) ds)``: what is left of ``h_i - r_i`` after
        ``tau`` [s] from time ``t`` [s] (Gauss-Legendre for time-varying gains)."""
        last = self._last_decay
        if last is not None and last[0] == tau:  # constant gains, the loop's step again
            return last[1]
        k = self.gains.constant
        if k is not None:  # the same every step: cached per tau (read-only)
            f = self._decay_cache.get(float(tau))
            if f is None:
                if len(self._decay_cache) > 4096:
                    self._decay_cache.clear()
                f = self._decay_cache[float(tau)] = exp(-self.q * (k * tau))
                f.setflags(write=False)
            self._last_decay = (tau, f)
            return f
        integral = tau * sum(w * self.gains(t + x * tau) for x, w in zip(_GL_X, _GL_W,
                                                                          strict=True))
        return exp(-self.q * integral)

    def gain_integral(self, t: float, tau: float) -> np.ndarray:
        """(N,) ``int_t^{t+tau} k_i(s) ds`` per agent (Gauss-Legendre for time-varying gains),
        for a caller that scales it by a degree of its own (a graph that changes:
        :mod:`controllers.network.switching`)."""
        k = self.gains.constant
        if k is not None:
            return k * tau
        return tau * sum(w * self.gains(t + x * tau) for x, w in zip(_GL_X, _GL_W,
                                                                      strict=True))

    def pull_weighted(self, own: np.ndarray, views: np.ndarray, x0: np.ndarray,
                      idx: np.ndarray, weights: np.ndarray, pins: np.ndarray) -> np.ndarray:
        """(len(idx), n1) pull points ``r_i`` of agents ``idx`` on the graph in force:
        ``(sum_j w_ij views[i, j] + p_i x0) / q_i`` with ``q_i = sum_j w_ij + p_i``, the
        agent's own value where ``q_i = 0`` (nobody pulls it).

        Args:
            own: (N, n1) each agent's held value of itself; views: (N, N, n1) its copies.
            weights: (N, N) the weights in force ``[receiver, sender]``; pins: (N,) gains.
        """
        w = weights[idx]
        s = np.add.reduce(w.T[:, :, None] * np.moveaxis(views[idx], 1, 0), axis=0)
        s += pins[idx, None] * np.asarray(x0, dtype=float)[None, :]
        q = w.sum(axis=1) + pins[idx]
        # times 1 / q_i, as :meth:`pull` does: the fixed graph's bits when every link is up
        r = s * _inverse(q)[:, None]
        alone = q <= 0
        if alone.any():
            r[alone] = own[idx][alone]
        return r

    def propagate_pair(self, values: np.ndarray, pull: np.ndarray, senders, t: float,
                       tau: float) -> tuple[np.ndarray, np.ndarray]:
        """``(values, pull)`` of ``senders`` carried from ``t`` to ``t + tau`` (new arrays).

        Args:
            values, pull: (..., n1) held values and pull points whose sender is ``senders``
                (an int, or an index array broadcasting against ``values[..., 0]``).
        """
        f = self.decay(t, tau)[senders][..., None]
        return self._carried(np.asarray(values, dtype=float), np.asarray(pull, dtype=float),
                             f, tau)

    def propagate_pair_inplace(self, values: np.ndarray, pull: np.ndarray, t: float,
                               tau: float, decay: np.ndarray | None = None) -> None:
        """Advance ``values`` and ``pull`` (..., N, n1), the last agent axis being the sender,
        from ``t`` to ``t + tau`` [s] in place; ``decay`` is :meth:`decay` ``(t, tau)`` when the
        caller has it already (one evaluation of the gains for several arrays)."""
        f = self.decay(t, tau) if decay is None else decay
        phi_t = self.transition_t(tau)
        # = _carried, in place: expm(A tau) (r + f (h - r)) and expm(A tau) r
        tmp = np.subtract(values, pull)
        full = self._full
        if full is not None and full[0] is f and full[1] is phi_t and full[2] == values.shape:
            # the factors spread to the values' shape once (a product of equal shapes is
            # cheaper than a broadcast one; the same products)
            f_full, d_full = full[3], full[4]
        else:
            f_full = np.ascontiguousarray(np.broadcast_to(f[:, None], values.shape))
            d_full = (np.ascontiguousarray(np.broadcast_to(phi_t._d, values.shape))
                      if phi_t.kind == "diagonal" else None)
            if not f.flags.writeable:  # a cached decay (constant gains): keep its spread
                self._full = (f, phi_t, values.shape, f_full, d_full)
        tmp *= f_full
        tmp += pull
        if d_full is not None:  # = phi_t(tmp, out=values) and phi_t(pull, out=pull)
            np.multiply(tmp, d_full, out=values)
            np.multiply(pull, d_full, out=pull)
        else:
            phi_t(tmp, out=values)
            phi_t(pull, out=pull)

    def _carried(self, values, pull, f, tau):
        """The closed form: ``(expm(A tau) [r + f (h - r)], expm(A tau) r)`` (new arrays)."""
        phi_t = self.transition_t(tau)
        return phi_t(pull + (values - pull) * f), phi_t(pull)


def _inverse(q: np.ndarray) -> np.ndarray:
    """``1 / q`` where ``q > 0``, else 0 (an agent nobody pulls has no pull to scale)."""
    return np.where(q > 0, 1.0 / np.where(q > 0, q, 1.0), 0.0)


def make_hold(name: str, A: np.ndarray | None = None, graph: Graph | None = None,
              gains: CouplingGains | None = None) -> Hold:
    """The hold called ``name`` (one of :data:`HOLD_NAMES`), ready to use.

    Args:
        name: ``"zoh"``, ``"model"`` or ``"closed"``.
        A: (n1, n1) the agents' shared nominal model; needed by ``"model"`` and ``"closed"``
            (a plant without one offers ``"zoh"`` only).
        graph, gains: the law's graph and coupling gains; needed by ``"closed"``, which
            predicts that law (:class:`ClosedLoopHold`).

    Raises:
        UnknownName: ``name`` is not a hold, or not one this plant can have.
    """
    if resolve_hold(name) == "zoh":
        return ZeroOrderHold()
    if A is None:
        raise UnknownName(f"hold = {name!r} needs the agents' nominal model A, and this "
                          "plant has none; valid here: \"zoh\"", name, ("zoh",))
    if name == "model":
        return ModelHold(A)
    if graph is None or gains is None:
        raise UnknownName(f"hold = {name!r} predicts the consensus law: it needs the law's "
                          "graph and coupling gains; valid without them: \"zoh\", \"model\"",
                          name, ("zoh", "model"))
    return ClosedLoopHold(A, graph, gains)
