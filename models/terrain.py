"""Seeded smooth terrain (heightfield) and the ground friction map.

Pure numpy: nothing here imports mujoco. The scene builder turns a :class:`Terrain` into an
MJCF ``<hfield>`` with inline elevation data, and the run-time code asks it for the friction
under each wheel (:meth:`Terrain.friction_at`) and for the ground height
(:meth:`Terrain.height_at`).

Height model
    ``h(x, y) = amplitude * sum_j a_j cos(k_j . (x, y) + phi_j) / sum_j a_j``: a sum of
    ``n_modes`` plane waves with random directions and phases whose wave numbers spread over
    two octaves around ``2 pi roughness`` and whose amplitudes fall as ``1/|k_j|``. The
    modes are drawn from the seed only, so the height at a world point does not depend on
    the extent or resolution of the grid (a bigger terrain only adds ground around the same
    bumps), and ``|h| <= amplitude`` everywhere (typical peaks reach 50-80 % of it).
    The steepest possible slope is ``amplitude * sum_j a_j |k_j| / sum_j a_j``
    (:meth:`Terrain.max_slope_bound`).

Interpolation
    :meth:`Terrain.height_at` reproduces MuJoCo's heightfield exactly: MuJoCo splits every
    grid cell into two triangles along the diagonal from node (row r, col c) to
    (r+1, c+1) and interpolates linearly on each, so the function is piecewise linear
    (not bilinear; on smooth terrain the two differ by well under a millimetre).
    Grid layout (model order, as in ``mjModel.hfield_data``): row r is at
    ``y = -hy + r * dy``, column c at ``x = -hx + c * dx``.

Friction map
    ``base_friction`` everywhere, overridden inside each :class:`Patch` (circle or
    rectangle); where patches overlap, the one listed last wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.errors import BadValue
from controllers.portable import LN2, exp, mat, sin_cos

#: Default sliding friction coefficients of the named patch kinds.
PATCH_FRICTION = {"mud": 0.3, "slush": 0.2, "ice": 0.08}
#: Default render colours (RGBA) of the named patch kinds; others are drawn grey-violet.
PATCH_RGBA = {
    "mud": (0.30, 0.19, 0.10, 1.0),
    "slush": (0.86, 0.92, 0.97, 1.0),
    "ice": (0.86, 0.92, 0.97, 1.0),
}
_OTHER_RGBA = (0.55, 0.5, 0.65, 1.0)
#: up to this many points :meth:`Terrain.friction_at` loops in Python floats (fewer calls)
SMALL_QUERY = 32


def _pair(value, name: str) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise BadValue(f"{name} must be two numbers (x, y), got {value!r}") from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise BadValue(f"{name} must be two finite numbers (x, y), got {value!r}")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class Patch:
    """A low-friction region of the ground, drawn in the render.

    Give exactly one of ``radius`` (circle) or ``half_size`` (axis-aligned rectangle).

    Attributes:
        kind: label; "mud", "slush" and "ice" have a default friction and colour
            (:data:`PATCH_FRICTION`, :data:`PATCH_RGBA`), other labels need ``friction``.
        center: (x, y) centre in the world frame [m].
        radius: circle radius [m].
        half_size: rectangle half extents (hx, hy) [m].
        friction: sliding friction coefficient [-], >= 0. Default from :data:`PATCH_FRICTION`.
        rgba: render colour; default from :data:`PATCH_RGBA`.
    """

    kind: str
    center: tuple[float, float]
    radius: float | None = None
    half_size: tuple[float, float] | None = None
    friction: float | None = None
    rgba: tuple[float, float, float, float] | None = None

    def __post_init__(self):
        object.__setattr__(self, "center", _pair(self.center, "Patch.center"))
        if (self.radius is None) == (self.half_size is None):
            raise BadValue(
                f"Patch {self.kind!r} at {self.center}: give exactly one of radius (circle) "
                f"or half_size (rectangle), got radius={self.radius!r}, "
                f"half_size={self.half_size!r}"
            )
        if self.radius is not None:
            if not (math.isfinite(self.radius) and self.radius > 0):
                raise BadValue(f"Patch {self.kind!r}: radius must be > 0 m, got {self.radius!r}")
        else:
            hs = _pair(self.half_size, "Patch.half_size")
            if min(hs) <= 0:
                raise BadValue(f"Patch {self.kind!r}: half_size must be > 0 m, got {hs}")
            object.__setattr__(self, "half_size", hs)
        if self.friction is None:
            if self.kind not in PATCH_FRICTION:
                raise BadValue(
                    f"Patch kind {self.kind!r} has no default friction; give friction= or "
                    f"use one of {sorted(PATCH_FRICTION)}"
                )
            object.__setattr__(self, "friction", PATCH_FRICTION[self.kind])
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise BadValue(
                f"Patch {self.kind!r}: friction must be >= 0 (a coefficient, e.g. ice 0.08, "
                f"mud 0.3), got {self.friction!r}"
            )
        if self.rgba is None:
            object.__setattr__(self, "rgba", PATCH_RGBA.get(self.kind, _OTHER_RGBA))
        elif len(self.rgba) != 4:
            raise BadValue(f"Patch {self.kind!r}: rgba must have 4 entries, got {self.rgba}")

    @classmethod
    def ice(cls, center, radius=None, half_size=None, friction=None) -> Patch:
        """An ice patch (friction 0.08 unless given)."""
        return cls("ice", center, radius=radius, half_size=half_size, friction=friction)

    @classmethod
    def mud(cls, center, radius=None, half_size=None, friction=None) -> Patch:
        """A mud patch (friction 0.3 unless given)."""
        return cls("mud", center, radius=radius, half_size=half_size, friction=friction)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Mask of the points inside the patch. xy: (K, 2) [m] -> (K,) bool."""
        d = np.asarray(xy, dtype=float) - np.asarray(self.center)
        if self.radius is not None:
            return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= self.radius**2
        hx, hy = self.half_size
        return (np.abs(d[:, 0]) <= hx) & (np.abs(d[:, 1]) <= hy)

    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box (xmin, xmax, ymin, ymax) [m]."""
        cx, cy = self.center
        hx, hy = (self.radius, self.radius) if self.radius is not None else self.half_size
        return cx - hx, cx + hx, cy - hy, cy + hy


@dataclass(frozen=True)
class Obstacle:
    """A rock or wall standing on the ground: an upright box, static, that robots collide
    with and that blocks radio links (models.scene puts it in the radio's geom group).

    Attributes:
        center: (x, y) centre of its footprint [m].
        half_size: (hx, hy) half extents of its footprint [m], > 0 (axis-aligned).
        height: how far its top stands above the ground at its centre [m], > 0.
        rgba: render colour.
    """

    center: tuple[float, float]
    half_size: tuple[float, float]
    height: float
    rgba: tuple[float, float, float, float] = (0.48, 0.46, 0.43, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "center", _pair(self.center, "obstacle center"))
        hs = _pair(self.half_size, "obstacle half_size")
        if min(hs) <= 0:
            raise BadValue(f"obstacle half_size must be > 0 m, got {hs}")
        object.__setattr__(self, "half_size", hs)
        h = self.height
        if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h) \
                or h <= 0:
            raise BadValue(f"obstacle height must be finite and > 0 m, got {h!r}")
        object.__setattr__(self, "height", float(h))
        if len(self.rgba) != 4:
            raise BadValue(f"obstacle rgba must have 4 entries, got {self.rgba}")
        object.__setattr__(self, "rgba", tuple(float(v) for v in self.rgba))


@dataclass(frozen=True)
class TerrainConfig:
    """Parameters of the ground.

    Attributes:
        half_size: (hx, hy) half extents of the heightfield [m], centred on the world
            origin; None lets the scene size it to the route (see ``SceneConfig``).
        resolution: grid spacing [m], > 0. The default 0.2 m follows the default bumps
            (wavelengths >= 1.4 m) to < 1 mm and keeps contact and rendering cheap.
        amplitude: bound on |height| [m], >= 0; 0 gives flat ground.
        roughness: spatial frequency of the bumps [1/m], > 0; the bump wavelength is
            about 1/roughness (0.5 to 2 times it).
        n_modes: number of plane waves summed, >= 1.
        base_friction: sliding friction of the ground outside patches [-], >= 0.
        patches: low-friction regions, see :class:`Patch`.
        obstacles: rocks and walls on the ground, see :class:`Obstacle`.
    """

    half_size: tuple[float, float] | None = None
    resolution: float = 0.2
    amplitude: float = 0.08
    roughness: float = 0.35
    n_modes: int = 16
    base_friction: float = 1.0
    patches: tuple[Patch, ...] = field(default_factory=tuple)
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)

    def __post_init__(self):
        if self.half_size is not None:
            hs = _pair(self.half_size, "TerrainConfig.half_size")
            if min(hs) <= 0:
                raise BadValue(f"TerrainConfig.half_size must be > 0 m, got {hs}")
            object.__setattr__(self, "half_size", hs)
        checks = [
            ("resolution", self.resolution, lambda v: v > 0, "> 0 m"),
            ("amplitude", self.amplitude, lambda v: v >= 0, ">= 0 m"),
            ("roughness", self.roughness, lambda v: v > 0, "> 0 1/m"),
            ("base_friction", self.base_friction, lambda v: v >= 0, ">= 0"),
        ]
        for name, value, ok, rng in checks:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok(value)):
                raise BadValue(f"TerrainConfig.{name} must be {rng}, got {value!r}")
        if not (isinstance(self.n_modes, int) and self.n_modes >= 1):
            raise BadValue(f"TerrainConfig.n_modes must be an int >= 1, got {self.n_modes!r}")
        patches = tuple(self.patches)
        for p in patches:
            if not isinstance(p, Patch):
                raise BadValue(f"TerrainConfig.patches must hold Patch objects, got {p!r}")
        object.__setattr__(self, "patches", patches)
        obstacles = tuple(self.obstacles)
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise BadValue(f"TerrainConfig.obstacles must hold Obstacle objects, got {o!r}")
        object.__setattr__(self, "obstacles", obstacles)


class Terrain:
    """A sampled heightfield plus friction map, reproducible from (config, seed, extent).

    Args:
        config: the terrain parameters.
        seed: random seed of the bump pattern.
        half_size: (hx, hy) half extents [m]; required if ``config.half_size`` is None.

    Attributes:
        x: (ncol,) column x coordinates [m]; y: (nrow,) row y coordinates [m].
        heights: (nrow, ncol) world heights of the grid nodes [m] (model order: row 0 at -hy).
    """

    def __init__(self, config: TerrainConfig, seed: int = 0, half_size=None):
        self.config = config
        hs = config.half_size if half_size is None else _pair(half_size, "half_size")
        if hs is None:
            raise BadValue("Terrain needs half_size: set TerrainConfig.half_size or pass it")
        self.half_size = hs
        self.seed = int(seed)
        hx, hy = hs
        self.ncol = max(2, int(round(2 * hx / config.resolution)) + 1)
        self.nrow = max(2, int(round(2 * hy / config.resolution)) + 1)
        self.x = np.linspace(-hx, hx, self.ncol)
        self.y = np.linspace(-hy, hy, self.nrow)
        self.dx = 2 * hx / (self.ncol - 1)
        self.dy = 2 * hy / (self.nrow - 1)
        self._k, self._phase, self._amp = self._modes()
        self._patch_tests = tuple(
            (np.asarray(p.center, dtype=float), p.radius**2 if p.radius is not None else None,
             None if p.radius is not None else np.asarray(p.half_size, dtype=float), p.friction)
            for p in config.patches
        )
        gx, gy = np.meshgrid(self.x, self.y)  # (nrow, ncol)
        self.heights = self.analytic_height(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(
            self.nrow, self.ncol
        )

    # -- bumps -------------------------------------------------------------------------------
    def _modes(self):
        c = self.config
        rng = np.random.default_rng([self.seed, 0x7E88A1])
        # 2^u as exp(u ln 2), and the wave directions, kernel-independent (controllers.portable)
        kmag = 2 * np.pi * c.roughness * exp(rng.uniform(-1.0, 1.0, c.n_modes) * LN2)
        ang = rng.uniform(0, 2 * np.pi, c.n_modes)
        s, co = sin_cos(ang)
        k = kmag[:, None] * np.stack([co, s], 1)
        phase = rng.uniform(0, 2 * np.pi, c.n_modes)
        amp = 1.0 / kmag
        return k, phase, amp * (c.amplitude / amp.sum())

    def analytic_height(self, xy: np.ndarray) -> np.ndarray:
        """The smooth height function the grid samples. xy: (K, 2) [m] -> (K,) [m]."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return mat(sin_cos(mat(xy, self._k.T) + self._phase)[1], self._amp)

    def max_slope_bound(self) -> float:
        """Upper bound on |grad h| of the analytic surface [m/m]."""
        return float(self._amp @ np.linalg.norm(self._k, axis=1))

    # -- queries -----------------------------------------------------------------------------
    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Ground height under each point, exactly as MuJoCo's hfield triangles give it.

        Points outside the grid are clamped to its border.

        Args:
            xy: (K, 2) world positions [m].
        Returns:
            (K,) heights [m].
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        hx, hy = self.half_size
        fc = np.clip((xy[:, 0] + hx) / self.dx, 0, self.ncol - 1)
        fr = np.clip((xy[:, 1] + hy) / self.dy, 0, self.nrow - 1)
        c = np.minimum(fc.astype(int), self.ncol - 2)
        r = np.minimum(fr.astype(int), self.nrow - 2)
        u = fc - c  # along x (columns)
        v = fr - r  # along y (rows)
        h = self.heights
        h00, h10 = h[r, c], h[r, c + 1]
        h01, h11 = h[r + 1, c], h[r + 1, c + 1]
        lower = u >= v  # triangle (r,c)-(r,c+1)-(r+1,c+1)
        return np.where(
            lower,
            h00 + u * (h10 - h00) + v * (h11 - h10),
            h00 + u * (h11 - h01) + v * (h01 - h00),
        )

    def height_at_point(self, x: float, y: float) -> float:
        """:meth:`height_at` of one point in plain float arithmetic (the same operations, so
        the same value; for per-step checks, where numpy's call overhead dominates)."""
        hx, hy = self.half_size
        fc = min(max((x + hx) / self.dx, 0.0), self.ncol - 1.0)
        fr = min(max((y + hy) / self.dy, 0.0), self.nrow - 1.0)
        c = min(int(fc), self.ncol - 2)
        r = min(int(fr), self.nrow - 2)
        u, v = fc - c, fr - r
        h = self.heights
        h00, h10 = float(h[r, c]), float(h[r, c + 1])
        h01, h11 = float(h[r + 1, c]), float(h[r + 1, c + 1])
        if u >= v:
            return h00 + u * (h10 - h00) + v * (h11 - h10)
        return h00 + u * (h11 - h01) + v * (h01 - h00)

    def friction_at(self, xy: np.ndarray) -> np.ndarray:
        """Sliding friction coefficient of the ground at each point.

        Args:
            xy: (K, 2) world positions [m].
        Returns:
            (K,) friction coefficients [-].
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(xy) <= SMALL_QUERY:  # the same arithmetic in Python floats: faster for a few
            return np.array(self._friction_small(xy.tolist()))
        mu = np.full(len(xy), self.config.base_friction)
        # = Patch.contains for each patch (same arithmetic), with the patch data prepared once
        for center, r2, half, friction in self._patch_tests:
            d = xy - center
            if r2 is not None:
                inside = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= r2
            else:
                b = np.abs(d) <= half
                inside = b[:, 0] & b[:, 1]
            mu[inside] = friction
        return mu

    def friction_at_flat(self, xy: list) -> list[float]:
        """:meth:`friction_at` of ``[x0, y0, x1, y1, ...]`` [m] as a list, in Python floats
        (the same operations, so the same values; for a few points per control step)."""
        return self._friction_small(zip(xy[0::2], xy[1::2], strict=True))

    def _friction_small(self, points) -> list[float]:
        """:meth:`friction_at` of a list of (x, y) in Python floats (the same operations)."""
        tests = self.__dict__.get("_patch_tests_py")
        if tests is None:
            tests = self._patch_tests_py = [
                (float(c[0]), float(c[1]), r2, None if h is None else (float(h[0]), float(h[1])),
                 f) for c, r2, h, f in self._patch_tests]
        base = self.config.base_friction
        out = []
        for x, y in points:
            mu = base
            for cx, cy, r2, half, friction in tests:
                dx, dy = x - cx, y - cy
                if r2 is not None:
                    if dx * dx + dy * dy <= r2:
                        mu = friction
                elif abs(dx) <= half[0] and abs(dy) <= half[1]:
                    mu = friction
            out.append(mu)
        return out

    # -- export ------------------------------------------------------------------------------
    def hfield_data(self) -> tuple[np.ndarray, float, float]:
        """Data for an MJCF hfield: (normalised (nrow, ncol) in [0, 1], z_min [m], z_range [m]).

        The hfield geom goes at z = z_min with size[2] = z_range; for flat ground the range
        is a tiny positive number (MuJoCo needs size[2] > 0) over all-zero data.
        """
        zmin = float(self.heights.min())
        zrange = float(self.heights.max() - zmin)
        if zrange < 1e-9:
            return np.zeros_like(self.heights), zmin, 1e-6
        return (self.heights - zmin) / zrange, zmin, zrange
