"""Bounded time-varying coupling gains ``k_i(t)`` of the consensus law (3.15).

A gain is written as a small expression of time ``t`` [s], e.g. ``"0.5*sin(t)"`` or ``"2"``.
Expressions are parsed with :mod:`ast` and only numbers, ``t``, ``pi``, ``e``, the operators
``+ - * / **`` and the functions below are accepted, so a scenario file cannot run code.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Sequence

import numpy as np

from controllers.errors import BadValue
from controllers.portable import exp_scalar, sin_cos_scalar

#: the functions a gain expression may call, libm's (``math``): glibc picks an FMA or SSE2
#: variant of sin, cos and exp per CPU, so their last bits may differ between machines. The
#: linear scenarios keep them: their continuous simulator (scipy's Radau, on LAPACK) depends on
#: the machine's kernels anyway.
FUNCTIONS = {
    "sin": math.sin,
    "cos": math.cos,
    "exp": math.exp,
    "tanh": math.tanh,
    "sqrt": math.sqrt,
    "abs": abs,
    "min": min,
    "max": max,
}


def _portable_exp(x: float) -> float:
    """:func:`controllers.portable.exp_scalar`, raising OverflowError as ``math.exp`` does."""
    y = exp_scalar(x)
    if y == math.inf and x != math.inf:
        raise OverflowError("math range error")
    return y


#: the same names with sin, cos and exp of :mod:`controllers.portable` (the same bits on every
#: machine), for the robots' sampled loop; ``tanh`` and ``**`` stay libm's
PORTABLE_FUNCTIONS = {
    **FUNCTIONS,
    "sin": lambda x: sin_cos_scalar(x)[0],
    "cos": lambda x: sin_cos_scalar(x)[1],
    "exp": _portable_exp,
}
CONSTANTS = {"pi": math.pi, "e": math.e}
_ALLOWED = (
    ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load, ast.Constant,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd,
)


def compile_gain(text: str | float, name: str = "k", functions: dict = FUNCTIONS):
    """Compile a gain expression into a function ``f(t: float) -> float`` calling
    ``functions`` (:data:`FUNCTIONS` or :data:`PORTABLE_FUNCTIONS`, the same names).

    Raises:
        ConfigError: the expression uses anything but the allowed names and operators.
    """
    if isinstance(text, int | float):
        value = float(text)
        if not math.isfinite(value):
            raise BadValue(f"{name} = {text!r} is not finite")
        return lambda t, v=value: v
    if not isinstance(text, str):
        raise BadValue(f"{name} must be a number or an expression string, got {text!r}")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise BadValue(f"{name} = {text!r} is not a valid expression: {exc.msg}") from None
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED):
            raise BadValue(
                f"{name} = {text!r} uses {type(node).__name__}, which is not allowed; "
                "use numbers, t, pi, e, + - * / ** and " + ", ".join(sorted(FUNCTIONS))
            )
        if isinstance(node, ast.Name) and node.id not in FUNCTIONS | CONSTANTS | {"t": 0}:
            raise BadValue(
                f"{name} = {text!r} names {node.id!r}; valid names are t, pi, e, "
                + ", ".join(sorted(FUNCTIONS))
            )
        if isinstance(node, ast.Constant) and (
            isinstance(node.value, bool) or not isinstance(node.value, int | float)
        ):
            raise BadValue(f"{name} = {text!r} has the constant {node.value!r}; only numbers "
                              "are allowed")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and not (
            isinstance(node.right, ast.Constant) and abs(node.right.value) <= 8
        ):
            raise BadValue(f"{name} = {text!r}: an exponent must be a number between -8 and "
                              "8 (use exp() for growth)")
        if isinstance(node, ast.Call) and not (
            isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS
        ):
            called = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise BadValue(
                f"{name} = {text!r} calls {called!r}, which is not an allowed function; "
                "valid functions are " + ", ".join(sorted(FUNCTIONS))
            )
    code = compile(tree, f"<gain {name}>", "eval")
    env = {"__builtins__": {}, **functions, **CONSTANTS}

    def gain(t: float, _code=code, _env=env) -> float:
        return float(eval(_code, _env, {"t": t}))  # noqa: S307 - AST whitelisted above

    try:
        gain(0.0)
    except (ValueError, ZeroDivisionError, OverflowError) as exc:
        raise BadValue(f"{name} = {text!r} cannot be evaluated at t = 0: {exc}") from None
    return gain


class CouplingGains:
    """The N gains ``k_i(t)``, evaluated together.

    Identical expressions are evaluated once per call, so the paper's five gains (two
    distinct expressions) cost two evaluations. ``functions`` is what the expressions may
    call: libm's :data:`FUNCTIONS` or the kernel-independent :data:`PORTABLE_FUNCTIONS`.
    """

    def __init__(self, expressions: Sequence[str | float], functions: dict = FUNCTIONS):
        self.expressions = [e if isinstance(e, str) else float(e) for e in expressions]
        if len(self.expressions) == 0:
            raise BadValue("at least one coupling gain is needed")
        uniq: dict = {}
        self._index = np.empty(len(self.expressions), dtype=int)
        for i, e in enumerate(self.expressions):
            key = repr(e)
            if key not in uniq:
                uniq[key] = (len(uniq), compile_gain(e, f"k[{i}]", functions))
            self._index[i] = uniq[key][0]
        self._funcs = [f for _, f in sorted(uniq.values(), key=lambda p: p[0])]
        # all gains constant: the (N,) vector once
        self._const = (np.array([float(e) for e in self.expressions])
                       if all(isinstance(e, float) for e in self.expressions) else None)
        if self._const is not None:
            self._const.setflags(write=False)

    @property
    def constant(self) -> np.ndarray | None:
        """(N,) the gains when every one is a number (read-only), else None."""
        return self._const

    @property
    def n(self) -> int:
        return len(self.expressions)

    def __call__(self, t: float) -> np.ndarray:
        """(N,) gains at time ``t``."""
        if self._const is not None:
            return self._const.copy()
        vals = np.array([f(t) for f in self._funcs])
        return vals[self._index]

    def bound(self, t_end: float, samples: int = 20001) -> float:
        """``kbar = max_i max_{0<=t<=t_end} |k_i(t)|`` on a fine grid (raises if unbounded)."""
        vals = self._sample(t_end, samples)
        if not np.all(np.isfinite(vals)):
            bad = int(np.argwhere(~np.isfinite(vals))[0][0])
            raise BadValue(
                f"coupling gain {self.expressions[int(np.flatnonzero(self._index == bad)[0])]!r} "
                f"is not finite on [0, {t_end}]"
            )
        return float(np.abs(vals).max())

    def min_value(self, t_end: float, samples: int = 20001) -> float:
        """Smallest value of any gain on ``[0, t_end]`` (negative means (3.15)'s k_i >= 0 fails)."""
        return float(self._sample(t_end, samples).min())

    def ranges(self, t_end: float, samples: int = 20001) -> np.ndarray:
        """(N, 2) each gain's ``[min, max]`` over ``[0, t_end]`` on the grid of :meth:`bound`:
        the box of ``K(t) = diag(k_i(t))`` that Theorem 3's matrix reading checks."""
        vals = self._sample(t_end, samples)
        if not np.all(np.isfinite(vals)):
            self.bound(t_end, samples)  # raises, naming the gain
        per_gain = np.stack([vals.min(axis=1), vals.max(axis=1)], axis=1)
        return per_gain[self._index]

    def _sample(self, t_end: float, samples: int) -> np.ndarray:
        """(n_distinct, samples) values on a uniform grid of ``[0, t_end]``.

        Raises:
            ConfigError: an expression cannot be evaluated somewhere on the grid.
        """
        ts = np.linspace(0.0, max(t_end, 1e-9), samples)
        out = np.empty((len(self._funcs), samples))
        for k, f in enumerate(self._funcs):
            for j, t in enumerate(ts):
                try:
                    out[k, j] = f(t)
                except (ValueError, ZeroDivisionError, OverflowError) as exc:
                    expr = self.expressions[int(np.flatnonzero(self._index == k)[0])]
                    raise BadValue(
                        f"coupling gain {expr!r} cannot be evaluated at t = {t:.6g}: {exc}"
                    ) from None
        return out
