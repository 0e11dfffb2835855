"""The leader-follower consensus law (3.15) with disturbance cancellation.

For follower i::

    u_i = k_i(t) [ sum_j a_ij (xhat_j(t_k^j) - xhat_i(t_k^i)) + gamma_i (x0(t) - xhat_i(t_k^i)) ]
          - E1 dhat_i(t)

``k_i(t)`` multiplies both the neighbour sum and the pinning term, as (3.18) and the Zeno
proof (3.29) show (docs/paper.md, reading 2). Agent i uses its neighbours' *broadcast* estimates,
its own last broadcast, its own live disturbance estimate and, when pinned, the live leader.
"""

from __future__ import annotations

import math

import numpy as np

from . import jit
from .errors import BadShape, BadValue
from .gains import CouplingGains
from .graph import Graph
from .portable import SmallMatrix, mat_t
from .system import LinearSystem

#: The largest team whose law is evaluated in Python floats (:meth:`ConsensusLaw._call_rows`).
SMALL_LAW = 8
#: The largest team whose weighted law (:meth:`ConsensusLaw.with_weights`) the compiled
#: kernel evaluates: numpy's row sum of the weights is pairwise in blocks up to this length
#: (its ``PW_BLOCKSIZE``), recursive past it (left to numpy).
PAIRWISE_BLOCK = 128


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
    links, :mod:`controllers.switching`): ``z_i = sum_j w_ij (views[i, j] - own_i) +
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


def law_kernel(lap, weighted, pins, own, views, x0, gains, scale, zero_start, comp, dhat,
               K, idx, coef, cnt, cap, lim, out):
    """Into ``out`` (N, n1) (a new array from the caller): the law's input, as
    :meth:`ConsensusLaw.__call__` (``weighted`` False) or :meth:`ConsensusLaw.with_weights`
    (True) computes it, in one compiled call. (Nothing is returned: a kernel that returns an
    array pays for boxing it every call.)

    Args:
        lap: (N, N) ``lap[i, j]`` (fixed: ``L = A - diag(A 1 + gamma)``, made once per graph);
            weighted: the weights ``W [receiver, sender]``, C-ordered, N <= PAIRWISE_BLOCK.
        pins: (N,) ``gamma_i`` (fixed) or the pins in force ``p_i`` (weighted).
        own: (N, n1) the held values (fixed: ``held``; weighted: ``own``).
        views: (N, N, n1) weighted: ``views[i, j]``, what i holds of j (unused when fixed).
        x0: (n1,) the leader; gains: (N,) ``k_i`` (used when ``scale``).
        scale: multiply by the gains (False: constant gains all 1, which the numpy code skips).
        zero_start: each sum over j starts from numpy's reduction identity ``0.0 +`` (the
            numpy paths: ``_call_arrays`` and ``with_weights``) rather than from its first
            term (``_call_rows``, N <= SMALL_LAW): ``0.0 + (-0.0)`` is ``+0.0``.
        comp: subtract the cancellation ``E1 dhat_i``; dhat: (N, m).
        K, idx, coef, cnt: ``E1^T (K, P)`` by its nonzero terms
            (:meth:`controllers.portable.SmallMatrix.term_arrays`): output column c the sum
            of ``dhat[i, idx[c, q]] * coef[c, q]`` over ``q < cnt[c]`` in order, an empty
            column ``+0.0``; ``idx, coef (P, T)``, ``cnt (P,)``.
        cap, lim: cap each row's cancellation norm at ``lim`` (``compensation_limit``).

    The same IEEE operations in the same order as the numpy/Python code (no FMA: numba
    without fastmath):

    - weighted only, ``Lw = W - diag(W 1 + p)``: numpy's ``W.sum(axis=1)`` on a C-ordered
      row is ``0.0 + pairwise(row)`` (a sum from -0.0 for fewer than 8 terms; else 8
      accumulators seeded with the first 8 terms, each adding every 8th term, combined
      ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``, then the remainder in order),
      ``+ p_i``; off the diagonal ``w - 0.0`` (the zeros of ``np.diag``);
    - ``z_ik = sum_j L[i, j] V[j, i, k]`` from j = 0 (``V`` the held value, or for
      weighted ``views[i, j]`` with ``own_i`` at j = i), as ``np.add.reduce`` over the
      leading axis adds its rows one after the other (from the identity 0.0) and
      ``_call_rows`` from its first term; ``+ gamma_i x0_k``; times ``k_i`` (``z * k``
      fixed as ``z *= kcol``, ``k * z`` weighted as ``gains(t)[:, None] * z``);
    - :meth:`ConsensusLaw.cancellation` / ``_cancellation_rows``: each column the sum of its
      nonzero terms (as ``SmallMatrix``: a diagonal's one product, a selection's ``x * 1``
      which is ``x``); the cap: ``|c_i|^2 = c_i0 c_i0 + c_i1 c_i1 + ...`` in order,
      ``sqrt`` (correctly rounded), and only when some row is over ``lim``, every row times
      ``min(1, lim / max(|c_i|, 1e-300))`` with NaN in, NaN out (np.minimum/np.maximum);
    - ``z - c``.

    Raises ValueError for shapes other than these (the numpy code's broadcasting, or its
    error, is left to it: the callers then run it).
    """
    n, n1 = own.shape
    P = cnt.shape[0]
    if (n == 0 or lap.shape[0] != n or lap.shape[1] != n or pins.shape[0] != n
            or x0.shape[0] != n1 or (scale and gains.shape[0] != n)
            or (weighted and (views.shape[0] != n or views.shape[1] != n
                              or views.shape[2] != n1))
            or (comp and (dhat.shape[0] != n or dhat.shape[1] != K or P != n1))):
        raise ValueError("law_kernel: shapes it does not take")
    L = np.empty((n, n))
    if weighted:
        for i in range(n):
            if n < 8:
                s = -0.0
                for j in range(n):
                    s = s + lap[i, j]
            else:
                r0, r1, r2, r3 = lap[i, 0], lap[i, 1], lap[i, 2], lap[i, 3]
                r4, r5, r6, r7 = lap[i, 4], lap[i, 5], lap[i, 6], lap[i, 7]
                j = 8
                stop = n - n % 8
                while j < stop:
                    r0 = r0 + lap[i, j]
                    r1 = r1 + lap[i, j + 1]
                    r2 = r2 + lap[i, j + 2]
                    r3 = r3 + lap[i, j + 3]
                    r4 = r4 + lap[i, j + 4]
                    r5 = r5 + lap[i, j + 5]
                    r6 = r6 + lap[i, j + 6]
                    r7 = r7 + lap[i, j + 7]
                    j += 8
                s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                while j < n:
                    s = s + lap[i, j]
                    j += 1
            d = (0.0 + s) + pins[i]
            for j in range(n):
                L[i, j] = lap[i, j] - (d if j == i else 0.0)
    else:
        for i in range(n):
            for j in range(n):
                L[i, j] = lap[i, j]
    for i in range(n):
        for k in range(n1):
            v = views[i, 0, k] if weighted and i != 0 else own[0, k]
            acc = L[i, 0] * v
            if zero_start:
                acc = 0.0 + acc
            for j in range(1, n):
                v = views[i, j, k] if weighted and i != j else own[j, k]
                acc = acc + L[i, j] * v
            acc = acc + pins[i] * x0[k]
            if scale:
                acc = gains[i] * acc if weighted else acc * gains[i]
            out[i, k] = acc
    if not comp:
        return
    c = np.empty((n, P))
    for i in range(n):
        for col in range(P):
            m = cnt[col]
            if m == 0:
                acc = 0.0
            else:
                acc = dhat[i, idx[col, 0]] * coef[col, 0]
                for q in range(1, m):
                    acc = acc + dhat[i, idx[col, q]] * coef[col, q]
            c[i, col] = acc
    if cap:
        norms = np.empty(n)
        over = False
        for i in range(n):
            acc = c[i, 0] * c[i, 0]
            for col in range(1, P):
                acc = acc + c[i, col] * c[i, col]
            nv = math.sqrt(acc)
            norms[i] = nv
            if nv > lim:
                over = True
        if over:
            for i in range(n):
                nv = norms[i]
                f = lim / (nv if nv != nv or nv >= 1e-300 else 1e-300)
                if not (f != f or f < 1.0):
                    f = 1.0
                for col in range(P):
                    c[i, col] = c[i, col] * f
    for i in range(n):
        for k in range(n1):
            out[i, k] = out[i, k] - c[i, k]
    return


#: ``views`` of :func:`law_kernel` on the fixed graph (not read).
_NO_VIEWS = np.zeros((1, 1, 1))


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
        self._kernel = jit.compiled(law_kernel)  # None: the numpy/Python paths
        self.graph = graph
        self._terms = None  # what __call__ precomputes from the graph and the gains
        self.gains = gains
        self.compensate = compensate
        if compensation_limit is not None and not compensation_limit > 0:
            raise BadValue(f"compensation_limit must be > 0 or None, got {compensation_limit}")
        self.compensation_limit = compensation_limit

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_kernel"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._kernel = jit.compiled(law_kernel)  # (this process's compiled kernel)

    def _kernel_args(self, dhat: np.ndarray) -> tuple:
        """The cancellation's arguments of :func:`law_kernel`:
        ``(comp, dhat, K, idx, coef, cnt, cap, lim)``."""
        lim = self.compensation_limit
        return ((self.compensate, dhat, self._E1T.M.shape[0]) + self._E1T.term_arrays()
                + ((False, 1.0) if lim is None else (True, float(lim))))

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

    def __call__(
        self, t: float, held: np.ndarray, x0: np.ndarray, dhat: np.ndarray
    ) -> np.ndarray:
        """(N, n1) inputs at time ``t`` [s] from ``held (N, n1)``, ``x0 (n1,)``, ``dhat (N, m)``.

        The disagreement is computed as ``-(L + Gamma) held + gamma x0`` (one product with a
        matrix made once per graph): :func:`disagreement` up to rounding (checked against
        the plain references in tests/reference_impl.py). One call of the compiled
        :func:`law_kernel` when compiled kernels are on (a new array each call, as the Python
        paths give), else :meth:`_call_rows` (N <= SMALL_LAW) or :meth:`_call_arrays`; the
        same bits either way (tests/test_consensus.py).
        """
        terms = self._terms
        if terms is None or terms[0] is not self.graph or terms[1] is not self.gains:
            # the graph is frozen (read-only arrays) and constant gains are read-only, so
            # these hold while the same objects are in use
            g, k = self.graph, self.gains.constant
            lap = g.adjacency - np.diag(g.adjacency.sum(axis=1) + g.pinning)
            kcol = None if k is None or np.all(k == 1.0) else k[:, None]
            terms = self._terms = (
                g, self.gains, lap, g.pinning[:, None], k is not None, kcol,
                np.ascontiguousarray(lap.T[:, :, None]),  # (j, i, 1): lap[i, j]
                (lap.tolist(), g.pinning.tolist(), None if kcol is None else k.tolist()),
                # law_kernel's: lap, gamma, the constant gains (or a stand-in), scale
                (np.ascontiguousarray(lap, dtype=float),
                 np.ascontiguousarray(g.pinning, dtype=float),
                 np.ascontiguousarray(k if kcol is not None else g.pinning, dtype=float),
                 k is None or kcol is not None))
        if self._kernel is not None:
            lap_c, pin_c, k_c, scale = terms[8]
            try:
                out = np.empty(held.shape)
                self._kernel(lap_c, False, pin_c, held, _NO_VIEWS, x0,
                             k_c if terms[4] else self.gains(t), scale,
                             self.graph.n > SMALL_LAW, *self._kernel_args(dhat), out)
                return out
            except ValueError:  # shapes the kernel does not take: the Python paths decide
                pass
        if self.graph.n <= SMALL_LAW:
            return self._call_rows(t, held, x0, dhat, terms)
        return self._call_arrays(t, held, x0, dhat, terms)

    def _call_arrays(self, t, held, x0, dhat, terms) -> np.ndarray:
        """:meth:`__call__` in numpy, for any team."""
        _, _, lap, pin, constant, kcol, lap_t3, *_ = terms
        # = mat_t(lap, held): the sum over j of lap[:, j] held[j] in order
        z = np.add.reduce(lap_t3 * held[:, None, :], axis=0)
        z += pin * x0
        if not constant:
            z *= self.gains(t)[:, None]
        elif kcol is not None:
            z *= kcol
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

        With compiled kernels on, one call of :func:`law_kernel` (for C-ordered float64
        weights of up to PAIRWISE_BLOCK followers, whose numpy row sum it reproduces): the
        same bits as the numpy code below.
        """
        n = own.shape[0]
        if (self._kernel is not None and n <= PAIRWISE_BLOCK and weights.flags.c_contiguous
                and weights.dtype == np.float64):
            # (numpy's row sum of a C-ordered float array is what law_kernel reproduces)
            try:
                out = np.empty(own.shape)
                self._kernel(weights, True, pins, own, views, x0, self.gains(t), True, True,
                             *self._kernel_args(dhat), out)
                return out
            except ValueError:  # shapes the kernel does not take: the numpy code decides
                pass
        lap = weights - np.diag(weights.sum(axis=1) + pins)
        V = np.moveaxis(views, 1, 0).copy()  # V[j, i]: what receiver i holds of sender j
        V[np.arange(n), np.arange(n)] = own
        z = np.add.reduce(np.ascontiguousarray(lap.T)[:, :, None] * V, axis=0)
        z += pins[:, None] * x0
        u = self.gains(t)[:, None] * z
        if self.compensate:
            u -= self.cancellation(dhat)
        return u

    def _call_rows(self, t, held, x0, dhat, terms) -> np.ndarray:
        """:meth:`_call_arrays` in Python floats for a small team (up to :data:`SMALL_LAW`
        followers, where numpy's call overhead outweighs the N^2 n1 products): the same
        operations in the same order, so the same bits (tests/test_consensus.py). Per
        follower i and component k: ``sum_j lap[i][j] held[j][k]`` from j = 0 (the zero
        entries too, as the array reduction adds them), ``+ gamma_i x0[k]``, times ``k_i``,
        minus the (capped) cancellation."""
        lap, pin, kl = terms[7]
        h, x = held.tolist(), x0.tolist()
        n, cols = len(h), range(len(x))
        if not terms[4]:  # gains that vary in time
            kl = self.gains(t).tolist()
        z = []
        for i in range(n):
            row, p = lap[i], pin[i]
            zi = []
            for k in cols:
                acc = row[0] * h[0][k]
                for j in range(1, n):
                    acc = acc + row[j] * h[j][k]
                zi.append(acc + p * x[k])
            if kl is not None:
                zi = [v * kl[i] for v in zi]
            z.append(zi)
        if self.compensate:
            c = self._cancellation_rows(dhat.tolist())
            z = [[a - b for a, b in zip(zr, cr, strict=True)] for zr, cr in
                 zip(z, c, strict=True)]
        return np.array(z, dtype=float).reshape(held.shape)

    def _cancellation_rows(self, dhat: list) -> list:
        """:meth:`cancellation` of rows of Python floats (the same values)."""
        c = self._E1T.rows(dhat)
        lim = self.compensation_limit
        if lim is None:
            return c
        norms = []
        for row in c:
            acc = row[0] * row[0]
            for v in row[1:]:
                acc = acc + v * v
            norms.append(math.sqrt(acc))
        if True not in [v > lim for v in norms]:
            return c
        out = []
        for row, nv in zip(c, norms, strict=True):
            # np.minimum(1, lim / np.maximum(norm, 1e-300)), NaN in, NaN out
            f = lim / (nv if nv != nv or nv >= 1e-300 else 1e-300)
            f = f if f != f or f < 1.0 else 1.0
            out.append([v * f for v in row])
        return out

    def with_views(self, t: float, own: np.ndarray, views: np.ndarray, x0: np.ndarray,
                   dhat: np.ndarray) -> np.ndarray:
        """(N, n1) inputs when each receiver holds its own copies of its neighbours
        (:func:`disagreement_views`); equal to :meth:`__call__` up to rounding when every
        ``views[i, j]`` is ``own[j]``."""
        u = self.gains(t)[:, None] * disagreement_views(self.graph, own, views, x0)
        if self.compensate:
            u -= self.cancellation(dhat)
        return u
