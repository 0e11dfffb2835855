"""The law's fast twin: (3.15) of :class:`controllers.law.consensus.ConsensusLaw` in one
compiled call (:func:`law_kernel`), and with compiled kernels off, for a small team, in Python
floats. Must equal :meth:`ConsensusLaw.__call__` and :meth:`ConsensusLaw.with_weights` bit for
bit (for N <= :data:`SMALL_LAW` the sums start from their first term, as the Python path's do:
where every term is -0 the sum is -0; the plain numpy sum starts from +0): tests/test_consensus.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import kernels
from controllers.law.consensus import ConsensusLaw, LawTerms

#: The largest team whose law is evaluated in Python floats (:meth:`FastConsensusLaw._call_rows`).
SMALL_LAW = 8
#: The largest team whose weighted law (:meth:`ConsensusLaw.with_weights`) the compiled
#: kernel evaluates: numpy's row sum of the weights is pairwise in blocks up to this length
#: (its ``PW_BLOCKSIZE``), recursive past it (left to numpy).
PAIRWISE_BLOCK = 128
#: ``views`` of :func:`law_kernel` on the fixed graph (not read).
_NO_VIEWS = np.zeros((1, 1, 1))


@dataclass(frozen=True)
class FastTerms:
    """The twin's forms of :class:`LawTerms`: ``rows`` ``(lap, gamma, k)`` as lists (``k``
    None when all one or varying) for the Python path; ``lap``, ``pins``, ``k`` C-ordered
    float arrays and ``scale`` (multiply by the gains) for :func:`law_kernel`."""

    of: LawTerms
    rows: tuple
    lap: np.ndarray
    pins: np.ndarray
    k: np.ndarray
    scale: bool

    @classmethod
    def make(cls, tm: LawTerms) -> FastTerms:
        g, k = tm.graph, tm.gains.constant
        return cls(tm, (tm.lap.tolist(), g.pinning.tolist(),
                        None if tm.kcol is None else k.tolist()),
                   np.ascontiguousarray(tm.lap, dtype=float),
                   np.ascontiguousarray(g.pinning, dtype=float),
                   np.ascontiguousarray(k if tm.kcol is not None else g.pinning, dtype=float),
                   k is None or tm.kcol is not None)


@kernels.twin_of(ConsensusLaw, attrs=("_kernel",))
class FastConsensusLaw(ConsensusLaw):
    """:class:`ConsensusLaw` with (3.15) compiled, or in Python floats for a small team."""

    def _attach(self) -> None:
        self._kernel = kernels.compiled(law_kernel)  # None: the Python paths
        self._fast_terms = None

    def fast_terms(self) -> FastTerms:
        tm = self.terms()
        ft = self._fast_terms
        if ft is None or ft.of is not tm:
            ft = self._fast_terms = FastTerms.make(tm)
        return ft

    def _kernel_args(self, dhat: np.ndarray) -> tuple:
        """The cancellation's arguments of :func:`law_kernel`:
        ``(comp, dhat, K, idx, coef, cnt, cap, lim)``."""
        lim = self.compensation_limit
        return ((self.compensate, dhat, self._E1T.M.shape[0]) + self._E1T.term_arrays()
                + ((False, 1.0) if lim is None else (True, float(lim))))

    def __call__(self, t, held, x0, dhat):
        """:meth:`ConsensusLaw.__call__`: one call of :func:`law_kernel` when compiled kernels
        are on (a new array each call), else :meth:`_call_rows` (N <= SMALL_LAW) or the plain
        numpy path."""
        ft = self.fast_terms()
        if self._kernel is not None:
            try:
                out = np.empty(held.shape)
                self._kernel(ft.lap, False, ft.pins, held, _NO_VIEWS, x0,
                             ft.k if self.gains.constant is not None else self.gains(t),
                             ft.scale, self.graph.n > SMALL_LAW, *self._kernel_args(dhat), out)
                return out
            except ValueError:  # shapes the kernel does not take: the Python paths decide
                pass
        if self.graph.n <= SMALL_LAW:
            return self._call_rows(t, held, x0, dhat, ft)
        return super().__call__(t, held, x0, dhat)

    def with_weights(self, t, own, views, x0, dhat, weights, pins):
        """:meth:`ConsensusLaw.with_weights` in one call of :func:`law_kernel` (for C-ordered
        float64 weights of up to PAIRWISE_BLOCK followers, whose numpy row sum it
        reproduces), else the plain numpy code."""
        n = own.shape[0]
        if (self._kernel is not None and n <= PAIRWISE_BLOCK and weights.flags.c_contiguous
                and weights.dtype == np.float64):
            try:
                out = np.empty(own.shape)
                self._kernel(weights, True, pins, own, views, x0, self.gains(t), True, True,
                             *self._kernel_args(dhat), out)
                return out
            except ValueError:  # shapes the kernel does not take: the numpy code decides
                pass
        return super().with_weights(t, own, views, x0, dhat, weights, pins)

    def _call_rows(self, t, held, x0, dhat, terms) -> np.ndarray:
        """:meth:`ConsensusLaw.__call__` in Python floats for a small team (up to :data:`SMALL_LAW`
        followers, where numpy's call overhead outweighs the N^2 n1 products): the same operations
        in the same order, so the same values (tests/test_consensus.py; a sum whose every term is -0
        is -0 here, +0 there). Per follower i and component k: ``sum_j lap[i][j] held[j][k]`` from j
        = 0 (the zero entries too, as the array reduction adds them), ``+ gamma_i x0[k]``, times
        ``k_i``, minus the (capped) cancellation."""
        lap, pin, kl = terms.rows
        h, x = held.tolist(), x0.tolist()
        n, cols = len(h), range(len(x))
        if self.gains.constant is None:  # gains that vary in time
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


def law_kernel(lap, weighted, pins, own, views, x0, gains, scale, zero_start, comp, dhat,
               K, idx, coef, cnt, cap, lim, out):
    """Into ``out`` (N, n1) (a new array from the caller): the law's input, as
    :meth:`FastConsensusLaw.__call__` (``weighted`` False) or :meth:`ConsensusLaw.with_weights`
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
