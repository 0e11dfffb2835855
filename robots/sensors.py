"""What each robot measures: its controlled point's position and planar velocity, heading.

The controlled point p of robot i is the origin of its chassis body (robot.xml puts it l
ahead of the wheel axle, at the deck centre), which is where the chassis free joint sits.
So everything is read straight from the free joint, vectorised over robots and without an
extra ``mj_forward``:

- position p = ``qpos[adr : adr + 2]`` (world x, y of the body origin),
- velocity p' = ``qvel[dadr : dadr + 2]`` (MuJoCo's free-joint linear velocity is the
  world-frame velocity of the body origin; tests check it against ``mj_objectVelocity``),
- heading theta = yaw of the chassis x axis, from the free-joint quaternion; the control step
  uses it as the unit vector ``(cos theta, sin theta)``, which the quaternion gives with
  ``+ - * / sqrt`` alone (no libm: the same bits on every machine).

These are exact at the current ``data`` state, unlike ``xpos``/``cvel``/sensordata, which
``mj_step`` leaves one physics step behind.

Noise (optional) is zero-mean Gaussian with the given standard deviations, from a seeded
generator, so runs are reproducible.
"""

from __future__ import annotations

import numpy as np

from controllers.portable import atan2, sin_cos
from models.plant_config import SensorNoise


def quat_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw of the body x axis projected on the ground. q: (N, 4) (w, x, y, z) -> (N,) [rad]."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def _yaw_args(pq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(2 (x y + w z), 1 - 2 (y y + z z))``, the arguments of :func:`quat_yaw`'s atan2, from
    rows ``(px, py, x, w, y, z, y, z)`` (the same operations, in place)."""
    x, w, y, z = pq[:, 2], pq[:, 3], pq[:, 4], pq[:, 5]
    s = x * y
    s += w * z
    s *= 2.0
    c = y * y
    c += z * z
    c *= 2.0
    np.subtract(1.0, c, out=c)
    return s, c


def _yaw(pq: np.ndarray) -> np.ndarray:
    """:func:`quat_yaw` from rows ``(px, py, x, w, y, z, y, z)``, bit for bit."""
    return atan2(*_yaw_args(pq))


def _heading(pq: np.ndarray) -> np.ndarray:
    """(N, 2) ``(cos theta, sin theta)`` of the yaw, from rows ``(px, py, x, w, y, z, y, z)``:
    :func:`_yaw_args` ``(s, c)`` over ``sqrt(c c + s s)`` (a chassis pointing straight up gets
    (1, 0)), in a few numpy calls on (N, 2) arrays."""
    pr = pq[:, 2:6] * pq[:, 4:8]  # (xy, wz, yy, zz)
    sc = np.add(pr[:, 0::2], pr[:, 1::2])  # (xy + wz, yy + zz)
    sc *= 2.0
    np.subtract(1.0, sc[:, 1], out=sc[:, 1])  # (s, c)
    sq = sc * sc
    r = np.add(sq[:, 1], sq[:, 0])
    np.sqrt(r, out=r)
    if 0.0 in r.tolist():  # a chassis pointing straight up: heading (1, 0)
        zero = r == 0.0
        sc[zero] = (0.0, 1.0)
        r[zero] = 1.0
    return sc[:, ::-1] / r[:, None]


class Sensors:
    """Reads the robots' own sensors from a MuJoCo ``data``.

    Args:
        qpos_adr: (N,) qpos address of each chassis free joint.
        qvel_adr: (N,) qvel address of each chassis free joint.
        noise: measurement noise (None: exact).
        seed: seed of the noise generator.
    """

    def __init__(self, qpos_adr, qvel_adr, noise: SensorNoise | None = None, seed: int = 0):
        qa = np.asarray(qpos_adr, dtype=int)
        va = np.asarray(qvel_adr, dtype=int)
        self.n = len(qa)
        self._ip = qa[:, None] + np.arange(2)  # (N, 2) x, y
        self._iq = qa[:, None] + np.arange(3, 7)  # (N, 4) quaternion
        self._iv = va[:, None] + np.arange(2)  # (N, 2) linear vx, vy
        # position and quaternion (w, x, y, z) in one read, as (px, py, x, w, y, z, y, z):
        # the yaw's two arguments are then sums of the products (x, w, y, z) * (y, z, y, z)
        self._ipq = qa[:, None] + np.array([0, 1, 4, 3, 5, 6, 5, 6])
        self.noise = SensorNoise() if noise is None else noise
        self._rng = np.random.default_rng([int(seed), 0x5E45])

    def true_position(self, data) -> np.ndarray:
        """(N, 2) exact positions of the controlled points [m]."""
        return data.qpos.take(self._ip)  # (take: a cheaper gather than fancy indexing)

    def true_velocity(self, data) -> np.ndarray:
        """(N, 2) exact planar velocities of the controlled points [m/s]."""
        return data.qvel.take(self._iv)

    def true_heading(self, data) -> np.ndarray:
        """(N,) exact headings [rad]: :func:`quat_yaw` of the free joints' quaternions, in
        fewer numpy calls (the same arithmetic, bit for bit; tests/test_robots.py)."""
        return _yaw(data.qpos.take(self._ipq))

    def measure(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy measurement of every robot.

        Returns:
            (p (N, 2) [m], v (N, 2) [m/s], heading (N, 2): ``(cos theta, sin theta)``).
        """
        pq = data.qpos.take(self._ipq)
        p, v, h = pq[:, :2], self.true_velocity(data), _heading(pq)
        if self.noise.any:
            nz = self.noise
            g = self._rng.standard_normal((self.n, 5))
            p = p + nz.pos_std * g[:, :2]
            v = v + nz.vel_std * g[:, 2:4]
            if nz.heading_std:  # theta + n: the heading turned by n
                sn, cn = sin_cos(nz.heading_std * g[:, 4])
                h = np.stack([h[:, 0] * cn - h[:, 1] * sn, h[:, 1] * cn + h[:, 0] * sn], 1)
        return p, v, h
