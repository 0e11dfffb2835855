"""Observer gains by pole placement, in closed form (the paper gives no recipe for ``G_i1,
G_i2, P_i``).

The gains ``[G_i1; G_i2]`` place the poles of the nominal error dynamics
``[[A, E1], [0, D0]] - [G1; G2] [C, E2]`` at the requested poles, with ``D0`` the nominal
exosystem (:func:`nominal_exosystem`: one harmonic oscillator per planar axis).
``Dhat_i(0) = D0``, and the adaptive law ``Dhat' = P ytilde dhat^T`` with
``P = adaptation * E2^T`` refines it online.

The gains are written in closed form (:func:`robot_observer_gains`), so they are the same bits
on every machine: ``scipy.signal.place_poles`` is not (its iteration, on LAPACK, ends on
another of the many solutions when OpenBLAS picks another kernel: ``G1[0, 1]`` = -0.4993 on
this machine's Haswell kernel, +0.5 under ``OPENBLAS_CORETYPE=Prescott``). The form is the
robots' (:mod:`models.paper_form`): ``x`` and ``v - u = A x + d`` are measured, so
``z = (y1, y2 - A y1) = (x, d)`` reads the state and the disturbance's first components
directly, and per world axis k the error dynamics split into::

    x_k error:          pole px_k                          (G1 = [-diag(px), I])
    (d_k, q_k) error:   [[-l2, w], [-(w + l3), 0]]         (gains l2, l3 on z2_k)
                        poles pa_k, pb_k:  l2 = -(pa + pb),  l3 = pa pb / w - w

(``s^2 + l2 s + w (w + l3)`` is the pair's characteristic polynomial). That is the structure of
place_poles' robust solution for the default poles, there in the diagonal axes (x + y, x - y).
The poles sorted from the slowest, ``s0 >= s1 >= ... >= s5``, are dealt as place_poles dealt the
default ones: axis x gets ``px = s2`` and the pair ``(s0, s4)``, axis y ``px = s3`` and
``(s1, s5)``. Repeated poles are placed too (a repeated pair is a Jordan block).

A nominal frequency ``w = 0`` (a constant-bias exosystem) cannot be placed by any gain: the
disturbance states ``q`` then enter nothing that is measured, so their error poles stay at 0.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains

#: where |1 + z + z^2/2 + z^3/6 + z^4/24| = 1 for real z < 0 (RK4 is stable on [-2.785, 0])
RK4_REAL_STABILITY = 2.785293563405282
#: the relative mismatch of the characteristic polynomials, computed from the rounded gains,
#: above which a pole set is refused as not placed
PLACEMENT_RTOL = 1e-9


def nominal_exosystem(w: float) -> np.ndarray:
    """(4, 4) D0 for d = (dx, dy, qx, qy): one harmonic oscillator per axis at ``w`` [rad/s]."""
    D = np.zeros((4, 4))
    D[0, 2] = D[1, 3] = w
    D[2, 0] = D[3, 1] = -w
    return D


def design_observer(system: LinearSystem, D0: np.ndarray, poles, n: int, adaptation: float,
                    where: str = "[observer] poles",
                    frequency_where: str = "[observer] nominal_frequency") -> ObserverGains:
    """Pole-placement observer gains, the same for each of the ``n`` agents.

    Args:
        system: the agents' ``A, C, E1, E2``, in the robots' paper form (module docstring).
        D0: (4, 4) the nominal exosystem, :func:`nominal_exosystem` of some ``w``.
        poles: 6 real, negative poles [1/s].
        n: number of agents.
        adaptation: the factor of ``P = adaptation * E2^T``.
        where, frequency_where: the names of ``poles`` and of ``w`` in the error messages.

    Raises:
        BadShape, BadValue: poles of the wrong count, not negative, or not placeable; a zero
            nominal frequency; a system or exosystem not of the robots' form.
    """
    placed = _read_poles(poles, system.n1 + system.m, where)
    w = _robot_form_frequency(system, D0, frequency_where)
    G1, G2 = robot_observer_gains(system.A, w, placed)
    _check_placed(G1, G2, w, placed, where)
    P = adaptation * system.E2.T
    return ObserverGains.from_values(system, n, G1, G2, P)


def _read_poles(poles, count: int, where: str) -> tuple[float, ...]:
    """``poles`` as ``count`` finite negative floats, or the refusal naming ``where``."""
    try:
        arr = np.asarray(poles, dtype=float)
    except (TypeError, ValueError):
        raise BadValue(f"{where} must be a list of {count} numbers, got {poles!r}") from None
    if arr.shape != (count,):
        raise BadShape(f"{where} needs {count} values, got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr >= 0):
        raise BadValue(f"{where} must be finite and negative, got {arr.tolist()}")
    return tuple(arr.tolist())


def _robot_form_frequency(system: LinearSystem, D0: np.ndarray, where: str) -> float:
    """The nominal frequency ``w`` of ``D0``, after checking that ``system`` and ``D0`` have
    the form the closed form places (module docstring) and that ``w`` is not 0."""
    A = np.asarray(system.A, dtype=float)
    eye, zero = np.eye(2), np.zeros((2, 2))
    D0 = np.asarray(D0, dtype=float)
    robot_form = (system.n1 == 2 and system.m == 4 and D0.shape == (4, 4)
                  and np.array_equal(system.C, np.vstack([eye, A]))
                  and np.array_equal(system.E1, np.hstack([eye, zero]))
                  and np.array_equal(system.E2, np.block([[zero, zero], [eye, zero]])))
    w = float(D0[0, 2]) if D0.shape == (4, 4) else math.nan
    if not (robot_form and np.array_equal(D0, nominal_exosystem(w))):
        raise BadValue("the closed-form observer design needs the robots' paper form "
                       "(models.paper_form) and a nominal exosystem of nominal_exosystem(w)")
    if w == 0.0:
        raise BadValue(f"{where} = 0 cannot be placed: a constant-bias exosystem leaves the "
                       "disturbance states q unseen by every sensor, so their error poles "
                       "stay at 0 whatever the gains; give a frequency other than 0 [rad/s]")
    return w


def robot_observer_gains(A, w: float, poles) -> tuple[np.ndarray, np.ndarray]:
    """``(G1 (2, 4), G2 (4, 4))`` placing ``poles`` (6) for the robots' form with leader matrix
    ``A`` (2, 2) and nominal frequency ``w != 0`` [rad/s] (module docstring): every gain a sum
    or product of a pole, ``w`` and an entry of ``A`` in Python floats."""
    s = sorted((float(p) for p in poles), reverse=True)  # the slowest first
    px, pairs = (s[2], s[3]), ((s[0], s[4]), (s[1], s[5]))
    a = np.asarray(A, dtype=float).tolist()
    G1 = np.zeros((2, 4))
    G2 = np.zeros((4, 4))
    for k in range(2):
        pa, pb = pairs[k]
        l2 = -(pa + pb)
        l3 = pa * pb / w - w
        G1[k, k] = -px[k]
        G1[k, 2 + k] = 1.0
        # rows d_k (k) and q_k (2 + k): gain l on z2_k = y2_k - (A y1)_k
        for row, gain in ((k, l2), (2 + k, l3)):
            G2[row, 0], G2[row, 1] = 0.0 - gain * a[k][0], 0.0 - gain * a[k][1]
            G2[row, 2 + k] = gain
    return G1, G2


def realised_poles(G1: np.ndarray, G2: np.ndarray, w: float) -> list[float]:
    """The error poles that the rounded gains of :func:`robot_observer_gains` give, from each
    block's characteristic polynomial (Python floats; a complex pair, which rounding can make
    of a repeated pole, gives its real part twice)."""
    out = []
    for k in range(2):
        out.append(-float(G1[k, k]))
        tr, det = -float(G2[k, 2 + k]), w * (w + float(G2[2 + k, 2 + k]))
        half = 0.5 * tr
        disc = half * half - det
        root = math.sqrt(disc) if disc > 0 else 0.0
        big = half - root if half < 0 else half + root  # no cancellation
        out += [big, det / big if big else half]
    return sorted(out)


def _check_placed(G1: np.ndarray, G2: np.ndarray, w: float, poles: tuple[float, ...],
                  where: str) -> None:
    """BadValue naming ``where`` unless the rounded gains give each block the characteristic
    polynomial of its poles to :data:`PLACEMENT_RTOL` (finite gains, no overflow)."""
    s = sorted(poles, reverse=True)
    want = (((s[2],), (s[0], s[4])), ((s[3],), (s[1], s[5])))
    ok = bool(np.all(np.isfinite(G1)) and np.all(np.isfinite(G2)))
    for k, ((px,), (pa, pb)) in enumerate(want):
        if not ok:
            break
        tr, det = -float(G2[k, 2 + k]), w * (w + float(G2[2 + k, 2 + k]))
        ok = (-float(G1[k, k]) == px
              and abs(tr - (pa + pb)) <= PLACEMENT_RTOL * abs(pa + pb)
              and abs(det - pa * pb) <= PLACEMENT_RTOL * abs(pa * pb))
    if not ok:
        got = realised_poles(G1, G2, w) if np.all(np.isfinite(G2)) else "overflow"
        raise BadValue(f"{where} {list(poles)} cannot be placed with these sensors at this "
                       f"nominal frequency (placed at {got}); give poles that differ, e.g. "
                       "[-4, -5, -6, -7, -8, -9]")


def rk4_pole_limit(h: float) -> float:
    """The fastest real pole [1/s] whose error the observer's RK4 step ``h`` [s] still damps:
    RK4's stability interval on the negative real axis ends at ``-2.785 / h``."""
    return -RK4_REAL_STABILITY / h


def error_matrix(system: LinearSystem, D0: np.ndarray, G1: np.ndarray, G2: np.ndarray
                 ) -> np.ndarray:
    """(n1 + m, n1 + m) the observer's error dynamics ``[x~; d~]' = F [x~; d~]`` for one agent
    with its exosystem estimate at the nominal ``D0`` (m, m), gains ``G1 (n1, n2)``,
    ``G2 (m, n2)``: ``F = [[A - G1 C, E1 - G1 E2], [-G2 C, D0 - G2 E2]]``. This is the
    observer's linearisation at the start of a run (the adaptive law moves ``Dhat`` from
    there)."""
    top = np.hstack([system.A - G1 @ system.C, system.E1 - G1 @ system.E2])
    bottom = np.hstack([-G2 @ system.C, D0 - G2 @ system.E2])
    return np.vstack([top, bottom])


def rk4_growth(F: np.ndarray, h: float) -> tuple[float, complex]:
    """The largest ``|R(h lambda)|`` over the eigenvalues ``lambda`` of ``F``, with RK4's
    amplification ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``, and that eigenvalue [1/s]: one RK4
    step of ``h`` [s] multiplies that error mode by it (above 1: the computed error grows)."""
    return _rk4_growth_of(np.linalg.eigvals(np.asarray(F, dtype=float)), h)


def _rk4_growth_of(lam: np.ndarray, h: float) -> tuple[float, complex]:
    """:func:`rk4_growth` of the eigenvalues ``lam`` (K,) [1/s]."""
    z = h * lam
    R = np.abs(1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24)
    k = int(np.argmax(R))
    return float(R[k]), complex(lam[k])


def check_given_gains(system: LinearSystem, D0: np.ndarray, gains: ObserverGains, h: float,
                      where: str = "[observer] G1, G2") -> None:
    """BadValue naming ``where`` and the agent unless, for every agent, the error dynamics of
    :func:`error_matrix` are stable (every eigenvalue's real part < 0) and the observer's RK4
    step ``h`` [s] keeps them so (:func:`rk4_growth` < 1).

    Gains from pole placement are checked by their poles (:func:`rk4_pole_limit`); gains given
    as numbers (what ``detc design`` prints, or a user's own) are checked here, at the
    exosystem estimate a run starts from. (The eigenvalues come from LAPACK; a verdict
    depends on the machine only for a growth within rounding of 1.)
    """
    for i in range(gains.G1.shape[0]):
        F = error_matrix(system, D0, gains.G1[i], gains.G2[i])
        lam = np.linalg.eigvals(F)
        worst = complex(lam[int(np.argmax(lam.real))])
        agent = f" (agent {i})" if gains.G1.shape[0] > 1 else ""
        if not worst.real < 0.0:
            raise BadValue(
                f"{where}{agent}: the observer's error does not decay: its error dynamics at "
                f"the nominal exosystem have the eigenvalue {worst:.4g} (real part >= 0); "
                "give gains that make it stable (`detc design SCENARIO` finds some)")
        growth, lam_k = _rk4_growth_of(lam, h)  # (the eigenvalues once)
        if not growth < 1.0:
            raise BadValue(
                f"{where}{agent}: the observer's RK4 step of {h:g} s (ctrl_dt / substeps) "
                f"cannot follow the error mode {lam_k:.4g} 1/s (one step multiplies it by "
                f"{growth:.4g} >= 1): give more [observer] substeps or slower gains")
