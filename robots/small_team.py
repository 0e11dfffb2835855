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
