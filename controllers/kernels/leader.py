"""The leader's fast twin: its step ``x @ expm(A dt)^T`` in one compiled call
(:func:`controllers.kernels.rows.small_matrix_row`), the same bits as
:meth:`controllers.model.leader.Leader._forward` (tests/test_jit.py)."""

from __future__ import annotations

import numpy as np

from controllers import kernels
from controllers.kernels.rows import small_matrix_row
from controllers.model.leader import Leader


@kernels.twin_of(Leader, attrs=("_row",))
class FastLeader(Leader):
    """:class:`Leader` with its forward step compiled."""

    def _attach(self) -> None:
        self._row = kernels.compiled(small_matrix_row)  # None: the plain step

    def _forward(self, x_prev: np.ndarray) -> np.ndarray:
        if self._row is None:
            return super()._forward(x_prev)
        idx, coef, cnt = self._step_t.term_arrays()
        x = np.empty(len(x_prev))
        self._row(x_prev, idx, coef, cnt, x)
        return x
