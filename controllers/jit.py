"""Compiled kernels of the control step (numba), and the switch that turns them off.

A team of 4 to 8 robots has arrays of 4 to 90 numbers, so the control step's numpy code
spends its time in the dispatch of each numpy call (about a microsecond each, whatever the
size), not in arithmetic (docs/performance.md). The kernels here are the same operations,
in the same order, on the same IEEE doubles as the numpy code they stand in for, written as
loops that numba compiles once per machine (cached in ``__pycache__``). Bit for bit:

- every product and sum is one IEEE operation in the numpy code's order (sums over terms
  left to right, from the first term, as ``np.add.reduce`` over a leading axis does);
- numba is called without ``fastmath``, so LLVM may neither fuse a product into a sum nor
  reorder a sum (no ``contract``, no ``reassoc``), on any CPU; vectorising a loop over the
  agents keeps each agent's operations;
- no kernel calls a transcendental function (``exp``, ``sin``, ...): those stay in numpy or
  Python, whose results are the published ones.

Each kernel is a plain Python function below, so it also runs uncompiled (the tests call it
so, against the numpy path, and against the compiled one). :func:`kernel` gives the
compiled function, or None when compiled kernels are off: ``DETC_JIT=0`` in the
environment, or numba not importable. Every caller keeps its numpy path for None, so a run
is the same bits with or without them (``tests/test_jit.py``).

numba is imported on the first :func:`kernel` call (about 0.3 s), never by ``import detc``;
compiling a kernel takes a second or two the first time on a machine, then it is read from
the cache.
"""

from __future__ import annotations

import contextlib
import math
import os

ENV = "DETC_JIT"
_compiled: dict = {}
_numba = None  # the module, False when it cannot be imported


def enabled() -> bool:
    """True when compiled kernels are used: ``DETC_JIT`` is not ``0`` (or ``off``, ``false``,
    ``no``) and numba can be imported."""
    global _numba
    if os.environ.get(ENV, "1").strip().lower() in ("0", "off", "false", "no"):
        return False
    if _numba is None:
        try:
            import numba
        except ImportError:
            _numba = False
        else:
            _numba = numba
    return _numba is not False


@contextlib.contextmanager
def turned_off():
    """Within the block compiled kernels are off (``DETC_JIT=0``) for what is built and run
    there; the setting before is restored after it. (A kernel is fetched when its object is
    made or first used, so an object made inside keeps its numpy path afterwards.)"""
    before = os.environ.get(ENV)
    os.environ[ENV] = "0"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = before


def compiled(func):
    """``func`` compiled by numba (once per process; the machine code is cached on disk), or
    None when compiled kernels are off (:func:`enabled`). ``func`` is a plain Python function
    of arrays and numbers, written with loops, that numba can compile in nopython mode."""
    if not enabled():
        return None
    key = (func.__module__, func.__qualname__)
    if key not in _compiled:
        _compiled[key] = _numba.njit(cache=True, nogil=True)(func)
    return _compiled[key]


def kernel(name: str):
    """:func:`compiled` of the kernel ``name`` of this module, or None when compiled kernels
    are off."""
    func = _KERNELS.get(name)
    if func is None:
        raise KeyError(f"no kernel {name!r}; the kernels: {sorted(_KERNELS)}")
    return compiled(func)


# -- the observer ---------------------------------------------------------------------------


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


_KERNELS = {f.__name__: f for f in (observer_rk4, all_finite)}

__all__ = ["ENV", "compiled", "enabled", "kernel", "turned_off"]
