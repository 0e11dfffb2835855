"""The link model: who hears whom, from where the antennas are and what lies between them.

Pure numpy; the robots' side (:mod:`robots.radio_link`) gives it the antenna positions and
which segments between antennas the ground or an obstacle cuts (MuJoCo rays), and it returns
the links in force as a :class:`controllers.graphs.topology.Topology`, every control step.

A link ``j -> i`` (i hears j; ``[receiver, sender]`` in every (N, N) array) is **allowed**
when the configured ``[team] graph`` has the edge ``{i, j}``; an allowed link is **up** when

* **range**: the antennas are within the *sender's* range ``range_j`` [m] (a transmit power:
  unequal ranges give one-way links), with a hysteresis: a link that is down comes up
  inside ``range_j`` and one that is up drops only beyond ``range_j + hysteresis``, so it
  does not flicker while two robots drive at the edge (:data:`DEFAULT_HYSTERESIS`, 0.3 m:
  twice the robots' position noise and wheel-slip jitter over a control step would be ~1 cm;
  0.3 m is a slot spacing's worth, so only a real change of distance switches a link);
* **line of sight** (``line_of_sight = true``): the straight segment between the two antennas
  is not cut by the terrain or an obstacle (robots and payloads do not block).

The leader's pin is a link too: with a **base station** (a point [m] and its own range) robot
i hears the leader while its antenna is within the base's range of the point (same hysteresis)
and, with line of sight, sees it; without one, the configured pins are always up (the leader
is heard wherever the followers are).

**Packet error rate** (optional, ``path_loss``): on a link that is up, each copy is lost with
the probability the log-distance path-loss model with log-normal shadowing gives
(Rappaport, *Wireless Communications: Principles and Practice*, 2nd ed., 2002, sec. 4.9,
eqs. 4.68-4.69a)::

    P_r(d) [dBm] = P_t - PL(d0) - 10 n log10(d / d0) + X,     d0 = 1 m
    PER = 1 / (1 + exp((P_r - S) / w))                      (a logistic waterfall)

with ``n`` the path-loss exponent (Rappaport's Table 4.2: 2 in free space, 2.7-3.5 urban, 3
chosen here for antennas near the ground), ``PL(d0) = 40 dB`` (free space at 1 m and 2.4 GHz,
``20 log10(4 pi d0 / lambda)``, lambda = 0.125 m), ``P_t`` the transmit power, ``S`` the
receiver's sensitivity and ``w`` the width of the waterfall [dB]. The shadowing ``X`` [dB]
is zero-mean Gaussian with standard deviation ``sigma`` and is correlated over distance
travelled as Gudmundson's exponential model (M. Gudmundson, "Correlation model for shadow
fading in mobile radio systems", Electronics Letters 27(23), 1991): ``E[X(d) X(d + D)] =
sigma^2 exp(-|D| / d_c)``, sampled as the AR(1) process ``X' = rho X + sqrt(1 - rho^2) sigma
W``, ``rho = exp(-D / d_c)``, with ``D`` the distance the link's two antennas travelled since
the last step (the sum of both displacements) and W a standard normal draw. Defaults are
Gudmundson's microcellular measurement (1700 MHz): ``sigma = 4.3 dB`` and a correlation of
0.3 at 10 m, ``d_c = 10 / ln(1 / 0.3) = 8.3 m``. Shadowing is reciprocal: ``X_ij = X_ji``.
Every draw comes from one generator seeded from the run's seed, in a fixed order.

What the link's numbers give the law is decided elsewhere: :mod:`controllers.network.switching`
(what a newly heard or a silent neighbour stands for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import BadShape, BadValue, UnknownName
from controllers.graphs.topology import Topology
from controllers.portable import LN2, exp

#: The hysteresis margin [m] past the range beyond which a link that is up drops.
DEFAULT_HYSTERESIS = 0.3
#: What a newly heard neighbour stands for (controllers.network.switching): nothing until its first
#: broadcast after the link came up ("wait"), or the sender broadcasts once ("broadcast").
LINK_UP_RULES = ("wait", "broadcast")

#: ln(10) / 10: dB -> natural-log units; log10(x) = ln(x) / ln(10)
_LN10 = 2.302585092994046


def ln(x) -> np.ndarray:
    """Natural logarithm of positive finite ``x`` (array), kernel-independent: the exponent
    split off exactly (``np.frexp``), then ``2 atanh(s)`` of the mantissa's ``s = (m - 1) /
    (m + 1)``, |s| < 0.172, by its series to s^25 (truncation below 1e-20), in elementwise
    ``+ - * /`` only. Within 2 ulp of the correctly rounded value (tests/test_radio.py)."""
    x = np.asarray(x, dtype=float)
    m, e = np.frexp(x)  # x = m 2^e, m in [0.5, 1)
    small = m < 0.7071067811865476
    m = np.where(small, 2.0 * m, m)
    e = np.where(small, e - 1, e).astype(float)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    acc = np.full_like(s, 1.0 / 25.0)
    for k in range(23, 0, -2):
        acc = acc * s2 + 1.0 / k
    return e * LN2 + 2.0 * s * acc


@dataclass(frozen=True)
class PathLoss:
    """Log-distance path loss with Gudmundson-correlated log-normal shadowing (module docs).

    Attributes:
        exponent: path-loss exponent n, > 0.
        reference_loss: PL(d0) at d0 = 1 m [dB].
        tx_power: P_t [dBm].
        sensitivity: S, the received power at which half the packets are lost [dBm].
        waterfall: w, the logistic width of the loss curve [dB], > 0.
        shadowing: sigma of the shadowing [dB], >= 0 (0: none).
        decorrelation: d_c of Gudmundson's model [m], > 0.
    """

    exponent: float = 3.0
    reference_loss: float = 40.0
    tx_power: float = 0.0
    sensitivity: float = -95.0
    waterfall: float = 1.0
    shadowing: float = 4.3
    decorrelation: float = 8.3

    def __post_init__(self):
        rules = {"exponent": (lambda v: v > 0, "> 0"), "reference_loss": (lambda v: True, ""),
                 "tx_power": (lambda v: True, ""), "sensitivity": (lambda v: True, ""),
                 "waterfall": (lambda v: v > 0, "> 0 dB"),
                 "shadowing": (lambda v: v >= 0, ">= 0 dB"),
                 "decorrelation": (lambda v: v > 0, "> 0 m")}
        for name, (ok, valid) in rules.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or not ok(v):
                raise BadValue(f"[network.path_loss] {name} must be a finite number "
                               f"{valid}".rstrip() + f", got {v!r}")
            object.__setattr__(self, name, float(v))

    def median_distance(self) -> float:
        """The distance [m] at which, without shadowing, half the packets are lost."""
        return math.exp((self.tx_power - self.reference_loss - self.sensitivity)
                        / (10.0 * self.exponent) * _LN10)

    def per(self, d: np.ndarray, shadow_db: np.ndarray) -> np.ndarray:
        """Packet error rate (...,) at distances ``d`` [m] (> 0) with shadowing ``shadow_db``."""
        d = np.maximum(np.asarray(d, dtype=float), 1e-3)
        pr = (self.tx_power - self.reference_loss - (10.0 * self.exponent / _LN10) * ln(d)
              + shadow_db)
        z = np.clip((pr - self.sensitivity) / self.waterfall, -700.0, 700.0)
        return 1.0 / (1.0 + exp(z))


@dataclass(frozen=True)
class RadioConfig:
    """What decides the links (module docstring). All off by default: every configured link
    always up: the configured graph.

    Attributes:
        range: the senders' ranges [m]: None (unlimited), one number for all, or one per robot.
        hysteresis: margin [m] past the range beyond which an up link drops, >= 0.
        line_of_sight: the terrain and obstacles block links.
        path_loss: a :class:`PathLoss`, or None (no distance-dependent losses).
        base: (x, y, z) of the leader's base station [m], or None (pins always up).
        base_range: the base station's range [m] (needed with ``base``).
        link_up: what a newly heard neighbour stands for, one of :data:`LINK_UP_RULES`.
        link_timeout: how long [s] a neighbour whose link dropped stays in the law's sum on
            its last copy (0: dropped at once).
        renormalise: keep each robot's degree ``sum_j a_ij`` as configured by scaling the
            weights of the neighbours it hears (False: the weights as they are).
        announce: a robot whose neighbourhood in force changed broadcasts at once (its pull
            point and degree changed; matters for the closed hold).
        seed: seed of the shadowing and packet-loss draws.
    """

    range: float | tuple[float, ...] | None = None
    hysteresis: float = DEFAULT_HYSTERESIS
    line_of_sight: bool = False
    path_loss: PathLoss | None = None
    base: tuple[float, float, float] | None = None
    base_range: float | None = None
    link_up: str = "broadcast"
    link_timeout: float = 0.5
    renormalise: bool = False
    announce: bool = False
    seed: int = 0

    def __post_init__(self):
        r = self.range
        if r is not None:
            vals = list(r) if isinstance(r, list | tuple) else [r]
            if not vals:
                raise BadValue("[network] range must be a number or a list of one per robot")
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, int | float) \
                        or not math.isfinite(v) or v <= 0:
                    raise BadValue(f"[network] range must be finite and > 0 m (one number, or "
                                   f"one per robot), got {v!r}")
            object.__setattr__(self, "range", tuple(float(v) for v in vals)
                               if isinstance(r, list | tuple) else float(r))
        h = self.hysteresis
        if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h) \
                or h < 0:
            raise BadValue(f"[network] hysteresis must be a finite margin >= 0 m, got {h!r}")
        object.__setattr__(self, "hysteresis", float(h))
        if not isinstance(self.line_of_sight, bool):
            raise BadValue(f"[network] line_of_sight must be true or false, got "
                           f"{self.line_of_sight!r}")
        if self.path_loss is not None and not isinstance(self.path_loss, PathLoss):
            raise BadValue("[network] path_loss must be a table of the path-loss model")
        if (self.base is None) != (self.base_range is None):
            raise BadValue("[network] base and base_range go together: give both or neither")
        if self.base is not None:
            b = np.asarray(self.base, dtype=float).reshape(-1)
            if b.shape != (3,) or not np.all(np.isfinite(b)):
                raise BadShape(f"[network] base must be a point [x, y, z] in metres, got "
                               f"{self.base!r}")
            object.__setattr__(self, "base", tuple(b.tolist()))
            br = self.base_range
            if isinstance(br, bool) or not isinstance(br, int | float) \
                    or not math.isfinite(br) or br <= 0:
                raise BadValue(f"[network] base_range must be finite and > 0 m, got {br!r}")
            object.__setattr__(self, "base_range", float(br))
        if self.link_up not in LINK_UP_RULES:
            raise UnknownName(f"[network] link_up {self.link_up!r} is unknown; valid: "
                              f"{', '.join(LINK_UP_RULES)}", name=self.link_up,
                              valid=LINK_UP_RULES)
        t = self.link_timeout
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) \
                or t < 0:
            raise BadValue(f"[network] link_timeout must be a time >= 0 s, got {t!r}")
        object.__setattr__(self, "link_timeout", float(t))
        for name in ("renormalise", "announce"):
            if not isinstance(getattr(self, name), bool):
                raise BadValue(f"[network] {name} must be true or false, got "
                               f"{getattr(self, name)!r}")

    @property
    def active(self) -> bool:
        """True when anything can take a link down (else the configured graph is in force)."""
        return (self.range is not None or self.line_of_sight or self.path_loss is not None
                or self.base is not None)

    def ranges(self, n: int) -> np.ndarray:
        """(N,) each robot's range [m] (inf: unlimited)."""
        r = self.range
        if r is None:
            return np.full(n, np.inf)
        if isinstance(r, tuple):
            if len(r) != n:
                raise BadShape(f"[network] range lists {len(r)} ranges for {n} robots")
            return np.array(r, dtype=float)
        return np.full(n, float(r))


def pair_distances(points: np.ndarray) -> np.ndarray:
    """(N, N) Euclidean distances between the rows of ``points`` (N, 3) [m], each the square
    root of the squares summed in order (kernel-independent)."""
    diff = points[:, None, :] - points[None, :, :]
    sq = diff[..., 0] * diff[..., 0]
    for k in range(1, diff.shape[-1]):
        sq += diff[..., k] * diff[..., k]
    return np.sqrt(sq)


def point_distances(points: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,) distances [m] from the rows of ``points`` (N, 3) to the point ``p`` (3,)."""
    diff = points - np.asarray(p, dtype=float)[None, :]
    sq = diff[:, 0] * diff[:, 0]
    for k in range(1, diff.shape[1]):
        sq += diff[:, k] * diff[:, k]
    return np.sqrt(sq)


@dataclass(frozen=True)
class Links:
    """The physical links at one control step (``[receiver, sender]``).

    Attributes:
        topology: the links up now as a :class:`Topology` (configured weights where up).
        allowed: (N, N) bool, the configured links.
        in_range: (N, N) bool, the range with its hysteresis allows the link.
        clear: (N, N) bool, the line of sight is clear (all True without line of sight).
        per: (N, N) packet error rate of each link now (0 without path loss).
        pin_per: (N,) the same for the link to the leader's base station.
        distance: (N, N) antenna distances [m].
        hit: (N, N, 3) where the ray of a blocked link hit [m] (NaN where none was cast or hit).
        pin_in_range, pin_clear: (N,) bool, the leader's link by range and by line of sight.
        points: (N, 3) the antennas [m].
    """

    topology: Topology
    allowed: np.ndarray
    in_range: np.ndarray
    clear: np.ndarray
    per: np.ndarray
    pin_per: np.ndarray
    distance: np.ndarray
    hit: np.ndarray
    pin_in_range: np.ndarray
    pin_clear: np.ndarray
    points: np.ndarray | None = None


class Radio:
    """The links of N robots over time (module docstring), one :meth:`update` per step.

    Args:
        config: the :class:`RadioConfig`.
        adjacency: (N, N) the configured weights ``a_ij`` (links allowed where > 0).
        pinning: (N,) the configured ``gamma_i``.
    """

    def __init__(self, config: RadioConfig, adjacency: np.ndarray, pinning: np.ndarray):
        self.config = config
        self.adjacency = np.asarray(adjacency, dtype=float)
        self.pinning = np.asarray(pinning, dtype=float)
        n = self.n = self.adjacency.shape[0]
        self.allowed = self.adjacency > 0
        self.range = config.ranges(n)
        self._in_range: np.ndarray | None = None  # the hysteresis state, per link
        self._pin_in_range: np.ndarray | None = None
        self._rng = np.random.default_rng([config.seed, 0x5AD10])
        self._shadow = np.zeros((n, n))
        self._pin_shadow = np.zeros(n)
        self._last_points: np.ndarray | None = None

    def within(self, distance: np.ndarray, pin_distance: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(N, N) and (N,) bool: which links the range with its hysteresis allows now
        (advances the hysteresis state)."""
        c = self.config
        rng = self.range[None, :]  # the sender's range
        come_up = distance <= rng
        stay_up = distance <= rng + c.hysteresis
        prev = self._in_range
        in_range = come_up if prev is None else np.where(prev, stay_up, come_up)
        in_range = in_range & self.allowed
        self._in_range = in_range
        if c.base is None or pin_distance is None:
            pin = self.pinning > 0
        else:
            up = pin_distance <= c.base_range
            keep = pin_distance <= c.base_range + c.hysteresis
            prevp = self._pin_in_range
            pin = (up if prevp is None else np.where(prevp, keep, up)) & (self.pinning > 0)
            self._pin_in_range = pin
        return in_range, pin

    def _shadowing(self, points: np.ndarray) -> None:
        """Advance the shadowing by the distance each antenna travelled (Gudmundson)."""
        pl = self.config.path_loss
        if pl is None or pl.shadowing == 0:
            return
        n = self.n
        iu = np.triu_indices(n, 1)
        if self._last_points is None:  # stationary start: X ~ N(0, sigma^2)
            w = self._rng.standard_normal(len(iu[0]))
            self._shadow[iu] = pl.shadowing * w
            self._shadow.T[iu] = self._shadow[iu]
            if self.config.base is not None:
                self._pin_shadow = pl.shadowing * self._rng.standard_normal(n)
        else:
            step = self._last_points - points
            moved = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1]
                            + step[:, 2] * step[:, 2])
            travel = moved[:, None] + moved[None, :]
            rho = exp(-travel[iu] / pl.decorrelation)
            w = self._rng.standard_normal(len(iu[0]))
            self._shadow[iu] = rho * self._shadow[iu] + np.sqrt(1.0 - rho * rho) * (
                pl.shadowing * w)
            self._shadow.T[iu] = self._shadow[iu]
            if self.config.base is not None:
                rho_p = exp(-moved / pl.decorrelation)
                w = self._rng.standard_normal(n)
                self._pin_shadow = rho_p * self._pin_shadow + np.sqrt(1.0 - rho_p * rho_p) * (
                    pl.shadowing * w)
        self._last_points = points.copy()

    def update(self, antennas: np.ndarray, blocked: np.ndarray | None = None,
               pin_blocked: np.ndarray | None = None, hit: np.ndarray | None = None) -> Links:
        """The links now.

        Args:
            antennas: (N, 3) antenna positions [m].
            blocked: (N, N) bool, the segment between the antennas of i and j is cut (only
                read with line of sight; symmetric); None: nothing blocks.
            pin_blocked: (N,) bool, the segment from i's antenna to the base is cut.
            hit: (N, N, 3) where each blocked ray hit [m] (kept for the pictures), or None.
        """
        pts = np.asarray(antennas, dtype=float)
        if pts.shape != (self.n, 3):
            raise BadShape(f"antennas must be ({self.n}, 3), got {pts.shape}")
        c = self.config
        dist = pair_distances(pts)
        pin_dist = None if c.base is None else point_distances(pts, np.array(c.base))
        in_range, pin_range = self.within(dist, pin_dist)
        if c.line_of_sight and blocked is not None:
            clear = ~np.asarray(blocked, dtype=bool)
        else:
            clear = np.ones((self.n, self.n), dtype=bool)
        if c.line_of_sight and pin_blocked is not None and c.base is not None:
            pin_clear = ~np.asarray(pin_blocked, dtype=bool)
        else:
            pin_clear = np.ones(self.n, dtype=bool)
        up = in_range & clear
        pin_up = pin_range & pin_clear
        self._shadowing(pts)
        if c.path_loss is None:
            per = np.zeros((self.n, self.n))
            pin_per = np.zeros(self.n)
        else:
            per = c.path_loss.per(dist + np.eye(self.n), self._shadow)
            np.fill_diagonal(per, 0.0)
            pin_per = (np.zeros(self.n) if pin_dist is None
                       else c.path_loss.per(pin_dist, self._pin_shadow))
        topo = Topology(np.where(up, self.adjacency, 0.0), np.where(pin_up, self.pinning, 0.0))
        if hit is None:
            hit = np.full((self.n, self.n, 3), np.nan)
        return Links(topo, self.allowed, in_range, clear, per, pin_per, dist, hit, pin_range,
                     pin_clear, pts)

    def draw_losses(self, per: np.ndarray) -> np.ndarray:
        """(K,) bool: which of K copies with packet error rates ``per`` (K,) are lost (one
        uniform draw each, in order; none drawn where the rate is 0)."""
        per = np.asarray(per, dtype=float)
        lost = np.zeros(per.shape, dtype=bool)
        some = per > 0
        if some.any():
            lost[some] = self._rng.random(int(some.sum())) < per[some]
        return lost
