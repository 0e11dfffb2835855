"""Row kernels of the sampled loop: the squared error rows and one row times a small matrix.
Each must equal its plain function bit for bit: :func:`diff_row_sq` the loop's
``_row_sq(a - b)`` (:mod:`controllers.sim.loop`), :func:`small_matrix_row`
:meth:`controllers.portable.SmallMatrix.rows` of one row (tests/test_jit.py)."""

from __future__ import annotations


def diff_row_sq(a, b, out):
    """``out[i] = |a_i - b_i|^2`` of (N, n) rows: :func:`_row_sq` of ``a - b`` (each
    difference, its square, their sum column after column from the first), compiled by
    :mod:`controllers.kernels`."""
    for i in range(a.shape[0]):
        d = a[i, 0] - b[i, 0]
        acc = d * d
        for k in range(1, a.shape[1]):
            d = a[i, k] - b[i, k]
            acc = acc + d * d
        out[i] = acc


def small_matrix_row(x, idx, coef, cnt, out):
    """``out = x @ M`` for one row ``x`` (K,), as :meth:`SmallMatrix.rows` evaluates it: per
    output column the sum of its nonzero terms from the first (``SmallMatrix.term_arrays``),
    +0 for a column without any; compiled by :mod:`controllers.kernels`."""
    for j in range(out.shape[0]):
        c = cnt[j]
        if c == 0:
            out[j] = 0.0
            continue
        acc = x[idx[j, 0]] * coef[j, 0]
        for q in range(1, c):
            acc = acc + x[idx[j, q]] * coef[j, q]
        out[j] = acc
