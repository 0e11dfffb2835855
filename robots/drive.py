"""Differential-drive kinematics: feedback linearisation of a point ahead of the axle.

Pure numpy, vectorised over robots; nothing here imports mujoco.

Robot i has heading theta_i, wheel radius r, half track b (axle centre to each wheel) and
controls the point p_i a distance l ahead of the axle centre. With forward speed s and yaw
rate omega, rigid-body kinematics without slip give

    p' = s h + l omega h_perp,   h = (cos theta, sin theta),  h_perp = (-sin theta, cos theta)

which is invertible for l > 0:  s = v . h,  omega = (v . h_perp) / l.  So a commanded planar
velocity v of p is realised exactly (p' = v): the robot looks like a single integrator,
which is what makes the paper's model ``x' = A x + u`` (B = I) fit a wheeled robot.

Wheels (left at +b, right at -b; positive speed rolls forward):
    w_left = (s - b omega) / r,   w_right = (s + b omega) / r      [rad/s]

Saturation: if either wheel would exceed ``max_wheel_speed``, both wheels of that robot are
scaled by the same factor, which scales (s, omega) and hence p' by it: the direction of
motion of p is kept, only its speed drops.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from controllers.errors import BadValue


@dataclass(frozen=True)
class DriveParams:
    """Geometry and limits of the drive.

    Attributes:
        l: distance from the wheel axle forward to the controlled point p [m], > 0.
        wheel_radius: r [m], > 0.
        half_track: b, axle centre to each wheel [m], > 0.
        max_wheel_speed: wheel speed limit [rad/s], > 0.
    """

    l: float
    wheel_radius: float
    half_track: float
    max_wheel_speed: float

    def __post_init__(self):
        for name in ("l", "wheel_radius", "half_track", "max_wheel_speed"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise BadValue(f"DriveParams.{name} must be > 0, got {v!r}")


def heading_vectors(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit heading h and its left normal h_perp. theta: (N,) [rad] -> two (N, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c, s], -1), np.stack([-s, c], -1)


def point_velocity_to_unicycle(
    v: np.ndarray, theta: np.ndarray, l: float
) -> tuple[np.ndarray, np.ndarray]:
    """Invert p' = s h + l omega h_perp.

    Args:
        v: (N, 2) desired velocity of p [m/s].
        theta: (N,) headings [rad].
        l: axle-to-p distance [m].
    Returns:
        (s (N,) forward speed [m/s], omega (N,) yaw rate [rad/s]).
    """
    h, hp = heading_vectors(theta)
    return np.einsum("ni,ni->n", v, h), np.einsum("ni,ni->n", v, hp) / l


def unicycle_to_wheels(s: np.ndarray, omega: np.ndarray, p: DriveParams) -> np.ndarray:
    """(s (N,) [m/s], omega (N,) [rad/s]) -> wheel speeds (N, 2) [left, right] [rad/s]."""
    bw = p.half_track * omega
    return np.stack([s - bw, s + bw], -1) / p.wheel_radius


def wheels_to_unicycle(w: np.ndarray, p: DriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speeds (N, 2) [rad/s] -> (s (N,) [m/s], omega (N,) [rad/s])."""
    vl, vr = w[:, 0] * p.wheel_radius, w[:, 1] * p.wheel_radius
    return 0.5 * (vl + vr), (vr - vl) / (2 * p.half_track)


def wheels_to_point_velocity(w: np.ndarray, theta: np.ndarray, p: DriveParams) -> np.ndarray:
    """Velocity of p (N, 2) [m/s] produced by wheel speeds w (N, 2) without slip."""
    s, om = wheels_to_unicycle(w, p)
    h, hp = heading_vectors(theta)
    return s[:, None] * h + (p.l * om)[:, None] * hp


def wheel_speeds(v: np.ndarray, theta: np.ndarray, p: DriveParams) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speed commands realising p' = v, saturated per robot keeping the direction.

    Args:
        v: (N, 2) commanded velocity of the controlled points [m/s].
        theta: (N,) headings [rad].
        p: drive parameters.
    Returns:
        (w (N, 2) wheel speeds [left, right] [rad/s] with |w| <= max_wheel_speed,
         saturated (N,) bool: True where robot i's command was scaled down).
    """
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    s, om = point_velocity_to_unicycle(v, np.asarray(theta, dtype=float), p.l)
    w = unicycle_to_wheels(s, om, p)
    peak = np.abs(w).max(axis=1)
    saturated = peak > p.max_wheel_speed
    scale = np.where(saturated, p.max_wheel_speed / np.maximum(peak, 1e-300), 1.0)
    return w * scale[:, None], saturated


@functools.lru_cache(maxsize=16)
def _body_to_wheels(p: DriveParams) -> np.ndarray:
    """(2, 2): ``[s, l omega] @ it = [w_left, w_right]`` (s forward speed, l omega the
    controlled point's lateral speed in the body frame)."""
    r, b, l = p.wheel_radius, p.half_track, p.l
    out = np.array([[1.0 / r, 1.0 / r], [-b / (l * r), b / (l * r)]])
    out.setflags(write=False)
    return out


def wheel_speeds_fast(v, heading, p: DriveParams, out: np.ndarray | None = None):
    """:func:`wheel_speeds` in a handful of numpy calls, also returning the unsaturated peak.

    The body-frame velocity ``(s, l omega) = (v . h, v . h_perp)`` from the heading's unit
    vector ``h = (cos theta, sin theta)``, and the wheel speeds ``s R[0] + l omega R[1]``
    (R = :func:`_body_to_wheels`): elementwise products and sums only, so the same bits on
    every machine (a complex product or a matrix product would not be: numpy's complex
    loops and BLAS use FMA on some CPUs); the same quantities as :func:`wheel_speeds` up to
    rounding (tests/test_robots.py).

    Args:
        v: (N, 2) commanded velocity [m/s]; heading: (N, 2) ``(cos theta, sin theta)``.
        out: optional (N, 2) array for the wheel speeds (e.g. a view of MuJoCo's ``ctrl``).
    Returns:
        (w (N, 2) saturated wheel speeds [rad/s], peak (N,) largest unsaturated wheel speed
        magnitude [rad/s], saturated (N,) bool).
    """
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    h = np.asarray(heading, dtype=float).reshape(-1, 2)
    vh = v[:, :, None] * h[:, None, :]  # (N, 2, 2): [[vx c, vx s], [vy c, vy s]]
    body = np.empty((len(v), 2))  # (s, l omega)
    np.add(vh[:, 0, 0], vh[:, 1, 1], out=body[:, 0])  # v . h
    np.subtract(vh[:, 1, 0], vh[:, 0, 1], out=body[:, 1])  # v . h_perp = l omega
    terms = body[:, :, None] * _body_to_wheels(p)  # (N, 2, 2): s R[0] and l omega R[1]
    w = np.add(terms[:, 0], terms[:, 1], out=out)
    aw = np.abs(w)
    peak = np.maximum(aw[:, 0], aw[:, 1])
    saturated = peak > p.max_wheel_speed
    if True in saturated.tolist():  # (a list: cheaper than an array reduction for a team)
        w *= np.where(saturated, p.max_wheel_speed / np.maximum(peak, 1e-300), 1.0)[:, None]
    return w, peak, saturated
