"""Ticks of the charts' value axes: positions on round numbers and labels that follow the range.

uPlot's default labels of a numeric axis keep at most three decimals, so an axis between
0.0008 and 0.0012 reads "0.001" at every tick. viser sends chart options as JSON, so the page
cannot hand uPlot a formatting function; instead :class:`ValueAxis` computes the ticks here
and sends them as static ``splits`` and ``values``, with the scale's range locked to the
first and last tick. The ticks change only when the data leave that range or shrink well
inside it, so a rolling chart is not rebuilt at every update.

Ticks are multiples of a step of 1, 2 or 5 x 10^k; labels carry the step's decimals (fixed
point, e.g. ``0.0008``), or scientific notation (``2e-7``) when that is shorter than a fixed
label longer than :data:`MAX_FIXED` characters.
"""

from __future__ import annotations

import math

import numpy as np

#: Mantissas of the tick steps of one decade (the step is one of them times 10^k).
STEP_MANTISSAS = (1.0, 2.0, 5.0, 10.0)
#: Intervals an axis is cut into, at most about (between 2 and 7 with the mantissas above).
TICK_INTERVALS = 5
#: Longest fixed-point label [characters] kept without comparing it to scientific notation.
MAX_FIXED = 8
#: The data keep their ticks while they span at least this share of the axis (a fresh fit
#: spans at least half of it).
MIN_FILL = 0.4
#: Width of the value axis [CSS px]: a base for the ticks and gap, plus so much a character.
AXIS_BASE_PX = 22
CHAR_PX = 7
#: Narrowest value axis [CSS px] (uPlot's default is 50).
MIN_AXIS_PX = 64


def tick_step(lo: float, hi: float, intervals: int = TICK_INTERVALS) -> float:
    """The smallest step 1, 2 or 5 x 10^k that cuts [lo, hi] (lo < hi, finite) into at most
    ``intervals`` intervals."""
    raw = (hi - lo) / intervals
    k = math.floor(math.log10(raw))
    return next(m * 10.0**k for m in STEP_MANTISSAS if m * 10.0**k >= raw * (1 - 1e-12))


def padded_range(lo: float, hi: float) -> tuple[float, float]:
    """[lo, hi] widened when it is (nearly) a single value: by 10 % of that value either side,
    or to [0, 1] around zero."""
    if hi - lo > 1e-9 * max(abs(lo), abs(hi)):
        return lo, hi
    c = 0.5 * (lo + hi)
    if c == 0:
        return 0.0, 1.0
    return c - 0.1 * abs(c), c + 0.1 * abs(c)


def nice_ticks(lo: float, hi: float, intervals: int = TICK_INTERVALS) -> np.ndarray:
    """(K,) ticks, multiples of :func:`tick_step`, from the last one at or below ``lo`` to the
    first one at or above ``hi`` (a single value is widened by :func:`padded_range`)."""
    lo, hi = padded_range(float(lo), float(hi))
    step = tick_step(lo, hi, intervals)
    first = math.floor(lo / step + 1e-9)
    last = math.ceil(hi / step - 1e-9)
    return np.arange(first, last + 1) * step


def _decimals(step: float) -> int:
    """Decimals that write every multiple of ``step`` (1, 2 or 5 x 10^k) exactly."""
    return max(0, -math.floor(math.log10(step) + 1e-9))


def _scientific(value: float, digits: int) -> str:
    """``value`` as ``m.mmme-k`` with ``digits`` decimals of the mantissa ("0" for zero)."""
    if value == 0:
        return "0"
    mantissa, exponent = f"{value:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def tick_labels(ticks: np.ndarray) -> tuple[str, ...]:
    """Labels of evenly spaced ``ticks`` (K >= 2, as :func:`nice_ticks` gives them) with the
    digits that tell neighbours apart: fixed point with the step's decimals, or scientific
    notation when the fixed labels are longer than :data:`MAX_FIXED` and the scientific ones
    shorter."""
    ticks = np.asarray(ticks, float)
    step = float(ticks[1] - ticks[0])
    d = _decimals(step)
    fixed = tuple(f"{t:.{d}f}" for t in ticks)
    if max(map(len, fixed)) <= MAX_FIXED:
        return fixed
    top = math.floor(math.log10(float(np.max(np.abs(ticks)))) + 1e-9)
    digits = max(0, top - math.floor(math.log10(step) + 1e-9))
    sci = tuple(_scientific(float(t), digits) for t in ticks)
    return sci if max(map(len, sci)) < max(map(len, fixed)) else fixed


class ValueAxis:
    """The value (y) axis of one chart, refitted to the data when they leave it.

    Attributes:
        ticks: (K,) current tick positions (in the data's unit).
        labels: their K labels (:func:`tick_labels`).
    """

    def __init__(self):
        self.ticks = nice_ticks(0.0, 1.0)
        self.labels = tick_labels(self.ticks)

    def fit(self, values) -> bool:
        """Refit to the finite ``values`` (any shape) if they leave the axis or span less than
        :data:`MIN_FILL` of it; True when the ticks changed. No finite value: no change."""
        y = np.asarray(values, float)
        y = y[np.isfinite(y)]
        if y.size == 0:
            return False
        lo, hi = float(y.min()), float(y.max())
        a, b = float(self.ticks[0]), float(self.ticks[-1])
        if a <= lo and hi <= b and hi - lo >= MIN_FILL * (b - a):
            return False
        ticks = nice_ticks(lo, hi)
        if np.array_equal(ticks, self.ticks):
            return False
        self.ticks, self.labels = ticks, tick_labels(ticks)
        return True

    def axis(self) -> dict:
        """uPlot options of the axis: static ``splits`` and ``values``, and a ``size`` [px]
        that fits the longest label."""
        width = max(MIN_AXIS_PX, AXIS_BASE_PX + CHAR_PX * max(map(len, self.labels)))
        return {"size": width, "splits": tuple(float(t) for t in self.ticks),
                "values": self.labels}

    def scale(self) -> dict:
        """uPlot options of the axis' scale: its range locked to the first and last tick."""
        return {"range": (float(self.ticks[0]), float(self.ticks[-1]))}
