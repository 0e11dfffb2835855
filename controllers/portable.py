"""Floating-point operations whose bits do not depend on the machine's kernels.

A run gives the same numbers bit for bit on another x86-64 machine only if every operation
that makes them gives the same bits there. ``benchmarks/kernel_prims.py`` measures, in a
subprocess per kernel setting, which primitive operations do not:

* products through BLAS (``@``, ``np.dot``, ``np.matmul``, ``scipy.linalg``): OpenBLAS picks
  its kernel per CPU (``OPENBLAS_CORETYPE``), and the kernels differ in FMA use and
  summation order;
* numpy's complex multiply (its AVX2 loops use FMA, the baseline loops do not:
  ``NPY_DISABLE_CPU_FEATURES=X86_V3``);
* numpy's float64 transcendental ufuncs (``np.sin``, ``np.exp``, ``np.arctan2``, ...) and the
  ``math`` module's (``math.sin``, ``math.exp``, ``math.pow``, ...): glibc's libm, whose FMA
  or SSE2 variant glibc picks per CPU (``GLIBC_TUNABLES=glibc.cpu.hwcaps``); on AVX-512
  machines numpy's own SVML loops (which an AVX2 machine cannot be made to run);
* ``scipy.linalg.expm``, ``np.linalg.solve`` / ``eigvals`` and ``scipy.signal.place_poles``
  (LAPACK on top of BLAS; ``np.polynomial.legendre.leggauss`` is an eigenproblem too).

What does not: one IEEE operation per element, whatever the SIMD width: numpy's elementwise
``+ - * /``, ``sqrt``, comparisons, ``rint``, ``ldexp``, ``where``, ``take``, and Python's own
float arithmetic. numpy's reductions (``np.add.reduce`` over either axis, ``np.sum``,
``np.mean``, ``np.linalg.norm`` of a vector, ``np.einsum`` of elementwise products) gave the
same bits under every setting measured, but their order over the inner axis is numpy's
choice; the products here sum over an outer axis, one row after the other, or term by term
in Python. This module writes the few operations a robot run needs in those alone, in a
fixed order:

* :func:`mat`, :func:`mat_t` and :class:`SmallMatrix`: small matrix products as sums of
  elementwise products; :func:`expm`: the matrix exponential by scaling and squaring a
  Taylor series, in Python floats;
* :func:`sin_cos`, :func:`exp`, :func:`atan2` (arrays) and :func:`sin_cos_scalar`,
  :func:`exp_scalar`, :func:`atan2_scalar`, :func:`acos_scalar` (numbers, the same bits as
  the array versions):
  argument reduction by a constant split into parts whose products with the reduction's
  integer are exact, then Taylor polynomials (coefficients ``1/n!`` and ``1/(2j+1)``, made
  here from exact fractions) evaluated by Horner's rule, with the few rounding errors that
  matter recovered exactly (two-sum, two-product). ``tests/test_portable.py`` derives the
  constants from ``pi`` and ``ln 2`` and measures the errors: against a 60-digit reference
  at most 0.69 ulp (sin, cos), 0.56 (exp), 0.50 (atan2) and 0.96 (acos); against the
  ``math`` module (glibc) at most one ulp apart (acos: two) on 10^5 points each. They need
  not equal libm's bits; they must equal their own on every machine.

Ranges: :func:`sin_cos` refuses a finite ``|x| >= 2^23 pi/2`` (about 1.3e7 rad; beyond, the
products of its reduction would no longer be exact); :func:`exp` and :func:`atan2` take any
float, with C's results for zeros, infinities and NaN.

The contact physics (MuJoCo) is chaotic, so a last-bit difference anywhere becomes another
run within seconds: every number of a robot run comes from here or from exact operations.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

# -- products -------------------------------------------------------------------------------


def mat(a, b) -> np.ndarray:
    """``a @ b`` for ``a (..., K)`` and ``b (K, P)`` (or ``(K,)``), summed over k = 0, 1, ...
    in that order from elementwise products: the same bits on every machine."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if b.ndim == 1:
        out = a[..., 0] * b[0]
        for k in range(1, b.shape[0]):
            out = out + a[..., k] * b[k]
        return out
    out = a[..., 0, None] * b[0]
    for k in range(1, b.shape[0]):
        out = out + a[..., k, None] * b[k]
    return out


def mat_t(a, b) -> np.ndarray:
    """``a @ b`` for ``a (M, K)`` and ``b (K, ...)``: the sum over k of ``a[:, k] b[k]`` in
    the order k = 0, 1, ..., as one product array reduced over its first axis (numpy adds
    the rows of a reduction over the outer axis one after the other, in every kernel)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    terms = np.transpose(a)[(...,) + (None,) * (b.ndim - 1)] * b[:, None]
    return np.add.reduce(terms, axis=0)


class SmallMatrix:
    """``x @ M`` for a fixed small ``M (K, P)`` on the per-step path.

    Each output column is the sum of its nonzero terms ``x[..., k] M[k, j]`` in the order
    k = 0, 1, ... (the values of :func:`mat`; a zero term is left out, which can change only
    the sign of a zero), and two common shapes of ``M`` take one numpy call: a diagonal (one
    product) and a selection of columns (a copy).
    """

    def __init__(self, M):
        M = np.array(M, dtype=float)
        if M.ndim != 2:
            raise ValueError(f"SmallMatrix needs a 2-d matrix, got shape {M.shape}")
        M.setflags(write=False)
        self.M = M
        K, P = M.shape
        self.cols = [[(k, float(M[k, j])) for k in range(K) if M[k, j] != 0.0] for j in range(P)]
        if K == P and all(len(c) == 1 and c[0][0] == j for j, c in enumerate(self.cols)):
            self.kind, self._d = "diagonal", np.diag(M).copy()
        elif all(len(c) == 1 and c[0][1] == 1.0 for c in self.cols):
            self.kind, self._idx = "selection", np.array([c[0][0] for c in self.cols])
        else:
            self.kind = "general"

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``x (..., K) @ M`` -> (..., P); into ``out`` if given (which may be ``x``)."""
        if self.kind == "diagonal":
            return np.multiply(x, self._d, out=out)
        if self.kind == "selection":
            return np.take(x, self._idx, axis=-1, out=out)  # buffered if out overlaps x
        x = np.asarray(x, dtype=float)
        if out is not None and np.shares_memory(x, out):
            out[...] = self(x)
            return out
        if out is None:
            out = np.empty(x.shape[:-1] + (len(self.cols),))
        for j, terms in enumerate(self.cols):
            col = out[..., j]
            if not terms:
                col[...] = 0.0
                continue
            k, c = terms[0]
            np.multiply(x[..., k], c, out=col)
            for k, c in terms[1:]:
                col += x[..., k] * c
        return out

    def term_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nonzero terms of each output column as arrays, for a compiled kernel that
        evaluates :meth:`rows`: ``idx`` (P, T) int and ``coef`` (P, T) the terms ``x[idx] *
        coef`` in order, ``count`` (P,) how many of the T are used (0: the column is +0).
        Made once (M is read-only). The sum of the terms from the first is :meth:`__call__`
        of every kind: a diagonal's one product, a selection's ``x_k * 1 = x_k``."""
        terms = self.__dict__.get("_term_arrays")
        if terms is None:
            terms = self._term_arrays = self._make_term_arrays()
        return terms

    def _make_term_arrays(self):
        T = max(1, max((len(c) for c in self.cols), default=1))
        P = len(self.cols)
        idx, coef = np.zeros((P, T), dtype=np.int64), np.zeros((P, T))
        for j, terms in enumerate(self.cols):
            for q, (k, c) in enumerate(terms):
                idx[j, q], coef[j, q] = k, c
        return idx, coef, np.array([len(c) for c in self.cols], dtype=np.int64)

    def rows(self, rows: list) -> list:
        """``x @ M`` for ``x`` given as rows of Python floats (a list of K-lists): each output
        entry the sum of its nonzero terms from the first, an empty column +0, so the same
        values as :meth:`__call__` whatever the kind (a diagonal's product is its one term, a
        selection's ``x_k * 1``); for a few rows, where numpy's call overhead dominates."""
        out = []
        for x in rows:
            row = []
            for terms in self.cols:
                if not terms:
                    row.append(0.0)
                    continue
                k, c = terms[0]
                acc = x[k] * c
                for k, c in terms[1:]:
                    acc = acc + x[k] * c
                row.append(acc)
            out.append(row)
        return out


def expm(A) -> np.ndarray:
    """The matrix exponential of a small square ``A`` (n, n), in Python floats.

    Scaling and squaring: ``A / 2^s`` with a 1-norm at most 1/2, its Taylor series to degree
    18 (remainder below 1e-22 relative), squared ``s`` times. Accurate to a few ulps for the
    (2, 2) and (6, 6) matrices of this project; the same bits on every machine.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"expm needs a square matrix, got shape {A.shape}")
    a = A.tolist()
    norm = max(sum(abs(a[i][j]) for i in range(n)) for j in range(n)) if n else 0.0
    if not math.isfinite(norm):
        raise ValueError("expm needs a finite matrix")
    s = max(0, math.frexp(norm)[1] + 1) if norm > 0 else 0  # norm / 2^s <= 1/2
    scale = math.ldexp(1.0, -s)
    m = [[a[i][j] * scale for j in range(n)] for i in range(n)]
    eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    p = [row[:] for row in eye]
    for k in range(18, 0, -1):  # Horner: p = I + m p / k
        mp = _matmul(m, p)
        p = [[eye[i][j] + mp[i][j] / k for j in range(n)] for i in range(n)]
    for _ in range(s):
        p = _matmul(p, p)
    return np.array(p, dtype=float).reshape(n, n)


def _matmul(x: list, y: list) -> list:
    """``x @ y`` of square lists of lists, each entry summed over k = 0, 1, ... in order."""
    n = len(x)
    out = []
    for i in range(n):
        row = x[i]
        out.append([sum_in_order(row[k] * y[k][j] for k in range(n)) for j in range(n)])
    return out


def sum_in_order(terms) -> float:
    """``t0 + t1 + ...`` left to right (Python's ``sum`` starts from the integer 0, which can
    turn a sum of negative zeros into +0)."""
    it = iter(terms)
    acc = next(it)
    for t in it:
        acc = acc + t
    return acc


# -- the constants of the elementary functions -------------------------------------------------
# Each split constant is a few parts whose leading parts have so few significant bits that
# their product with the reduction's integer is exact; tests/test_portable.py derives every
# one from pi and ln 2 computed to 100 digits with Python's decimal (Machin's formula, and
# decimal's logarithm).

#: pi/2 = _PIO2[0] + _PIO2[1] + _PIO2[2] + _PIO2[3]: three parts of 30 significant bits (the
#: first truncated at 2^-29, the next at 2^-59 and 2^-89), then the rest rounded to a double;
#: ``n * part`` is exact for the first three while ``|n| < 2^23``
_PIO2 = (float.fromhex("0x1.921fb54p+0"), float.fromhex("0x1.10b46118p-30"),
         float.fromhex("0x1.313198ap-61"), float.fromhex("0x1.701b839a25205p-92"))
_TWO_OVER_PI = float.fromhex("0x1.45f306dc9c883p-1")  # 2/pi rounded: only picks n
#: ln 2 = _LN2[0] + _LN2[1]: 42 significant bits (truncated at 2^-42), then the rest rounded;
#: ``k * _LN2[0]`` is exact for the exponents of every float (|k| < 2^11)
_LN2 = (float.fromhex("0x1.62e42fefa38p-1"), float.fromhex("0x1.ef35793c7673p-45"))
_ONE_OVER_LN2 = float.fromhex("0x1.71547652b82fep+0")  # 1/ln 2 rounded: only picks k
#: ln 2 rounded to a double (2^u as exp(u LN2), without libm's pow)
LN2 = float.fromhex("0x1.62e42fefa39efp-1")
#: Veltkamp's splitting factor 2^27 + 1: a double is cut into two halves of 26 bits
_SPLIT = 134217729.0


def _taylor(first: int, step: int, count: int, alternate: bool) -> tuple[float, ...]:
    """``count`` Taylor coefficients ``1/n!`` for n = first, first + step, ..., each rounded
    once from the exact fraction, with signs alternating from + when ``alternate``."""
    out = []
    for j in range(count):
        c = Fraction(1, math.factorial(first + j * step))
        out.append(float(-c if alternate and j % 2 else c))
    return tuple(out)


#: sin y = y + y z (S0 + z S1 + ...), z = y^2: the coefficients -1/3!, 1/5!, ..., 1/17!; the
#: first term left out, y^19/19!, is below 1.1e-19 |y| on |y| <= pi/4 (1e-3 ulp)
_SIN = tuple(-c for c in _taylor(3, 2, 8, True))
#: cos y = 1 - z/2 + z^2 (C0 + z C1 + ...): 1/4!, -1/6!, ..., 1/18!; left out: y^20/20!,
#: below 3.3e-21 on |y| <= pi/4
_COS = _taylor(4, 2, 8, True)
#: exp r = 1 + r + r^2 (E0 + r E1 + ...): 1/2!, 1/3!, ..., 1/14!; left out: r^15/15!, below
#: 1e-19 on |r| <= ln2 / 2
_EXP = _taylor(2, 1, 13, False)
#: atan u = u + u v (T0 + v T1 + ...), v = u^2: -1/3, 1/5, ..., -1/11; left out: u^13/13,
#: below 7e-20 |u| on |u| <= 1/32
_ATAN = tuple(float(Fraction((-1) ** j, 2 * j + 1)) for j in range(1, 6))


def _horner(coefs: tuple[float, ...], z):
    """``coefs[0] + z (coefs[1] + z (... + z coefs[-1]))`` (numbers or arrays)."""
    acc = coefs[-1]
    for c in coefs[-2::-1]:
        acc = c + z * acc
    return acc


def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``s + e = a + b`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _split(a):
    """``(hi, lo)``, ``a = hi + lo`` exactly with 26 significant bits in each (Veltkamp)."""
    c = _SPLIT * a
    hi = c - (c - a)
    return hi, a - hi


def _two_prod(a, b):
    """``(p, e)`` with ``p = fl(a b)`` and ``p + e = a b`` exactly (Dekker), for ``|a|, |b|``
    far from the overflow and underflow thresholds."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


# -- sin and cos ------------------------------------------------------------------------------


def _reduce_pio2(x, n):
    """``x - n pi/2`` as ``(y0, y1)``, ``|y1| <= ulp(y0) / 2`` (for ``|n| < 2^23`` the error is
    below 2^-119 absolute): the exact ``x - n P0``, minus the exact products ``n P1`` and
    ``n P2`` with the rounding errors of the subtractions kept, minus the rounded ``n P3``."""
    p0, p1, p2, p3 = _PIO2
    r = x - n * p0  # exact: n p0 is, and x is within a factor 2 of it (Sterbenz)
    s, e1 = _two_sum(r, -(n * p1))
    s, e2 = _two_sum(s, -(n * p2))
    tail = (e1 + e2) - n * p3
    y0 = s + tail
    return y0, (s - y0) + tail


def _sin_cos_reduced(y0, y1):
    """``(sin y, cos y)`` of ``y = y0 + y1``, ``|y| <= pi/4`` (a little more is fine).

    ``sin y = y0 + (y0 z S(z) + y1 (1 - z/2))`` and ``cos y = (1 - z/2) + (z^2 C(z) - y0 y1)``
    with ``z = y0^2`` (the tail enters through the derivatives ``cos y0 ~ 1 - z/2`` and
    ``-sin y0 ~ -y0``). For cos, ``z`` is split exactly into ``zh + zl`` and the rounding of
    ``1 - zh/2`` is recovered exactly, so the only sizeable error is the last addition.
    """
    zh, zl = _two_prod(y0, y0)
    s = y0 + (y0 * zh * _horner(_SIN, zh) + y1 * (1.0 - 0.5 * zh))
    hz = 0.5 * zh
    w = 1.0 - hz
    w_err = (1.0 - w) - hz  # exact (Dekker's fast two-sum, |1| >= |hz|)
    c = w + ((w_err - 0.5 * zl) + (zh * zh * _horner(_COS, zh) - y0 * y1))
    return s, c


#: the largest |x| that :func:`sin_cos` reduces exactly (|n| < 2^23)
SIN_COS_LIMIT = 2.0**23 * _PIO2[0]
#: arrays up to this size go through the scalar code (the same bits, fewer numpy calls)
SMALL = 8


def sin_cos(x) -> tuple[np.ndarray, np.ndarray]:
    """``(sin x, cos x)`` of an array (or number) ``x`` [rad], each the shape of ``x``.

    ``x = y + n pi/2`` with ``n = rint(2 x / pi)`` (:func:`_reduce_pio2`), then the Taylor
    polynomials on ``y`` (:func:`_sin_cos_reduced`) and the quadrant ``n mod 4``:
    ``sin(y + n pi/2)`` is ``sin y, cos y, -sin y, -cos y`` for ``n mod 4 = 0, 1, 2, 3``, and
    ``cos(y + n pi/2) = sin(y + (n + 1) pi/2)``. Below one ulp; a zero keeps its sign in sin;
    non-finite ``x`` gives NaN.

    Raises:
        ValueError: a finite ``|x|`` of :data:`SIN_COS_LIMIT` (1.3e7) or more, where the
            reduction would no longer be exact.
    """
    x = np.asarray(x, dtype=float)
    big = np.abs(x) >= SIN_COS_LIMIT
    if big.any() and np.isfinite(x[big]).any():
        raise ValueError(f"sin_cos takes |x| < {SIN_COS_LIMIT:.6g} rad, got "
                         f"{x[big & np.isfinite(x)].ravel()[0]!r}")
    if x.size <= SMALL:
        pairs = [sin_cos_scalar(v) for v in x.ravel().tolist()]
        return (np.array([p[0] for p in pairs]).reshape(x.shape),
                np.array([p[1] for p in pairs]).reshape(x.shape))
    with np.errstate(invalid="ignore"):
        n = np.rint(x * _TWO_OVER_PI)
        y0, y1 = _reduce_pio2(x, n)
        s, c = _sin_cos_reduced(y0, y1)
        q = np.remainder(n, 4.0)  # exact
    quadrant = np.where(np.isfinite(q), q, 0.0).astype(np.intp)
    table = np.stack([s, c, -s, -c])  # sin(y + n pi/2) for n mod 4 = 0, 1, 2, 3
    sin = np.choose(quadrant, table)
    cos = np.choose((quadrant + 1) & 3, table)
    sin = np.where(x == 0.0, x, sin)  # sin(-0) = -0
    return sin, cos


def sin_cos_scalar(x: float) -> tuple[float, float]:
    """:func:`sin_cos` of one number in Python floats (bit for bit the same)."""
    x = float(x)
    if not math.isfinite(x):
        return math.nan, math.nan
    if x == 0.0:
        return x, 1.0
    if abs(x) >= SIN_COS_LIMIT:
        raise ValueError(f"sin_cos takes |x| < {SIN_COS_LIMIT:.6g} rad, got {x!r}")
    n = float(round(x * _TWO_OVER_PI))  # round half to even, as np.rint
    s, c = _sin_cos_reduced(*_reduce_pio2(x, n))
    table = (s, c, -s, -c)
    q = int(n) & 3
    return table[q], table[(q + 1) & 3]


# -- exp --------------------------------------------------------------------------------------

#: above this e^x overflows, below the other it is below half the smallest subnormal
_EXP_OVER, _EXP_UNDER = 709.8, -745.2


def _exp_reduced(x, k):
    """``e^(x - k ln 2)`` for ``k = rint(x / ln 2)`` (in ``[0.7, 1.42]``).

    ``r = x - k ln 2`` as ``r + rl`` (the exact ``x - k L0``, minus the rounded ``k L1`` with
    its rounding error kept), then ``e^r = 1 + r + r^2 E(r)`` with the sum ``1 + r`` split
    exactly, and the tail through ``e^(r + rl) ~ e^r (1 + rl)``.
    """
    r, rl = _two_sum(x - k * _LN2[0], -(k * _LN2[1]))
    head = 1.0 + r
    head_err = (1.0 - head) + r  # exact: |1| >= |r|
    poly = r * r * _horner(_EXP, r)
    return head + (head_err + (poly + rl * (head + poly)))


def exp(x) -> np.ndarray:
    """``e^x`` of an array (or number), the shape of ``x``: below one ulp, ``inf`` above
    709.8, ``0`` below -745.2, NaN for NaN; the same bits as :func:`exp_scalar`."""
    x = np.asarray(x, dtype=float)
    if x.size <= SMALL:
        return np.array([exp_scalar(v) for v in x.ravel().tolist()]).reshape(x.shape)
    xc = np.clip(x, _EXP_UNDER, _EXP_OVER)  # keeps k small (NaN stays NaN)
    k = np.rint(xc * _ONE_OVER_LN2)
    y = _exp_reduced(xc, k)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        out = np.ldexp(y, np.where(np.isfinite(k), k, 0.0).astype(np.int32))
    return np.where(x > _EXP_OVER, np.inf, np.where(x < _EXP_UNDER, 0.0,
                                                       np.where(np.isnan(x), x, out)))


def exp_scalar(x: float) -> float:
    """:func:`exp` of one number in Python floats (bit for bit the same)."""
    x = float(x)
    if x != x:
        return x
    if x > _EXP_OVER:
        return math.inf
    if x < _EXP_UNDER:
        return 0.0
    k = float(round(x * _ONE_OVER_LN2))  # round half to even, as np.rint
    y = _exp_reduced(x, k)
    try:
        return math.ldexp(y, int(k))
    except OverflowError:
        return math.inf


# -- atan2 and acos ---------------------------------------------------------------------------

#: the anchors c_k = k/16, k = 0..16, of atan's reduction, and per anchor the double-double
#: (hi, lo) of atan(c_k), pi/2 - atan(c_k), pi/2 + atan(c_k) and pi - atan(c_k)
_ANCHORS = 16


def _atan_fixed(p: int, q: int, bits: int) -> int:
    """``atan(p/q) 2^bits`` for ``0 <= p <= q``, in integers, by Euler's series
    ``atan x = sum_n (2^n n!)^2 / (2n + 1)! x^(2n+1) / (1 + x^2)^(n+1)`` (each term at most
    half the one before for ``x <= 1``); every term is truncated, so the result is low by
    less than one unit per term (a few hundred units of 2^-bits)."""
    if p == 0:
        return 0
    # x / (1 + x^2) = p q / (p^2 + q^2), and the ratio of terms 2n/(2n+1) x^2/(1 + x^2)
    den = p * p + q * q
    term = (p * q << bits) // den
    total = term
    n = 1
    while term:
        term = term * 2 * n * p * p // ((2 * n + 1) * den)
        total += term
        n += 1
    return total


def _dd(value: Fraction) -> tuple[float, float]:
    """A fraction as a double-double ``(hi, lo)``: hi rounded, lo the rest rounded."""
    hi = float(value)
    return hi, float(value - Fraction(hi))


def _atan_tables(bits: int = 200) -> dict[str, tuple[tuple[float, float], ...]]:
    scale = Fraction(1, 1 << bits)
    pi = (16 * _atan_fixed(1, 5, bits) - 4 * _atan_fixed(1, 239, bits)) * scale  # Machin
    a = [_atan_fixed(k, _ANCHORS, bits) * scale for k in range(_ANCHORS + 1)]
    return {"a": tuple(_dd(v) for v in a),
            "pio2_minus": tuple(_dd(pi / 2 - v) for v in a),
            "pio2_plus": tuple(_dd(pi / 2 + v) for v in a),
            "pi_minus": tuple(_dd(pi - v) for v in a)}


_TABLES = _atan_tables()
#: per (ratio above 1, x < 0): which table the result starts from, and the sign of atan(u)
_BRANCHES = {(False, False): ("a", 1.0), (False, True): ("pi_minus", -1.0),
             (True, False): ("pio2_minus", -1.0), (True, True): ("pio2_plus", 1.0)}
_TABLE_ARRAYS = {name: np.array(rows) for name, rows in _TABLES.items()}


def _atan_reduced(num, den, k):
    """``atan(num / den) - atan(k/16)`` as ``(u, u_tail, atan_u_rest)`` for finite
    ``0 <= num <= den`` whose ratio rounds to ``k/16`` (``|u| <= 1/32``).

    ``u = (r - c) / (1 + r c)`` with ``r = num/den`` and ``c = k/16`` is ``(16 num - k den) /
    (16 den + k num)``: numerator and denominator are computed exactly as double-doubles
    (products by the small integers 16 and k, split exactly), the quotient with its
    remainder, so ``u`` is known to about 2^-104 relative; then ``atan u = u + u v T(v)``.
    """
    b_hi, b_lo = _two_prod(k, den)
    nh, nl = _two_sum(16.0 * num, -b_hi)  # 16 num is exact
    nh, nl = _two_sum(nh, nl - b_lo)
    c_hi, c_lo = _two_prod(k, num)
    dh, dl = _two_sum(16.0 * den, c_hi)
    dl = dl + c_lo
    u = nh / dh
    p, pe = _two_prod(u, dh)
    u_tail = (((nh - p) - pe) + nl - u * dl) / dh  # the quotient's remainder
    v = u * u
    return u, u_tail, u * v * _horner(_ATAN, v)


#: below this ratio atan(r) rounds to r (r^2 / 3 is under a quarter ulp)
_ATAN_TINY = 2.0**-27


def atan2_scalar(y: float, x: float) -> float:
    """``atan2(y, x)`` [rad] in ``[-pi, pi]`` of two numbers, below one ulp, in Python
    floats; zeros, infinities and NaN as C's ``atan2``.

    With ``a = |y|``, ``b = |x|``: ``atan(a/b)`` (or ``pi/2 - atan(b/a)`` when ``a > b``)
    reduced to the anchor ``c = k/16`` nearest the ratio (:func:`_atan_reduced`), so the
    result is a tabled double-double ``(0, pi/2 or pi) +- atan(c)`` plus or minus ``atan u``
    (:data:`_BRANCHES`); the sign is ``y``'s.
    """
    y, x = float(y), float(x)
    if y != y or x != x:
        return math.nan
    a, b = abs(y), abs(x)
    if math.isinf(a) or math.isinf(b) or a == 0.0 or b == 0.0:
        return math.copysign(_atan2_special(a, b, x), y)
    big, negative = a > b, math.copysign(1.0, x) < 0
    if not (big or negative) and a < _ATAN_TINY * b:
        return math.copysign(a / b, y)
    num, den = (b, a) if big else (a, b)
    # both scaled by the same power of two (exact), so that no product below overflows
    e = -math.frexp(den)[1]
    num, den = math.ldexp(num, e), math.ldexp(den, e)
    k = float(round(_ANCHORS * (num / den)))  # round half to even, as np.rint
    u, u_tail, rest = _atan_reduced(num, den, k)
    name, sign = _BRANCHES[(big, negative)]
    hi, lo = _TABLES[name][int(k)]
    s, err = _two_sum(hi, sign * u)
    return math.copysign(s + ((err + lo) + sign * (u_tail + rest)), y)


def _atan2_special(a: float, b: float, x: float) -> float:
    """``atan2(a, x)`` for ``a = |y|`` and ``b = |x|`` when one of them is zero or infinite."""
    negative = math.copysign(1.0, x) < 0
    pi, pio2 = _TABLES["pi_minus"][0][0], _TABLES["pio2_plus"][0][0]
    if math.isinf(a) and math.isinf(b):  # pi/4 or 3 pi/4
        return _TABLES["pi_minus" if negative else "a"][_ANCHORS][0]
    if math.isinf(a) or (b == 0.0 and a != 0.0):
        return pio2
    return pi if negative else 0.0  # a finite over an infinite b, or a zero a


def atan2(y, x) -> np.ndarray:
    """:func:`atan2_scalar` elementwise over the broadcast ``y`` and ``x``, in numpy: the
    same bits (arrays of up to :data:`SMALL` entries go through it)."""
    y, x = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(x, dtype=float))
    if y.size <= SMALL:
        return np.array([atan2_scalar(v, w) for v, w in zip(y.ravel().tolist(),
                                                            x.ravel().tolist(), strict=True)]
                        ).reshape(y.shape)
    a, b = np.abs(y), np.abs(x)
    big, negative = a > b, np.signbit(x)
    regular = np.isfinite(a) & np.isfinite(b) & (a != 0.0) & (b != 0.0)
    num = np.where(regular, np.where(big, b, a), 0.5)
    den = np.where(regular, np.where(big, a, b), 1.0)
    e = -np.frexp(den)[1]
    num, den = np.ldexp(num, e), np.ldexp(den, e)
    k = np.rint(_ANCHORS * (num / den))
    u, u_tail, rest = _atan_reduced(num, den, k)
    idx = k.astype(np.intp)
    t = _TABLE_ARRAYS
    hi_lo = np.where(big[..., None], np.where(negative[..., None], t["pio2_plus"][idx],
                                              t["pio2_minus"][idx]),
                     np.where(negative[..., None], t["pi_minus"][idx], t["a"][idx]))
    sign = np.where(big == negative, 1.0, -1.0)  # as _BRANCHES
    s, err = _two_sum(hi_lo[..., 0], sign * u)
    out = s + ((err + hi_lo[..., 1]) + sign * (u_tail + rest))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tiny = regular & ~(big | negative) & (a < _ATAN_TINY * b)
        out = np.copysign(np.where(tiny, a / b, out), y)
    if not regular.all():
        flat = out.reshape(-1)
        for i in np.flatnonzero(~regular.ravel()).tolist():
            flat[i] = atan2_scalar(float(y.flat[i]), float(x.flat[i]))
    return out


def acos_scalar(c: float) -> float:
    """``acos(c)`` [rad] for ``c`` in [-1, 1] (clipped), as ``atan2(sqrt((1 - c)(1 + c)), c)``;
    below two ulps."""
    c = min(1.0, max(-1.0, float(c)))
    return atan2_scalar(math.sqrt((1.0 - c) * (1.0 + c)), c)
