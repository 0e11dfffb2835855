"""The closed hold's fast twins: its pair step (held values and pull points carried over
``tau``) and the network's broadcast under it on an ideal channel, each one compiled call.
Each must equal its plain method bit for bit (tests/test_jit.py): :func:`pair_kernel`
:meth:`controllers.network.holds.ClosedLoopHold.propagate_pair_inplace`,
:func:`broadcast_pull_kernel` :meth:`controllers.network.fixed.Network.broadcast_inplace`."""

from __future__ import annotations

import numpy as np

from controllers import kernels
from controllers.network.fixed import Network
from controllers.network.holds import ClosedLoopHold


@kernels.twin_of(ClosedLoopHold, attrs=("_pair_kernel",))
class FastClosedLoopHold(ClosedLoopHold):
    """:class:`ClosedLoopHold` with its pair step on one (N, n1) array compiled."""

    def _attach(self) -> None:
        self._pair_kernel = kernels.compiled(pair_kernel)  # None: the plain step

    def propagate_pair_inplace(self, values, pull, t, tau, decay=None):
        if self._pair_kernel is not None and values.ndim == 2:
            f = self.decay(t, tau) if decay is None else decay
            self._pair_kernel(values, pull, f, *self.transition_t(tau).term_arrays())
            return
        super().propagate_pair_inplace(values, pull, t, tau, decay)


@kernels.twin_of(Network, attrs=("_bkern",))
class FastNetwork(Network):
    """:class:`Network` whose broadcast under the closed hold on an ideal channel is one
    compiled call (:func:`broadcast_pull_kernel`)."""

    def _attach(self) -> None:
        """The compiled broadcast when the hold is the closed hold's own pull rule and the
        arrays are the kernel's; else None (the plain broadcast)."""
        hold = self.hold
        self._bkern = None
        if (hold.carries_pull and type(hold).pull is ClosedLoopHold.pull
                and self._held.dtype == np.float64 and self._held.ndim == 2
                and hold.graph.n == self._held.shape[0]):
            self._bkern = kernels.compiled(broadcast_pull_kernel)

    def broadcast_inplace(self, t, fire, xhat, x0=None):
        kern = self._bkern
        if (kern is not None and self._channel is None and self._pull is not None
                and x0 is not None):
            fire = np.asarray(fire, dtype=bool).reshape(-1)
            who = fire.tolist()
            if True not in who:  # nobody broadcasts (most instants): nothing changes
                return
            g, hold = self.hold.graph, self.hold
            kern(fire, xhat, self._held, self._pull, g.adjacency, g.pinning, hold._inv_q,
                 hold.q, np.asarray(x0, dtype=float))
            self._sent(float(t), [i for i, sent in enumerate(who) if sent])
            return
        super().broadcast_inplace(t, fire, xhat, x0)


def pair_kernel(values, pull, f, idx, coef, cnt):
    """:meth:`ClosedLoopHold.propagate_pair_inplace` of ``values`` and ``pull`` (N, n1)
    compiled (controllers/kernels/): per sender i, ``tmp = (h_i - r_i) f_i + r_i``, then
    ``h_i = tmp @ Phi^T`` and ``r_i = r_i @ Phi^T``, each output entry the sum of the nonzero
    terms of ``Phi^T``'s column from the first (``SmallMatrix.term_arrays``: ``idx``, ``coef``
    (n1, T), ``cnt`` (n1,)), the products of the numpy path in its order."""
    n, m = values.shape
    tmp = np.empty(m)
    new_pull = np.empty(m)
    for i in range(n):
        for k in range(m):
            tmp[k] = (values[i, k] - pull[i, k]) * f[i] + pull[i, k]
        for j in range(m):
            c = cnt[j]
            if c == 0:
                values[i, j] = 0.0
                new_pull[j] = 0.0
                continue
            a = tmp[idx[j, 0]] * coef[j, 0]
            b = pull[i, idx[j, 0]] * coef[j, 0]
            for q in range(1, c):
                a += tmp[idx[j, q]] * coef[j, q]
                b += pull[i, idx[j, q]] * coef[j, q]
            values[i, j] = a
            new_pull[j] = b
        for j in range(m):
            pull[i, j] = new_pull[j]


def broadcast_pull_kernel(fire, xhat, held, pull, adj, pinning, inv_q, q, x0):
    """A broadcast on an ideal channel under the closed hold, compiled (controllers/kernels/):
    every sender ``i`` (``fire[i]``) publishes ``held[i] = xhat[i]``; then each sender's pull
    point from what everyone holds now, :meth:`ClosedLoopHold.pull` without views:
    ``r_i = (sum_j a_ij h_j + gamma_i x0) / q_i`` (``portable.mat_t``'s sum over j from
    j = 0, which is numpy's reduction over a leading axis from +0: the sum from the first
    term ``+ 0``; then ``+ gamma_i x0``, times ``1 / q_i``), ``h_i`` itself where
    ``q_i <= 0``.

    Args:
        fire: (N,) bool; xhat, held, pull: (N, n1); adj: (N, N); pinning, inv_q, q: (N,);
        x0: (n1,).
    """
    n, n1 = held.shape
    for i in range(n):
        if fire[i]:
            for k in range(n1):
                held[i, k] = xhat[i, k]
    for i in range(n):
        if not fire[i]:
            continue
        for k in range(n1):
            acc = adj[i, 0] * held[0, k]
            for j in range(1, n):
                acc = acc + adj[i, j] * held[j, k]
            acc = acc + 0.0
            r = (acc + pinning[i] * x0[k]) * inv_q[i]
            pull[i, k] = held[i, k] if q[i] <= 0 else r
