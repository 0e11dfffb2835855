"""Coupling gains k_i(t): safe expressions, evaluation, bound and minimum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.errors import ConfigError
from controllers.model.gains import CouplingGains, compile_gain

TS = np.linspace(0.0, 10.0, 41)


@pytest.mark.parametrize(
    ("text", "func"),
    [
        ("sin(t)/2", lambda t: math.sin(t) / 2),
        ("cos(t)/4", lambda t: math.cos(t) / 4),
        ("2", lambda t: 2.0),
        ("0.5*exp(-t) + tanh(t)**2", lambda t: 0.5 * math.exp(-t) + math.tanh(t) ** 2),
        ("max(0, sin(pi*t)) + min(1, abs(-t))",
         lambda t: max(0, math.sin(math.pi * t)) + min(1, t)),
        ("sqrt(1 + t) - e", lambda t: math.sqrt(1 + t) - math.e),
        ("-t + +1", lambda t: 1.0 - t),
    ],
)
def test_expression_evaluates(text, func):
    f = compile_gain(text)
    for t in TS:
        assert f(float(t)) == pytest.approx(func(float(t)), rel=1e-14, abs=1e-14)


def test_numeric_gain_is_constant():
    f = compile_gain(1.5)
    assert f(0.0) == 1.5 and f(7.3) == 1.5
    assert compile_gain(3)(2.0) == 3.0


def test_coupling_gains_vector_and_shared_expressions():
    exprs = ["sin(t)/2", "sin(t)/2", "cos(t)/4", "cos(t)/4", 0.3]
    k = CouplingGains(exprs)
    assert k.n == 5
    assert len(k._funcs) == 3  # identical expressions are compiled (and evaluated) once
    for t in (0.0, 0.7, 2.0, 5.5):
        want = [math.sin(t) / 2] * 2 + [math.cos(t) / 4] * 2 + [0.3]
        np.testing.assert_allclose(k(t), want, rtol=1e-15, atol=0)


def test_bound_and_min_value():
    k = CouplingGains(["sin(t)/2", "cos(t)/4"])
    # on [0, 10] sin/2 reaches +-0.5 (at pi/2, 3pi/2); the 20001-point grid (step 5e-4)
    # misses the extremum by at most 0.5 * (2.5e-4)^2 / 2 ~ 2e-8.
    assert k.bound(10.0) == pytest.approx(0.5, abs=1e-7)
    assert k.min_value(10.0) == pytest.approx(-0.5, abs=1e-7)
    # on [0, 1] sin(t)/2 >= 0 and cos(t)/4 >= cos(1)/4 > 0: the minimum is k(0) = 0
    assert k.min_value(1.0) == pytest.approx(0.0, abs=1e-15)
    assert k.bound(1.0) == pytest.approx(math.sin(1.0) / 2, rel=1e-12)
    assert CouplingGains([2.0, "1 + 0*t"]).bound(5.0) == 2.0


def test_bound_rejects_unbounded_gain():
    with pytest.raises(ConfigError, match=r"'exp\(t\)' cannot be evaluated at t = 7"):
        CouplingGains(["1", "exp(t)"]).bound(1000.0)
    with pytest.raises(ConfigError, match=r"'sqrt\(1-t\)' cannot be evaluated at t = 1"):
        CouplingGains(["sqrt(1-t)"]).min_value(3.0)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ('__import__("os")', r"calls '__import__', which is not an allowed function; valid "
                             r"functions are abs, cos, exp, max, min, sin, sqrt, tanh"),
        ("log(t)", r"calls 'log', which is not an allowed function"),
        ("t.real", r"uses Attribute, which is not allowed"),
        ("sin.__call__(t)", r"calls .sin.__call__., which is not an allowed function"),
        ("x + 1", r"names 'x'; valid names are t, pi, e, abs"),
        ("__builtins__", r"names '__builtins__'"),
        ("(lambda: 1)()", r"calls .lambda: 1., which is not an allowed function"),
        ("[1, 2]", r"uses List"),
        ("t if t else 1", r"uses IfExp"),
        ("t > 1", r"uses Compare"),
        ("t // 2", r"uses FloorDiv"),
        ("sin(t", r"not a valid expression"),
        ("1/0", r"cannot be evaluated at t = 0: division by zero"),
        ("sqrt(-1)", r"cannot be evaluated at t = 0"),
    ],
)
def test_rejected_expressions(text, pattern):
    with pytest.raises(ConfigError, match=pattern):
        compile_gain(text)


def test_error_names_the_gain():
    with pytest.raises(ConfigError, match=r"k\[2\] = 'foo\(t\)' calls 'foo'"):
        CouplingGains(["1", "1", "foo(t)"])


def test_rejected_non_expressions():
    with pytest.raises(ConfigError, match="is not finite"):
        compile_gain(float("inf"))
    with pytest.raises(ConfigError, match="must be a number or an expression string"):
        compile_gain(None)
    with pytest.raises(ConfigError, match="at least one coupling gain"):
        CouplingGains([])
