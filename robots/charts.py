"""A strip of live charts drawn with numpy into the video frame (no plotting library per frame).

:class:`ChartStrip` keeps the recent history of each robot's consensus error and broadcasts
and draws, for the last ``window`` seconds (time runs left to right, "now" at the right edge):

* top, ``ERROR_SHARE`` of the strip: each robot's consensus error ``|x_i - x_0|`` [m], one line
  per robot in its colour, on a scale that grows with the largest error in the window (at least
  ``MIN_SCALE_M``, rounded up to 1, 2 or 5 times a power of ten);
* bottom: the broadcast raster, one row per robot, a tick at each broadcast.

The image is (height, width, 3) uint8, first row at the top, with its labels written in
(Pillow's default font, each text rasterised once and cached).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from controllers.errors import BadValue

BACKGROUND = np.array([18, 20, 26], np.uint8)
GRID = np.array([52, 56, 66], np.uint8)
TEXT = np.array([215, 220, 228], np.uint8)
#: Share of the strip's height given to the error chart (the rest is the raster).
ERROR_SHARE = 0.62
#: Smallest full scale of the error chart [m].
MIN_SCALE_M = 0.02


def nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 5 times a power of ten that is >= x (x > 0)."""
    p = 10.0 ** math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * p >= x * (1 - 1e-12):
            return m * p
    return 10.0 * p


class ChartStrip:
    """Charts of the last ``window`` s of a team's consensus errors and broadcasts.

    Args:
        rgba: (N, 4) robot colours in [0, 1] (alpha ignored).
        width, height: strip size [px] (height >= 20).
        window: time span shown [s].
    """

    def __init__(self, rgba, width: int, height: int, window: float = 10.0):
        self.rgb = (np.asarray(rgba, float)[:, :3] * 255).astype(np.uint8)
        self.n = len(self.rgb)
        self.width, self.height = int(width), int(height)
        if self.height < 20 or self.width < 20:
            raise BadValue(f"chart strip must be at least 20x20 px, got {width}x{height}")
        if not window > 0:
            raise BadValue(f"window must be > 0 s, got {window!r}")
        self.window = float(window)
        self._t: list[float] = []
        self._e: list[np.ndarray] = []
        self._fire_t: list[float] = []
        self._fire_i: list[int] = []
        self.scale = MIN_SCALE_M
        from PIL import ImageFont

        self._font = ImageFont.load_default(size=max(10, round(self.height * 0.13)))
        self._glyphs: dict[str, np.ndarray] = {}

    def push(self, t: float, error, fired) -> None:
        """Record time t [s], the errors (N,) [m] and who broadcast (N,) bool at t."""
        t = float(t)
        self._t.append(t)
        self._e.append(np.asarray(error, float).reshape(self.n))
        for i in np.flatnonzero(np.asarray(fired, bool)):
            self._fire_t.append(t)
            self._fire_i.append(int(i))
        # forget what no later draw can show: a draw reads t >= its first column's left edge,
        # t_last - window - window / (2 width), which only grows; keeps draw() and memory flat
        cutoff = t - self.window - self.window / self.width
        k = bisect.bisect_left(self._t, cutoff)
        if k:
            del self._t[:k], self._e[:k]
        k = bisect.bisect_left(self._fire_t, cutoff)
        if k:
            del self._fire_t[:k], self._fire_i[:k]

    def _columns(self) -> np.ndarray:
        """Time at the centre of each pixel column [s]."""
        t1 = self._t[-1] if self._t else 0.0
        return t1 - self.window + (np.arange(self.width) + 0.5) * (self.window / self.width)

    def _text(self, text: str) -> np.ndarray:
        """(h, w) bool mask of ``text`` in Pillow's default font (cached)."""
        mask = self._glyphs.get(text)
        if mask is None:
            from PIL import Image, ImageDraw

            left, top, right, bottom = self._font.getbbox(text)
            im = Image.new("L", (right + 2, bottom + 2))
            ImageDraw.Draw(im).text((1, 1), text, fill=255, font=self._font)
            mask = np.asarray(im) > 96
            self._glyphs[text] = mask
        return mask

    def _write(self, img: np.ndarray, text: str, x: int, y: int) -> None:
        mask = self._text(text)
        h = min(mask.shape[0], img.shape[0] - y)
        w = min(mask.shape[1], img.shape[1] - x)
        img[y:y + h, x:x + w][mask[:h, :w]] = TEXT

    def draw(self) -> np.ndarray:
        """The strip as (height, width, 3) uint8, its labels written in."""
        img = np.empty((self.height, self.width, 3), np.uint8)
        img[:] = BACKGROUND
        he = int(round(self.height * ERROR_SHARE))
        img[he, :] = GRID
        img[0, :] = GRID
        if self._t:
            tc = self._columns()
            t0 = tc[0] - self.window / self.width
            self._lines(img, he, tc, t0)
            self._raster(img, he, tc, t0)
        self._write(img, f"consensus error |x_i - x_0|  (full scale {self.scale:g} m, last "
                    f"{self.window:g} s)", 4, 2)
        self._write(img, "broadcasts", 4, he + 2)
        return img

    def _lines(self, img, he, tc, t0) -> None:
        t = np.asarray(self._t)
        lo = np.searchsorted(t, t0)
        e = np.asarray(self._e[lo:])
        t = t[lo:]
        if not len(t):
            return
        self.scale = nice_ceiling(max(float(e.max()), MIN_SCALE_M))
        cols = np.flatnonzero((tc >= t[0]) & (tc <= t[-1] + 1e-9))
        if not len(cols):
            return
        span = he - 3
        for i in range(self.n):
            v = np.interp(tc[cols], t, e[:, i])
            y = 2 + np.round((1.0 - np.clip(v / self.scale, 0, 1)) * span).astype(int)
            prev = np.concatenate([y[:1], y[:-1]])
            top, length = np.minimum(y, prev), np.abs(y - prev) + 2  # 2 px thick
            for k in range(int(length.max())):
                sel = k < length
                img[np.minimum(top[sel] + k, he - 1), cols[sel]] = self.rgb[i]

    def _raster(self, img, he, tc, t0) -> None:
        ft = np.asarray(self._fire_t)
        keep = ft >= t0
        if not keep.any():
            return
        fi = np.asarray(self._fire_i, int)[keep]
        x = np.clip(((ft[keep] - tc[0]) / self.window * self.width).astype(int), 0,
                    self.width - 2)
        band = (self.height - he - 1) / self.n
        occupied = np.zeros((self.n, self.width), bool)
        occupied[fi, x] = True
        occupied[fi, x + 1] = True
        for i in range(self.n):
            r0 = he + 1 + int(i * band + 0.15 * band)
            r1 = max(r0 + 1, he + 1 + int((i + 1) * band - 0.15 * band))
            img[r0:r1, occupied[i]] = self.rgb[i]
