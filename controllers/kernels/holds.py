"""The closed hold's compiled steps: the pair step (held values and pull points carried
over ``tau``) and the broadcast on an ideal channel. Each must equal its plain method bit for
bit: :func:`pair_kernel` :meth:`controllers.network.holds.ClosedLoopHold.propagate_pair_inplace`,
:func:`broadcast_pull_kernel` :meth:`controllers.network.fixed.Network.broadcast_inplace`
(tests/test_jit.py)."""

from __future__ import annotations

import numpy as np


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
