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

from controllers.system import LinearSystem


def paper_matrices(A) -> LinearSystem:
    """The robots' paper-form matrices for the (2, 2) leader matrix ``A`` [1/s]."""
    A = np.asarray(A, dtype=float)
    eye, zero = np.eye(2), np.zeros((2, 2))
    return LinearSystem(A, np.vstack([eye, A]), np.hstack([eye, zero]),
                        np.block([[zero, zero], [eye, zero]]))
