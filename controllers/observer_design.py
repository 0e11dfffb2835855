"""Observer gains by pole placement (the paper gives no recipe for ``G_i1, G_i2, P_i``).

The gains ``[G_i1; G_i2]`` place the poles of the nominal error dynamics
``[[A, E1], [0, D0]] - [G1; G2] [C, E2]`` at the requested poles, with ``D0`` the nominal
exosystem (:func:`nominal_exosystem` for the robots: one harmonic oscillator per planar axis).
``Dhat_i(0) = D0``, and the adaptive law ``Dhat' = P ytilde dhat^T`` with
``P = adaptation * E2^T`` refines it online.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.signal import place_poles

from .errors import BadShape, BadValue
from .observer import ObserverGains
from .system import LinearSystem


def nominal_exosystem(w: float) -> np.ndarray:
    """(4, 4) D0 for d = (dx, dy, qx, qy): one harmonic oscillator per axis at ``w`` [rad/s]."""
    D = np.zeros((4, 4))
    D[0, 2] = D[1, 3] = w
    D[2, 0] = D[3, 1] = -w
    return D


def design_observer(system: LinearSystem, D0: np.ndarray, poles, n: int, adaptation: float,
                    where: str = "[observer] poles") -> ObserverGains:
    """Pole-placement observer gains, the same for each of the ``n`` agents.

    Args:
        system: the agents' ``A, C, E1, E2``.
        D0: (m, m) the nominal exosystem.
        poles: n1 + m real, negative, distinct poles [1/s].
        n: number of agents.
        adaptation: the factor of ``P = adaptation * E2^T``.
        where: the name of ``poles`` in the error messages.

    Raises:
        BadShape, BadValue: poles of the wrong count, not negative, or not placeable.
    """
    n1, m = system.n1, system.m
    Aaug = np.block([[system.A, system.E1], [np.zeros((m, n1)), D0]])
    Caug = np.hstack([system.C, system.E2])
    try:
        poles = np.asarray(poles, dtype=float)
    except (TypeError, ValueError):
        raise BadValue(f"{where} must be a list of {n1 + m} numbers, got {poles!r}") from None
    if poles.shape != (n1 + m,):
        raise BadShape(f"{where} needs {n1 + m} values, got {poles.size}")
    if not np.all(np.isfinite(poles)) or np.any(poles >= 0):
        raise BadValue(f"{where} must be finite and negative, got {poles.tolist()}")
    try:
        with warnings.catch_warnings():  # a miss is checked below, by name
            warnings.simplefilter("ignore", UserWarning)
            placed = place_poles(Aaug.T, Caug.T, poles)
    except ValueError as exc:
        raise BadValue(f"{where} {poles.tolist()} cannot be placed: {exc}") from None
    got = np.sort_complex(placed.computed_poles)
    if not np.allclose(got, np.sort_complex(poles), rtol=1e-6, atol=1e-9):
        raise BadValue(f"{where} {poles.tolist()} cannot be placed with these sensors (placed "
                       f"at {np.round(got.real, 6).tolist()}); give poles that differ, e.g. "
                       "[-4, -5, -6, -7, -8, -9]")
    L = placed.gain_matrix.T
    G1, G2 = L[:n1], L[n1:]
    P = adaptation * system.E2.T
    return ObserverGains.from_values(system, n, G1, G2, P)
