"""The plant's per-step arithmetic for a small team, in Python floats.

For a few robots every numpy call on an (N, 2) array costs more than the arithmetic it does
(about a microsecond of call overhead against a few nanoseconds per element; after a physics
step, with cold caches, several). :class:`robots.plant.RobotPlant` therefore reads, commands
and saturates a team of up to :data:`SMALL_TEAM` noise-free robots with the functions here:
the same IEEE operations on the same values in the same order as its numpy path
(:func:`robots.sensors._heading`, :func:`robots.drive.wheel_speeds_fast` and ``apply``'s
saturation; ``A x`` by :meth:`controllers.portable.SmallMatrix.rows`), so the same bits
(tests/test_robots.py checks them against each other and against the formulas written
out). Rows are lists: ``[[x, y], ...]`` per robot.
"""

from __future__ import annotations

import math

import numpy as np

#: The largest team whose per-step plant arithmetic runs in Python floats.
SMALL_TEAM = 16


def headings(pq: list) -> list:
    """Per robot ``[cos theta, sin theta]`` of the chassis yaw from rows
    ``(px, py, x, w, y, z, y, z)`` (position and quaternion, as the sensors read them):
    ``s = 2 (x y + w z)``, ``c = 1 - 2 (y y + z z)``, over ``r = sqrt(c c + s s)``; a chassis
    pointing straight up (``r = 0``) gets ``[1, 0]``. :func:`robots.sensors._heading`."""
    out = []
    for _, _, x, w, y, z, _, _ in pq:
        s = (x * y + w * z) * 2.0
        c = 1.0 - (y * y + z * z) * 2.0
        r = math.sqrt(c * c + s * s)
        if r == 0.0:
            out.append([1.0, 0.0])
        else:
            out.append([c / r, s / r])
    return out


def _np_maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)``: the larger, NaN if either is NaN."""
    if a != a or b != b:
        return a if a != a else b
    return b if b > a else a


def wheel_commands(v: list, heading: list, R: list, max_speed: float):
    """:func:`robots.drive.wheel_speeds_fast` per robot: the body-frame velocity
    ``(v . h, v . h_perp)``, the wheel speeds ``s R[0] + l omega R[1]`` (``R`` the 2 x 2 list
    of :func:`robots.drive._body_to_wheels`), the peak ``max(|w_left|, |w_right|)``, and the
    speeds scaled by ``max_speed / peak`` where the peak exceeds ``max_speed``.

    Returns:
        (w rows [rad/s], peak list [rad/s], saturated list of bool).
    """
    (r00, r01), (r10, r11) = R
    w_rows, peaks, sat = [], [], []
    for (vx, vy), (c, s) in zip(v, heading, strict=True):
        fwd = vx * c + vy * s
        side = vy * c - vx * s
        wl = fwd * r00 + side * r10
        wr = fwd * r01 + side * r11
        peak = _np_maximum(abs(wl), abs(wr))
        over = peak > max_speed
        if over:
            f = max_speed / _np_maximum(peak, 1e-300)
            wl, wr = wl * f, wr * f
        w_rows.append([wl, wr])
        peaks.append(peak)
        sat.append(over)
    return w_rows, peaks, sat


def applied_rows(v_cmd: list, ax: list, w: list, peak: list, sat: list) -> list:
    """The input the wheels realise, per robot: ``scale v_cmd - A x`` with
    ``scale = max(|w_left|, |w_right|) / max(peak, 1e-300)`` (the saturated speeds ``w``) where
    a robot saturated, else ``v_cmd - A x`` (``RobotPlant.apply``)."""
    if True not in sat:
        return [[a - b for a, b in zip(vr, ar, strict=True)] for vr, ar in zip(v_cmd, ax,
                                                                                 strict=True)]
    out = []
    for vr, ar, (wl, wr), pk, over in zip(v_cmd, ax, w, peak, sat, strict=True):
        scale = _np_maximum(abs(wl), abs(wr)) / _np_maximum(pk, 1e-300) if over else 1.0
        out.append([scale * a - b for a, b in zip(vr, ar, strict=True)])
    return out


# -- the same arithmetic as compiled kernels (controllers/kernels/) -----------------------------
# Arrays instead of lists, one call per step instead of a Python loop per robot: the same
# IEEE operations in the same order as the functions above (tests/test_robots.py).


def measure_kernel(qpos, qvel, idx, offset, u, out):
    """What ``RobotPlant.measure`` reads on the small path, into ``out`` (N, 12): columns
    0-1 the positions ``p = qpos[idx[:, :2]]``, 2-3 the velocities ``v = qvel[idx[:, 8:]]``,
    4-5 the heading of :func:`headings` from ``qpos[idx[:, 2:6]]`` (x, w, y, z of the
    quaternion), 6-7 ``x = p - offset`` and 8-11 ``y = [x, v - u]``.

    Args:
        idx: (N, 10) int, the sensors' ``qpos`` indices (``Sensors._ipq``) then their
            ``qvel`` indices (``Sensors._iv``)."""
    for i in range(idx.shape[0]):
        px, py = qpos[idx[i, 0]], qpos[idx[i, 1]]
        qx, qw, qy, qz = qpos[idx[i, 2]], qpos[idx[i, 3]], qpos[idx[i, 4]], qpos[idx[i, 5]]
        s = (qx * qy + qw * qz) * 2.0
        c = 1.0 - (qy * qy + qz * qz) * 2.0
        r = math.sqrt(c * c + s * s)
        if r == 0.0:
            out[i, 4], out[i, 5] = 1.0, 0.0
        else:
            out[i, 4], out[i, 5] = c / r, s / r
        v0, v1 = qvel[idx[i, 8]], qvel[idx[i, 9]]
        x0, x1 = px - offset[i, 0], py - offset[i, 1]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = px, py, v0, v1
        out[i, 6], out[i, 7] = x0, x1
        out[i, 8], out[i, 9], out[i, 10], out[i, 11] = x0, x1, v0 - u[i, 0], v1 - u[i, 1]


def apply_kernel(meas, u, at_idx, at_coef, at_cnt, R, max_speed, w, out):
    """``RobotPlant.apply`` on the small path: ``A x`` (the nonzero terms of ``A^T`` per
    output column from the first, ``SmallMatrix.rows``; ``at_idx``, ``at_coef`` (2, T) and
    ``at_cnt`` (2,); A is 2 x 2), ``v_cmd = A x + u``, the wheel speeds and their
    saturation of :func:`wheel_commands` into ``w`` (N, 2) (MuJoCo's ``ctrl``), and into
    ``out`` (N, 5): columns 0-1 ``v_cmd``, 2-3 the realised input of :func:`applied_rows`,
    4 the saturation flag (1.0 or 0.0). ``meas`` is :func:`measure_kernel`'s ``out`` (the
    heading in columns 4-5, ``x`` in 6-7).

    Returns the number of robots whose ``u`` is not finite; then nothing is written (the
    caller refuses the input)."""
    n = meas.shape[0]
    bad = 0
    for i in range(n):
        if not (math.isfinite(u[i, 0]) and math.isfinite(u[i, 1])):
            bad += 1
    if bad:
        return bad
    r00, r01, r10, r11 = R[0, 0], R[0, 1], R[1, 0], R[1, 1]
    ax = np.empty(2)
    for i in range(n):
        for j in range(2):
            cnt = at_cnt[j]
            if cnt == 0:
                ax[j] = 0.0
            else:
                acc = meas[i, 6 + at_idx[j, 0]] * at_coef[j, 0]
                for q in range(1, cnt):
                    acc = acc + meas[i, 6 + at_idx[j, q]] * at_coef[j, q]
                ax[j] = acc
        vx, vy = ax[0] + u[i, 0], ax[1] + u[i, 1]
        out[i, 0], out[i, 1] = vx, vy
        c, s = meas[i, 4], meas[i, 5]
        fwd = vx * c + vy * s
        side = vy * c - vx * s
        wl = fwd * r00 + side * r10
        wr = fwd * r01 + side * r11
        # _np_maximum written out (a kernel calls no Python function)
        a, b = abs(wl), abs(wr)
        peak = (a if a != a else b) if (a != a or b != b) else (b if b > a else a)
        over = peak > max_speed
        if over:
            tiny = peak if peak != peak or peak >= 1e-300 else 1e-300  # max(peak, 1e-300)
            f = max_speed / tiny
            wl, wr = wl * f, wr * f
            a, b = abs(wl), abs(wr)
            top = (a if a != a else b) if (a != a or b != b) else (b if b > a else a)
            scale = top / tiny
            out[i, 2], out[i, 3] = scale * vx - ax[0], scale * vy - ax[1]
        else:
            out[i, 2], out[i, 3] = vx - ax[0], vy - ax[1]
        w[i, 0], w[i, 1] = wl, wr
        out[i, 4] = 1.0 if over else 0.0
    return 0
