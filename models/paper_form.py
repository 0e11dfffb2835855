"""The robots in the paper's form: one definition of their ``A, C, E1, E2``.

A robot's controlled point ``p_i`` follows ``p_i' = v_cmd + w_i`` (feedback linearisation, with
``w_i`` whatever the world adds); it commands ``v_cmd = A x_i + u_i`` with ``x_i = p_i - c_i - g``,
so ``x_i' = A x_i + u_i + E1 d_i`` with the lumped disturbance ``d_i = (dx, dy, qx, qy)`` (a
sinusoid's exosystem needs two states per axis): ``E1 = [I 0]``. Its sensors give
``y_i = [x_i; v_i - u_i]`` (position, and measured velocity minus its own input), so
``C = [I; A]`` and ``E2 = [[0, 0], [I, 0]]``. Numpy only: the scenario reader and the plant
both take the matrices from here.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import BadValue
from controllers.model.system import LinearSystem


def paper_matrices(A) -> LinearSystem:
    """The robots' paper-form matrices for the (2, 2) leader matrix ``A`` [1/s]."""
    A = np.asarray(A, dtype=float)
    eye, zero = np.eye(2), np.zeros((2, 2))
    return LinearSystem(A, np.vstack([eye, A]), np.hstack([eye, zero]),
                        np.block([[zero, zero], [eye, zero]]))


def imu_matrices(A, w0: float) -> LinearSystem:
    """The robots' paper-form matrices with an accelerometer (docs/theorems.md, "The robots'
    output map"), for the (2, 2) leader matrix ``A`` [1/s] and a nominal gust frequency
    ``w0`` [rad/s].

    The disturbance is ``d = (f, f' / w0)``, with ``f`` the velocity the world adds
    (``p' = A x + u + f``), so ``E1 = [I 0]``; the output is
    ``y = [x; v - u; a - A v - u']`` (position, measured velocity less the input, measured
    acceleration less ``A v`` and the input's derivative, its jumps included), so
    ``C = [I; A; 0]`` and ``E2 = [[0, 0], [I, 0], [0, w0 I]]``: constant, of full column rank
    4, and ``[C E2]`` is square and invertible (every state of the error system is seen).
    """
    A = np.asarray(A, dtype=float)
    w0 = float(w0)
    if not (np.isfinite(w0) and w0 > 0):
        raise BadValue(f"the nominal gust frequency w0 must be finite and > 0, got {w0}")
    eye, zero = np.eye(2), np.zeros((2, 2))
    C = np.vstack([eye, A, zero])
    E1 = np.hstack([eye, zero])
    E2 = np.block([[zero, zero], [eye, zero], [zero, w0 * eye]])
    return LinearSystem(A, C, E1, E2)


def imu_exosystem(w: float, w0: float) -> np.ndarray:
    """(4, 4) ``D`` of ``d = (f, f' / w0)`` for a gust of frequency ``w`` [rad/s]
    (``f'' = -w^2 f``): ``[[0, w0 I], [-(w^2 / w0) I, 0]]``, ``||D|| = max(w0, w^2 / w0)``;
    at ``w = w0`` it is the observer's nominal ``D0`` of today's coordinates."""
    eye, zero = np.eye(2), np.zeros((2, 2))
    return np.block([[zero, w0 * eye], [-(w * w / w0) * eye, zero]])
