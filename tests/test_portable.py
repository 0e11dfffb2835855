"""controllers.portable: kernel-independent operations, their constants and their accuracy.

The constants are derived here from pi and ln 2 computed with Python's decimal module (Machin's
formula, and decimal's own logarithm), independently of the module's integer routine. The
accuracy is measured twice: against a 60-digit decimal reference (the true error; measured
max 0.69 ulp for sin and cos, 0.56 for exp, 0.50 for atan2, 0.96 for acos) and against the
``math`` module on 10^5 points per function (glibc's libm, itself within about half an ulp:
the two differ by at most one ulp, two for acos).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg

from controllers import portable as P

DIGITS = 100


def _pi() -> Decimal:
    """pi to ``DIGITS`` digits by Machin's formula, pi/4 = 4 atan(1/5) - atan(1/239)."""
    def atan_inv(n: int) -> Decimal:
        x = Decimal(1) / n
        x2, term, total, k = x * x, x, x, 1
        while True:
            term *= -x2
            step = term / (2 * k + 1)
            if abs(step) < Decimal(10) ** -(DIGITS + 5):
                return total
            total += step
            k += 1

    with localcontext() as ctx:
        ctx.prec = DIGITS + 10
        return 16 * atan_inv(5) - 4 * atan_inv(239)


def _ln2() -> Decimal:
    with localcontext() as ctx:
        ctx.prec = DIGITS + 10
        return Decimal(2).ln()


PI, LN2 = Fraction(_pi()), Fraction(_ln2())


def _truncate(value: Fraction, frac_bits: int) -> Fraction:
    """``value`` cut down to a multiple of 2^-frac_bits."""
    return Fraction(math.floor(value * 2**frac_bits), 2**frac_bits)


def _significant_bits(v: float) -> int:
    m, _ = math.frexp(v)
    n = Fraction(m).numerator  # m = odd / 2^j: j significant bits after the leading one
    return n.bit_length()


def test_the_reduction_constants_are_pi_and_ln2_split_into_exact_parts():
    half = PI / 2
    p0 = _truncate(half, 29)
    p1 = _truncate(half - p0, 59)
    p2 = _truncate(half - p0 - p1, 89)
    p3 = float(half - p0 - p1 - p2)
    assert P._PIO2 == (float(p0), float(p1), float(p2), p3)
    assert all(Fraction(float(p)) == p for p in (p0, p1, p2))  # exact doubles
    assert all(_significant_bits(float(p)) <= 30 for p in (p0, p1, p2))  # n p exact, n < 2^23
    assert abs(half - (p0 + p1 + p2 + Fraction(p3))) < Fraction(1, 2**140)
    assert P._TWO_OVER_PI == float(2 / PI)
    l0 = _truncate(LN2, 42)
    assert P._LN2 == (float(l0), float(LN2 - l0))
    assert Fraction(float(l0)) == l0 and _significant_bits(float(l0)) <= 42  # k l0 exact
    assert P._ONE_OVER_LN2 == float(1 / LN2) and P.LN2 == float(LN2)
    # the atan tables: each double-double within 2^-105 relative of its value
    for k in range(P._ANCHORS + 1):
        hi, lo = P._TABLES["pi_minus"][k]
        a_hi, a_lo = P._TABLES["a"][k]
        assert abs(Fraction(hi) + Fraction(lo) + Fraction(a_hi) + Fraction(a_lo) - PI) \
            < Fraction(1, 2**103)
    hi, lo = P._TABLES["a"][P._ANCHORS]
    assert abs(Fraction(hi) + Fraction(lo) - PI / 4) < Fraction(1, 2**105)  # atan(1)


def test_the_polynomials_are_taylor_series_rounded_once_and_long_enough():
    fact = math.factorial
    assert P._SIN == tuple(float(Fraction((-1) ** j, fact(2 * j + 1))) for j in range(1, 9))
    assert P._COS == tuple(float(Fraction((-1) ** j, fact(2 * j))) for j in range(2, 10))
    assert P._EXP == tuple(float(Fraction(1, fact(n))) for n in range(2, 15))
    assert P._ATAN == tuple(float(Fraction((-1) ** j, 2 * j + 1)) for j in range(1, 6))
    y, r, u = Fraction(7854, 10000), Fraction(3466, 10000), Fraction(1, 32)  # the ranges
    assert y**19 / fact(19) < Fraction(11, 10**20) * y  # sin: the first term left out
    assert y**20 / fact(20) < Fraction(33, 10**22)  # cos
    assert r**15 / fact(15) < Fraction(1, 10**19)  # exp
    assert u**13 / 13 < Fraction(7, 10**20) * u  # atan


# -- accuracy ---------------------------------------------------------------------------------

def ulps(a, b) -> float:
    """Largest ``|a - b|`` in units of the last place of ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.spacing(np.abs(b))))


def _math(f, *xs):
    return np.array([f(*v) for v in zip(*(x.tolist() for x in xs), strict=True)])


@pytest.mark.parametrize("span", [1.0, 10.0, 400.0, 1e6])
def test_sin_cos_within_an_ulp_of_libm(span):
    x = np.random.default_rng(1).uniform(-span, span, 100_000)
    s, c = P.sin_cos(x)
    assert ulps(s, _math(math.sin, x)) <= 1.0 and ulps(c, _math(math.cos, x)) <= 1.0


def test_exp_atan2_acos_within_an_ulp_of_libm():
    rng = np.random.default_rng(2)
    x = rng.uniform(-745.0, 709.7, 100_000)
    x[:20000] = rng.uniform(-1.0, 1.0, 20000)
    assert ulps(P.exp(x), _math(math.exp, x)) <= 1.0
    y = rng.standard_normal(100_000) * rng.choice([1e-12, 1e-3, 1.0, 1e3, 1e200], 100_000)
    x = rng.standard_normal(100_000) * rng.choice([1e-12, 1e-3, 1.0, 1e3, 1e200], 100_000)
    assert ulps(P.atan2(y, x), _math(math.atan2, y, x)) <= 1.0
    c = rng.uniform(-1.0, 1.0, 100_000)
    assert ulps(_math(P.acos_scalar, c), _math(math.acos, c)) <= 2.0


def _decimal_sin_cos(x: float) -> tuple[Fraction, Fraction]:
    """sin and cos of a double to about 60 digits: the exact reduction by the decimal pi, then
    the Taylor series of e^(iy)."""
    with localcontext() as ctx:
        ctx.prec = 70
        pi = Decimal(PI.numerator) / Decimal(PI.denominator)
        y = Decimal(x) - (Decimal(x) / (2 * pi)).to_integral_value() * 2 * pi
        s, c, term, k = Decimal(0), Decimal(0), Decimal(1), 0
        while k < 8 or abs(term) > Decimal(10) ** -68:
            if k % 4 == 0:
                c += term
            elif k % 4 == 1:
                s += term
            elif k % 4 == 2:
                c -= term
            else:
                s -= term
            k += 1
            term = term * y / k
        return Fraction(s), Fraction(c)


def _true_ulps(values, exact) -> float:
    return max(float(abs(Fraction(v) - e) / Fraction(math.ulp(float(e)))) for v, e in
               zip(values, exact, strict=True))


def test_the_true_errors_are_below_the_stated_bounds():
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-1.0, 1.0, 150), rng.uniform(-1e4, 1e4, 150)])
    s, c = P.sin_cos(x)
    ref = [_decimal_sin_cos(v) for v in x.tolist()]
    assert _true_ulps(s.tolist(), [r[0] for r in ref]) < 0.75
    assert _true_ulps(c.tolist(), [r[1] for r in ref]) < 0.75
    x = rng.uniform(-700.0, 700.0, 300)
    with localcontext() as ctx:
        ctx.prec = 60
        ref = [Fraction(Decimal(v).exp()) for v in x.tolist()]
    assert _true_ulps(P.exp(x).tolist(), ref) < 0.6


def test_sin_cos_near_multiples_of_half_pi():
    """The hard cases of the reduction: the doubles nearest to n pi/2, where sin or cos is
    the tiny distance itself (its cube is below 1e-20 of it)."""
    for n in [1, 2, 3, 7, 100, 355, 12345, 10**6, 2**22 + 1, 2**23 - 1]:
        x = float(n * PI / 2)
        dist = Fraction(x) - n * PI / 2  # |dist| < 1e-9
        s, c = P.sin_cos(np.array([x, x]))  # the array path
        want = {0: (dist, 1), 1: (1, -dist), 2: (-dist, -1), 3: (-1, dist)}[n % 4]
        tiny = float(want[0] if n % 2 == 0 else want[1])
        got = s[0] if n % 2 == 0 else c[0]
        assert abs(got - tiny) <= math.ulp(tiny), n
        assert P.sin_cos_scalar(x) == (s[0], c[0])


# -- the same bits from the scalar and the array code, and the special values -------------------

def test_scalar_and_array_versions_give_the_same_bits():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(-50, 50, 5000), rng.uniform(-1e7, 1e7, 1000),
                        [0.0, -0.0, 1e-310, -1e-300, math.pi, -math.pi / 2]])
    s, c = P.sin_cos(x)
    assert [P.sin_cos_scalar(v) for v in x.tolist()] == list(zip(s.tolist(), c.tolist(),
                                                                    strict=True))
    e = np.concatenate([rng.uniform(-750, 712, 5000), [0.0, -0.0, 709.78, -745.0, -745.2]])
    assert [P.exp_scalar(v) for v in e.tolist()] == P.exp(e).tolist()
    special = [0.0, -0.0, 1.0, -1.0, math.inf, -math.inf, 1e-310, 1e300]
    y = np.concatenate([rng.standard_normal(4000) * 10.0 ** rng.integers(-8, 8, 4000),
                        np.repeat(special, len(special))])
    x = np.concatenate([rng.standard_normal(4000) * 10.0 ** rng.integers(-8, 8, 4000),
                        np.tile(special, len(special))])
    got = P.atan2(y, x).tolist()
    want = [P.atan2_scalar(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)]
    assert np.array_equal(np.array(got), np.array(want))  # as floats: -0.0 == 0.0 too
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_special_values():
    s, c = P.sin_cos(np.array([0.0, -0.0, math.inf, math.nan]))
    assert s.tolist()[:2] == [0.0, -0.0] and np.signbit(s[1]) and c.tolist()[:2] == [1.0, 1.0]
    assert np.isnan(s[2:]).all() and np.isnan(c[2:]).all()
    with pytest.raises(ValueError, match="sin_cos takes"):
        P.sin_cos(np.full(20, 2e7))
    with pytest.raises(ValueError, match="sin_cos takes"):
        P.sin_cos_scalar(-1e300)
    e = P.exp(np.array([0.0, -0.0, 800.0, -800.0, math.inf, -math.inf, math.nan, 709.79, 709.78]))
    assert e[:6].tolist() == [1.0, 1.0, math.inf, 0.0, math.inf, 0.0] and np.isnan(e[6])
    assert e[7] == math.inf and math.isfinite(e[8])
    assert P.exp_scalar(709.79) == math.inf and P.exp_scalar(-745.0) == 5e-324
    cases = [(0.0, 1.0), (0.0, -1.0), (-0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, -0.0),
             (-0.0, 0.0), (-0.0, -0.0), (math.inf, math.inf), (-math.inf, -math.inf),
             (math.inf, -math.inf), (1.0, -math.inf), (-1.0, math.inf), (math.inf, 1.0),
             (1e300, 1e-300), (1e-300, -1e300), (1e-310, 1.0), (3.0, 3.0), (-2.0, -2.0)]
    for a, b in cases:
        assert P.atan2_scalar(a, b) == math.atan2(a, b), (a, b)
        assert math.copysign(1, P.atan2_scalar(a, b)) == math.copysign(1, math.atan2(a, b))
    assert math.isnan(P.atan2_scalar(math.nan, 1.0)) and math.isnan(P.atan2_scalar(1.0, math.nan))
    assert P.acos_scalar(1.0) == 0.0 and P.acos_scalar(-1.0) == math.pi
    assert P.acos_scalar(1.5) == 0.0  # clipped


# -- products ----------------------------------------------------------------------------------

def test_expm_and_products():
    rng = np.random.default_rng(5)
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    for A in [-0.004 * np.eye(2), 0.004 * J, J, rng.standard_normal((2, 2)),
              3 * rng.standard_normal((6, 6)), np.zeros((3, 3))]:
        R = scipy.linalg.expm(A)
        assert np.max(np.abs(P.expm(A) - R)) <= 1e-12 * max(1.0, np.max(np.abs(R)))
    with pytest.raises(ValueError, match="square"):
        P.expm(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        P.expm(np.full((2, 2), np.nan))
    a, b = rng.standard_normal((5, 4)), rng.standard_normal((4, 3))
    np.testing.assert_allclose(P.mat(a, b), a @ b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(P.mat(a, b[:, 0]), a @ b[:, 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(P.mat_t(a, b), a @ b, rtol=0, atol=1e-14)
    x = rng.standard_normal((4, 7, 2))
    np.testing.assert_allclose(P.mat_t(a[:, :4], x), np.einsum("mk,kab->mab", a[:, :4], x),
                               rtol=0, atol=1e-14)
    assert np.signbit(P.sum_in_order([-0.0, -0.0])) and P.sum_in_order([1.0, 2.0]) == 3.0


@pytest.mark.parametrize("M, kind", [(np.diag([2.0, -3.0]), "diagonal"),
                                     (np.array([[0.0, 1.0], [1.0, 0.0]]), "selection"),
                                     (np.array([[1.0, 0.5], [-0.25, 2.0]]), "general"),
                                     (np.array([[0.0, 0.5, 1.0], [0.0, 2.0, 0.0]]), "general")])
def test_small_matrix_is_mat(M, kind):
    sm = P.SmallMatrix(M)
    assert sm.kind == kind
    x = np.random.default_rng(6).standard_normal((5, M.shape[0]))
    np.testing.assert_array_equal(sm(x), P.mat(x, M) + 0.0)  # + 0.0: a left-out zero term
    if M.shape[0] == M.shape[1]:
        y = x.copy()
        sm(y, out=y)  # in place, though out is the input
        np.testing.assert_array_equal(y, sm(x))


def test_small_matrix_rows_are_its_products_bit_for_bit():
    """SmallMatrix.rows (rows of Python floats) gives the bits of SmallMatrix.__call__ for every
    kind: diagonal, selection, general (with a zero column), signed zeros and NaN included."""
    from controllers.portable import SmallMatrix

    rng = np.random.default_rng(8)
    x = rng.normal(size=(6, 3))
    x[0] = (-0.0, 0.0, -0.0)
    x[1, 2] = np.nan
    general = rng.normal(size=(3, 3))
    general[:, 1] = 0.0
    general[0, 2] = 0.0
    for M in (np.diag([-0.2, 0.5, 3.0]), np.eye(3)[:, [2, 0]], general):
        sm = SmallMatrix(M)
        want = sm(x)
        got = np.array(sm.rows(x.tolist()))
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), sm.kind
    assert {SmallMatrix(M).kind for M in (np.diag([1.0, 2.0]), np.eye(2)[:, ::-1],
                                          general)} == {"diagonal", "selection", "general"}
