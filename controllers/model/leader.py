"""The (virtual) leader (3.1): ``x0' = A x0``, which every pinned follower tracks."""

from __future__ import annotations

import numpy as np

from controllers.portable import SmallMatrix, expm, mat


class Leader:
    """The (virtual) leader ``x0' = A x0``, evaluated exactly with the matrix exponential."""

    def __init__(self, A: np.ndarray, x0_init: np.ndarray):
        self.A = np.asarray(A, dtype=float)
        self.x0_init = np.asarray(x0_init, dtype=float).reshape(self.A.shape[0])
        self._last = (0.0, self.x0_init.copy())  # (t, x0(t)) of the last call (never changed)
        self._step = (None, None)  # (dt, expm(A dt)) of the last forward step
        self._step_t = None  # x -> x @ expm(A dt)^T for that dt

    def __call__(self, t: float) -> np.ndarray:
        """(n1,) leader state at time ``t`` [s] (a new array).

        A call at a later time than the previous one propagates by ``expm(A dt)``, cached for
        a repeated ``dt`` (the control loop's case), so a step costs a matrix-vector product.
        """
        t_prev, x_prev = self._last
        dt = t - t_prev
        if dt == 0.0:
            return x_prev.copy()
        if dt > 0.0:
            if self._step[0] is None or abs(self._step[0] - dt) > 1e-12 * max(1.0, dt):
                phi = expm(self.A * dt)
                self._step = (dt, phi)
                self._step_t = SmallMatrix(phi.T)
            x = self._forward(x_prev)
        else:
            x = np.array(mat(self.x0_init, expm(self.A * t).T).tolist())
        self._last = (t, x)
        return x.copy()

    def _forward(self, x_prev: np.ndarray) -> np.ndarray:
        """``x_prev @ expm(A dt)^T`` for the cached step, in Python floats
        (:meth:`controllers.portable.SmallMatrix.rows`: the same bits on every machine)."""
        return np.array(self._step_t.rows([x_prev.tolist()])[0])
