"""The robot plant's fast twin for a small noise-free team: the per-step arithmetic of
:class:`robots.plant.RobotPlant` in Python floats (:mod:`robots.small_team`: the numpy path's
operations in its order, so its bits) and, with compiled kernels on, in two compiled calls per
step, one to read the sensors and one to command the wheels. Must equal the plain plant bit
for bit (tests/test_robots.py, tests/test_jit.py).

:func:`fast_plant` gives a plant its twin where one applies (up to
:data:`robots.small_team.SMALL_TEAM` robots, no sensor noise, no IMU, wheel servos written
straight into MuJoCo's controls); ``robots/run.py``'s ``build`` does so for every run.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controllers import kernels
from controllers.errors import BadShape, BadValue

from . import small_team
from .drive import _body_to_wheels
from .plant import RobotPlant, _not_finite


class SmallKernels(NamedTuple):
    """The compiled small path (robots.small_team's kernels).

    Attributes:
        measure, apply: the compiled ``measure_kernel`` and ``apply_kernel``.
        reading: ``measure_kernel``'s constant arguments ``(qpos, qvel, idx, offset)``.
        drive: ``apply_kernel``'s ``(at_idx, at_coef, at_cnt, R, max_speed)``.
    """

    measure: object
    apply: object
    reading: tuple
    drive: tuple


def small_team_applies(plant: RobotPlant) -> bool:
    """Whether ``plant`` is a team the small path covers: at most ``SMALL_TEAM`` robots, no
    sensor noise, no IMU, and wheel servos written straight into ``ctrl``."""
    return (plant.n_agents <= small_team.SMALL_TEAM and not plant.config.noise.any
            and plant._wheel_ctrl is not None and plant.imu is None)


def fast_plant(plant: RobotPlant) -> RobotPlant:
    """``plant`` on its twin, in place, where :func:`small_team_applies`; else as it is."""
    if type(plant) is RobotPlant and small_team_applies(plant):
        plant.__class__ = SmallTeamPlant
        plant._start_rows()
        plant._attach()
    return plant


@kernels.without_kernels("_jit")
class SmallTeamPlant(RobotPlant):
    """:class:`RobotPlant` with its reading, drive and saturation in Python floats or
    compiled kernels (module docstring). The commanded velocity, the saturation flags and
    the realised input are kept as rows (``_u_rows``); the properties make arrays."""

    def _start_rows(self) -> None:
        """The small path's constants and state as rows, from the plain plant's."""
        self._offset_rows = self._offset.tolist()
        self._R = _body_to_wheels(self.drive).tolist()
        self._u_rows = self._u.tolist()  # the small path's copy of _u
        self._meas = None  # (a reading of the plain plant's form is made again)

    def _attach(self) -> None:
        """The small path compiled (controllers/kernels/; None when off): the same arithmetic
        on arrays, one call to read the sensors and one to command the wheels."""
        self._jit = None
        measure, apply = (kernels.compiled(f) for f in (small_team.measure_kernel,
                                                         small_team.apply_kernel))
        if measure is None or apply is None or self.A.shape != (2, 2):
            return
        sn = self.sensors
        idx = np.ascontiguousarray(np.hstack([sn._ipq, sn._iv]), dtype=np.int64)
        self._jit = SmallKernels(measure, apply,
                                 (self.data.qpos, self.data.qvel, idx,
                                  np.ascontiguousarray(self._offset)),
                                 (*self._AT.term_arrays(), np.array(self._R, dtype=float),
                                  float(self.drive.max_wheel_speed)))

    def reset(self) -> None:
        super().reset()
        self._u_rows = self._u.tolist()

    def _measurement(self):
        """``(step, p, v, heading, x)`` of this step's reading as lists of rows, with
        ``x = p - c - g``; compiled: ``(step, p, v, heading, x, y, all)`` as views of one
        array."""
        if self._meas is None or self._meas[0] != self._step:
            if self._jit is not None:
                j = self._jit
                out = np.empty((self.n_agents, 12))
                j.measure(*j.reading, np.asarray(self._u_rows), out)
                self._meas = (self._step, out[:, :2], out[:, 2:4], out[:, 4:6], out[:, 6:8],
                              out[:, 8:], out)
            else:
                d, sn = self.data, self.sensors
                pq = d.qpos.take(sn._ipq).tolist()
                p = [row[:2] for row in pq]
                x = [[px - ox, py - oy] for (px, py), (ox, oy) in
                     zip(p, self._offset_rows, strict=True)]
                self._meas = (self._step, p, d.qvel.take(sn._iv).tolist(),
                              small_team.headings(pq), x)
        return self._meas

    def measure(self) -> np.ndarray:
        if self._jit is not None:
            fresh = self._meas is None or self._meas[0] != self._step
            m = self._measurement()
            if fresh:  # y made with this step's reading, from the input held now
                return m[5]
            y = np.empty((self.n_agents, 4))  # (asked again: from the input held now)
            y[:, :2] = m[4]
            np.subtract(m[2], self._u_rows, out=y[:, 2:])
            return y
        m = self._measurement()
        return np.array([[x0, x1, v0 - u0, v1 - u1] for (x0, x1), (v0, v1), (u0, u1) in
                         zip(m[4], m[2], self._u_rows, strict=True)])

    def apply(self, u: np.ndarray) -> None:
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_agents, 2):
            raise BadShape(f"u must have shape ({self.n_agents}, 2), got {u.shape}")
        if self._jit is not None:
            self._apply_compiled(u)
            return
        rows = u.tolist()
        bad = [i for i, (a, b) in enumerate(rows)
               if not (math.isfinite(a) and math.isfinite(b))]
        if bad:
            raise BadValue(f"u is not finite for robots {bad}")
        self._apply_small(rows)

    def _apply_small(self, rows: list) -> None:
        """:meth:`RobotPlant.apply` of the inputs ``rows`` in Python floats
        (robots.small_team); the wheel speeds go straight into ``ctrl``."""
        m = self._measurement()
        ax = self._AT.rows(m[4])  # A x_meas
        v_cmd = [[a + b for a, b in zip(ar, ur, strict=True)] for ar, ur in
                 zip(ax, rows, strict=True)]
        w, peak, sat = small_team.wheel_commands(v_cmd, m[3], self._R,
                                                 self.drive.max_wheel_speed)
        self._wheel_ctrl[...] = w
        self._v_cmd, self._saturated = v_cmd, sat
        self._u_rows = small_team.applied_rows(v_cmd, ax, w, peak, sat)

    def _apply_compiled(self, u: np.ndarray) -> None:
        """:meth:`_apply_small` by the compiled kernel (robots.small_team.apply_kernel): the
        commanded velocity, flags and realised input as arrays (new each call: records keep
        them), the wheel speeds straight into ``ctrl``."""
        m = self._measurement()
        out = np.empty((self.n_agents, 5))
        if self._jit.apply(m[6], np.ascontiguousarray(u), *self._jit.drive, self._wheel_ctrl,
                           out):
            raise _not_finite(u)
        # (the flags stay floats 1.0 / 0.0: `saturated` makes them bools when asked)
        self._v_cmd, self._u_rows, self._saturated = out[:, :2], out[:, 2:4], out[:, 4]

    def applied_input(self) -> np.ndarray:
        return np.array(self._u_rows)  # (a copy)

    def _start_position(self):
        m = self._meas
        if m is not None and m[0] == self._step:
            return m[1]  # this state's noise-free positions, read by the measurement (rows)
        return super()._start_position()

    def _held_input(self):
        return self._u_rows  # (rows: made an array when asked)
