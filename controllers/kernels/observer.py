"""The observer's fast twin: ``substeps`` RK4 steps of the packed observer (3.4)-(3.5) and
its finite check in one compiled call. Must equal the plain
:meth:`controllers.observer.adaptive.Observer.step_inplace` bit for bit (tests/test_jit.py)."""

from __future__ import annotations

import math

import numpy as np

from controllers import kernels
from controllers.errors import BadShape
from controllers.observer.adaptive import Observer


@kernels.twin_of(Observer, attrs=("_step", "_finite", "_terms"))
class FastObserver(Observer):
    """:class:`Observer` whose step and finite check are compiled."""

    # (the kernel's terms are made with the buffers, which are rebuilt, not copied)
    def _attach(self) -> None:
        self._step = kernels.compiled(observer_rk4)  # None: the plain step
        self._finite = kernels.compiled(all_finite)
        self._terms = None  # the kernel's terms, made with the buffers

    def all_finite(self) -> bool:
        if self._finite is not None:
            return self._finite(self._sT)
        return super().all_finite()

    def _kernel_terms(self, b: dict) -> dict:
        """The packed map's terms without the padding (a = b = the row of ones), entry after
        entry, and each stage's coefficients for them: the kernel's form of the buffers."""
        kt = self._terms
        if kt is not None and kt["buffers"] is b and kt["h"] == b["h"]:
            return kt
        if kt is None or kt["buffers"] is not b:
            A, a_idx, b_idx = b["live"], b["a_idx"], b["b_idx"]
            S = self._sT.shape[0]
            one = S + self.system.n2 + self._n1
            real = a_idx != one  # (R, A): the padding is each entry's trailing terms
            cols = [np.flatnonzero(real[:, e]) for e in range(A)]
            terms = [(q, e) for e in range(A) for q in cols[e]]
            kt = {
                "buffers": b, "h": None, "terms": terms,
                "off": np.cumsum([0] + [len(q) for q in cols]).astype(np.int64),
                "ta": np.array([a_idx[q, e] for q, e in terms], dtype=np.int64),
                "tb": np.array([-1 if b_idx[q, e] == one else b_idx[q, e] for q, e in terms],
                               dtype=np.int64),
                "w4": np.array([1.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, 1.0]),
            }
        q_e = tuple(np.array(v, dtype=np.int64).reshape(-1) for v in
                    zip(*kt["terms"], strict=True)) if kt["terms"] else None
        kt["coef4"] = np.ascontiguousarray(np.stack([
            c.reshape(b["coef"].shape)[q_e] if q_e else np.zeros((0, self.n))
            for c, _ in b["stages"]]))
        kt["h"] = b["h"]
        self._terms = kt
        return kt

    def step_inplace(self, y, u, dt, substeps=1):
        """:meth:`Observer.step_inplace` in one compiled call; returns whether every new
        estimate is finite."""
        if self._step is None:
            return super().step_inplace(y, u, dt, substeps)
        b = self._stage_buffers(dt / substeps)
        kt = self._kernel_terms(b)
        # the kernel reads y and u unchecked: their shapes and type are checked here
        if y.shape != b["Ey"].shape or u.shape != b["Eu"].shape:
            raise BadShape(f"the observer step needs y {b['Ey'].shape} and u "
                           f"{b['Eu'].shape}, got {y.shape} and {u.shape}")
        if y.dtype != np.float64 or u.dtype != np.float64:
            y, u = np.asarray(y, dtype=np.float64), np.asarray(u, dtype=np.float64)
        out = np.empty_like(self._sT)
        finite = self._step(self._sT, y, u, b["E"], kt["ta"], kt["tb"], kt["off"],
                            kt["coef4"], kt["w4"], substeps, out, b["K4"])
        self._adopt(out)
        return finite


def observer_rk4(s, y, u, E, ta, tb, off, coef, W4, substeps, out, K):
    """``substeps`` RK4 steps of the packed observer, as :meth:`Observer.step_inplace`.

    Args:
        s: (S, N) the packed state ``[xhat, dhat, vec(Dhat)]``, agents along the columns.
        y, u: (N, n2) and (N, n1), the held measurement and input.
        E: (S + n2 + n1 + 1, N) the features' buffer ``[stage state, y, u, 1]``, whose last
            row is ones; ``y`` and ``u`` are written into it, its first S rows overwritten.
        ta, tb: (T,) int, the rows of ``E`` of both factors of each term (``tb < 0``: the
            factor is the row of ones), the terms of entry ``a`` at ``off[a]:off[a + 1]``
            (``off`` (A + 1,)) for the first A entries of the derivative, in order, the
            numpy code's zero padding left out.
        coef: (4, T, N) each stage's coefficients, already times its step
            (``h/2, h/2, h, h/6``).
        W4: (4,) the weights of the scaled stages in the increment (1/3, 2/3, 1/3, 1).
        substeps: the RK4 steps.
        out: (S, N) where the new state is written (may not be ``s``).
        K: (4, S, N) scratch for the stages; its rows A.. must be zero (they stay zero).

    The numpy code's sums are ``np.add.reduce`` over a leading axis, which starts from +0:
    ``((0 + T0) + T1) + ...``. That is the sum from the first term, ``+ 0`` at the end (the
    two differ only where every term is -0, which the first gives as -0 and the second as
    +0); the padding's terms ``(0 * 1) * 1 = +0`` change nothing more, and a factor of one
    multiplies exactly. So per entry the derivative is ``sum_q (coef_q * E[ta_q]) *
    E[tb_q] + 0``, the stage state ``s + K[stage - 1]`` over all S rows (``+ 0`` on the rows
    not computed, as the numpy code adds its zero rows), the increment ``(((W0 K0 + W1 K1)
    + W2 K2) + W3 K3) + 0`` and the new state ``s + increment`` (``+ 0`` past A).

    Returns:
        True when every entry of the new state is finite.
    """
    S, n = s.shape
    A = off.shape[0] - 1
    n2, n1 = y.shape[1], u.shape[1]
    for c in range(n):
        for k in range(n2):
            E[S + k, c] = y[c, k]
        for k in range(n1):
            E[S + n2 + k, c] = u[c, k]
    out[:, :] = s
    for _ in range(substeps):
        for st in range(4):
            if st == 0:
                for r in range(S):
                    for c in range(n):
                        E[r, c] = out[r, c]
            else:
                for r in range(S):
                    for c in range(n):
                        E[r, c] = out[r, c] + K[st - 1, r, c]
            for a in range(A):  # each agent's sum in term order (agents innermost)
                lo, hi = off[a], off[a + 1]
                if lo == hi:
                    for c in range(n):
                        K[st, a, c] = 0.0
                    continue
                for q in range(lo, hi):
                    i, j = ta[q], tb[q]
                    for c in range(n):
                        term = coef[st, q, c] * E[i, c]
                        if j >= 0:
                            term = term * E[j, c]
                        K[st, a, c] = term if q == lo else K[st, a, c] + term
                for c in range(n):
                    K[st, a, c] = K[st, a, c] + 0.0
        for r in range(S):
            for c in range(n):
                if r < A:
                    inc = ((((W4[0] * K[0, r, c] + W4[1] * K[1, r, c]) + W4[2] * K[2, r, c])
                            + W4[3] * K[3, r, c]) + 0.0)
                else:
                    inc = 0.0
                out[r, c] = out[r, c] + inc
    for r in range(S):  # whether every estimate is still finite (Observer.all_finite)
        for c in range(n):
            if not math.isfinite(out[r, c]):
                return False
    return True


def all_finite(a):
    """True when every entry of the 2-D array ``a`` is finite."""
    for r in range(a.shape[0]):
        for c in range(a.shape[1]):
            if not math.isfinite(a[r, c]):
                return False
    return True


