"""Physical disturbances: sinusoidal pushes on the chassis and ground-dependent wheel grip.

Pushes
    ``F_i(t) = a_i sin(w_i t + phi_i) (cos psi_i, sin psi_i, 0)`` [N], a horizontal force at
    the chassis centre of mass of robot i. :func:`force_at` is the pure formula;
    :meth:`Disturbances.write` puts it into ``data.xfrc_applied`` (which persists across
    physics steps), once per control step: the force is held constant over each control
    interval (zero-order hold at the interval's start time).

Slip
    Every control step each wheel geom's sliding friction (``model.geom_friction[:, 0]``) is
    set from the terrain's friction map at the wheel centre's ground position. The wheels'
    contact priority is above the terrain's, so MuJoCo uses exactly this coefficient for
    the wheel-ground contact, and slip then comes from the contact solver itself, not from
    a formula.
"""

from __future__ import annotations

import math

import numpy as np

from controllers import kernels
from controllers.errors import BadValue
from controllers.portable import sin_cos
from models.plant_config import PushConfig
from models.terrain import SMALL_QUERY


def force_at(t: float, amplitude, frequency, phase, direction) -> np.ndarray:
    """Push forces at time t.

    Args:
        t: time [s].
        amplitude, frequency, phase, direction: (N,) arrays, see :class:`PushConfig`
            ([N], [rad/s], [rad], [rad]).
    Returns:
        (N, 3) world-frame forces [N] (z = 0).
    """
    mag = amplitude * sin_cos(frequency * t + phase)[0]
    s, c = sin_cos(direction)
    return np.stack([mag * c, mag * s, np.zeros_like(mag)], 1)


#: steps whose push magnitudes :meth:`Disturbances.write` computes at once
PUSH_BLOCK = 250


class Disturbances:
    """Writes pushes and wheel frictions into MuJoCo, vectorised over robots.

    Args:
        model: the MjModel (its ``geom_friction`` is modified).
        chassis_body: (N,) chassis body ids.
        wheel_geom: (N, 2) wheel geom ids [left, right].
        wheel_body: (N, 2) wheel body ids [left, right].
        terrain: object with ``friction_at(xy (K, 2)) -> (K,)``.
        push: the pushes.
    """

    def __init__(self, model, chassis_body, wheel_geom, wheel_body, terrain, push: PushConfig):
        self.model = model
        self.chassis_body = np.asarray(chassis_body, dtype=int)
        self.wheel_geom = np.asarray(wheel_geom, dtype=int).reshape(-1)
        self.wheel_body = np.asarray(wheel_body, dtype=int).reshape(-1)
        self.n = len(self.chassis_body)
        self.terrain = terrain
        self.amplitude, self.frequency, self.phase, self.direction = push.arrays(self.n)
        self._push_on = bool(np.any(self.amplitude > 0))
        # the per-step path: the push directions' unit vectors once (direction is fixed,
        # so it is made read-only) and a reusable (N, 3) force buffer with z = 0
        self.direction = self.direction.copy()  # never the caller's array
        self.direction.setflags(write=False)
        s, c = sin_cos(self.direction)
        self._dir_xy = np.stack([c, s], 1)
        self._force = np.zeros((self.n, 3))
        # flat indices into the (C-contiguous) MuJoCo arrays written and read every step:
        # xfrc_applied (nbody, 6) [chassis, :3], geom_friction (ngeom, 3) [wheel, 0] and
        # xpos (nbody, 3) [wheel, :2]
        self._xfrc_flat = (6 * self.chassis_body[:, None] + np.arange(3)).ravel()
        self._friction_flat = 3 * self.wheel_geom
        self._xy_flat = (3 * self.wheel_body[:, None] + np.arange(2)).ravel()
        # a few wheels: the terrain's friction_at in Python floats, from a flat list
        self._flat = (getattr(terrain, "friction_at_flat", None)
                      if len(self.wheel_body) <= SMALL_QUERY else None)
        self._forces_ahead: dict[float, np.ndarray] = {}  # (N, 3) push forces of steps ahead
        # the per-step writes compiled (controllers/kernels/), for a map of patches: one call
        # for the pushes and the frictions (None: the numpy and Python-float paths above)
        self._jit = None
        tests = getattr(terrain, "_patch_tests", None)
        kern = kernels.compiled(write_kernel) if tests is not None else None
        if kern is not None:
            patches = np.array([[c[0], c[1], 1.0 if r2 is not None else 0.0,
                                 0.0 if r2 is None else r2, 0.0 if h is None else h[0],
                                 0.0 if h is None else h[1], f] for c, r2, h, f in tests],
                               dtype=float).reshape(len(tests), 7)
            wheels = np.stack([self.wheel_body, self.wheel_geom]).astype(np.int64)
            self._jit = _WriteKernel(kern, (wheels, self.chassis_body.astype(np.int64),
                                            patches, float(terrain.config.base_friction)))

    def set_push(self, amplitude: float | None = None, frequency: float | None = None,
                 t: float = 0.0) -> None:
        """Change the pushes of all robots alike while the plant runs.

        ``amplitude`` [N] and ``frequency`` [rad/s] overwrite the per-robot arrays in place;
        a frequency change at time ``t`` [s] shifts the phases so that the force is
        continuous (``w t + phi`` unchanged). From then on the pushes are written every step,
        so an amplitude of 0 really removes the force (``xfrc_applied`` persists in MuJoCo).

        Raises:
            ValueError: a negative or non-finite value.
        """
        for name, v in (("amplitude", amplitude), ("frequency", frequency)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise BadValue(f"push {name} must be a finite number >= 0, got {v!r}")
        if frequency is not None:
            w_new = float(frequency)
            self.phase[:] = self.phase + (self.frequency - w_new) * t
            self.frequency[:] = w_new
        if amplitude is not None:
            self.amplitude[:] = float(amplitude)
        self._push_on = True
        self._forces_ahead.clear()

    def force_at(self, t: float) -> np.ndarray:
        """(N, 3) push forces at time t [N]."""
        return force_at(t, self.amplitude, self.frequency, self.phase, self.direction)

    def write(self, data, t: float, schedule: tuple[int, int, float] | None = None) -> None:
        """Set the pushes for time t and the wheel frictions under the wheels' current spots.

        The wheel spot is the wheel centre's x, y from ``data.xpos`` (one physics step old
        after ``mj_step``: < 2 mm at 1 m/s, irrelevant for a friction map).

        ``schedule = (step, k, dt)``, when the caller steps on a grid (``t = step * dt``, then
        ``(step + k) * dt``, ...), lets the push forces of the next :data:`PUSH_BLOCK`
        steps be computed at once: the same bits as one at a time.
        """
        if self._push_on:
            # = force_at(t), fewer numpy calls, same bits (tests/test_robots.py)
            f = self._forces_ahead.get(t)  # the (N, 3) forces of t, if made with a block
            if f is None:
                if schedule is None:
                    mag = self.amplitude * sin_cos(self.frequency * t + self.phase)[0]
                    f = self._force
                    np.multiply(mag[:, None], self._dir_xy, out=f[:, :2])
                else:  # the forces of the next PUSH_BLOCK steps at once: the same products
                    step, k, dt = schedule
                    times = (step + k * np.arange(PUSH_BLOCK)) * dt  # as t = step * dt
                    mags = self.amplitude * sin_cos(self.frequency * times[:, None]
                                                    + self.phase)[0]
                    forces = np.zeros((PUSH_BLOCK, self.n, 3))
                    np.multiply(mags[:, :, None], self._dir_xy, out=forces[:, :, :2])
                    self._forces_ahead = dict(zip(times.tolist(), forces, strict=True))
                    f = self._forces_ahead[t]
            if self._jit is not None:
                self._write_compiled(data, f, True)
                return
            # = data.xfrc_applied[chassis_body, :3] = f, by flat index (a cheaper scatter)
            np.put(data.xfrc_applied, self._xfrc_flat, f)
        elif self._jit is not None:
            self._write_compiled(data, self._force, False)
            return
        self.write_friction(data)

    def _write_compiled(self, data, f: np.ndarray, push: bool) -> None:
        """The pushes ``f`` (N, 3) (when ``push``) and the frictions by :func:`write_kernel`
        (MuJoCo's arrays of ``data`` fetched once per data: a fetch makes a new array)."""
        j = self._jit
        if j.data is not data:
            j.data, j.arrays = data, (data.xpos, self.model.geom_friction, data.xfrc_applied)
        j.kernel(*j.arrays, *j.consts, f, push)

    def write_friction(self, data) -> None:
        """Set each wheel's friction from the map at its centre's x, y (``data.xpos``)."""
        # = geom_friction[wheel_geom, 0] = friction_at(xpos[wheel_body, :2]), by flat index
        xy = data.xpos.take(self._xy_flat)
        if self._flat is not None:  # a few wheels: in Python floats
            mu = self._flat(xy.tolist())
        else:
            mu = self.terrain.friction_at(xy.reshape(-1, 2))
        np.put(self.model.geom_friction, self._friction_flat, mu)

    def wheel_friction(self) -> np.ndarray:
        """(N, 2) current wheel friction coefficients [left, right]."""
        return self.model.geom_friction[self.wheel_geom, 0].reshape(self.n, 2)


def push_peaks(push: PushConfig, n: int, t_end: float) -> list[np.ndarray]:
    """Per robot, the times in [0, t_end] [s] where its push is largest in magnitude.

    ``|a sin(w t + phi)|`` peaks at ``w t + phi = (k + 1/2) pi``; a robot without a push
    (``a = 0``) or with a constant one (``w = 0``) has none. Returns N sorted (K_i,) arrays.
    """
    a, w, phi, _ = push.arrays(n)
    out = []
    for ai, wi, pi in zip(a, w, phi, strict=True):
        if ai <= 0 or wi <= 0:
            out.append(np.zeros(0))
            continue
        k = np.arange(math.ceil(pi / np.pi - 0.5), math.floor((wi * t_end + pi) / np.pi - 0.5) + 1)
        out.append(((k + 0.5) * np.pi - pi) / wi)
    return out


def patch_under(wheel_friction: np.ndarray, frictions, base_friction: float) -> np.ndarray:
    """Which patch each robot is on, from its wheels' friction (what the log keeps).

    Args:
        wheel_friction: (..., N, 2) friction at each wheel [left, right].
        frictions: (P,) the patches' friction coefficients, in the terrain's order (where
            patches overlap the last wins, so a coefficient is matched to the last patch
            that has it).
        base_friction: the ground's coefficient.
    Returns:
        (..., N) int: the index of the patch under the robot's most slippery wheel that is
        on a patch, -1 where both wheels are on the plain ground.
    """
    wf = np.asarray(wheel_friction, dtype=float)
    off = np.abs(wf - base_friction) <= 1e-9
    f = np.where(off, np.inf, wf).min(axis=-1)  # (..., N)
    out = np.full(f.shape, -1)
    for k, fk in enumerate(frictions):
        out[np.abs(f - fk) <= 1e-9] = k
    return out


class _WriteKernel:
    """The compiled :func:`write_kernel` of a :class:`Disturbances`, with its constant
    arguments ``consts`` ``(wheels, chassis, patches, base)`` and MuJoCo's arrays of the
    ``data`` it last wrote (``arrays``: ``xpos``, ``geom_friction``, ``xfrc_applied``)."""

    def __init__(self, kernel, consts: tuple):
        self.kernel, self.consts = kernel, consts
        self.data = self.arrays = None


def write_kernel(xpos, geom_friction, xfrc, wheels, chassis, patches, base, f, push):
    """:meth:`Disturbances.write` compiled (controllers/kernels/): ``xfrc[chassis[i], :3] =
    f[i]`` when ``push``, and each wheel's ``geom_friction[wheels[1, w], 0]`` the map at
    ``xpos[wheels[0, w], :2]``: ``base``, overwritten by every patch that contains the
    point, in order (a circle: ``dx dx + dy dy <= r2``; a rectangle: ``|dx| <= hx`` and
    ``|dy| <= hy``), the comparisons of ``Terrain._friction_small``.

    Args:
        wheels: (2, K) int, each wheel's body and geom.
        patches: (P, 7) per patch ``cx, cy, circle (1 or 0), r2, hx, hy, friction``.
    """
    if push:
        for i in range(chassis.shape[0]):
            for k in range(3):
                xfrc[chassis[i], k] = f[i, k]
    for w in range(wheels.shape[1]):
        x, y = xpos[wheels[0, w], 0], xpos[wheels[0, w], 1]
        mu = base
        for q in range(patches.shape[0]):
            dx, dy = x - patches[q, 0], y - patches[q, 1]
            if patches[q, 2] == 1.0:
                if dx * dx + dy * dy <= patches[q, 3]:
                    mu = patches[q, 6]
            elif abs(dx) <= patches[q, 4] and abs(dy) <= patches[q, 5]:
                mu = patches[q, 6]
        geom_friction[wheels[1, w], 0] = mu


def on_patch(sc, wheel_friction: np.ndarray) -> np.ndarray:
    """(..., N) True where a robot of scenario ``sc`` has a wheel on a patch, read from the
    logged ``wheel_friction`` (..., N, 2): the same reading as the shading of triggers.png
    (:func:`patch_under`)."""
    terrain = sc.plant_config.scene.terrain
    return patch_under(wheel_friction, [p.friction for p in terrain.patches],
                       terrain.base_friction) >= 0
