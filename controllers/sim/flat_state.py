"""Which entry of the continuous loop's flat state vector is which.

The linear plant's continuous loop (:mod:`controllers.sim.flat_loop`) integrates one flat vector
that packs, in order, ``x (N, n1)``, ``x0 (n1,)``, ``d (N, m)``, ``xhat (N, n1)``,
``dhat (N, m)``, ``Dhat (N, m, m)`` and the trigger states ``s (N, n_state)``; when the held
values are state (the model and closed holds) also ``h (N, n1)``, and when the broadcasts
carry pull points (the closed hold) also ``r (N, n1)``. :class:`FlatLayout` knows where each
part lives and whose it is; it computes nothing else.
"""

from __future__ import annotations

import numpy as np


class FlatLayout:
    """The slices of the flat state.

    Args:
        n: N, the followers; n1, m: state and disturbance sizes; n_state: the trigger's
            state size per agent.
        held: whether the held values ``h`` are state; pulls: whether the pull points ``r``
            are.

    Attributes:
        slices: name -> ``(slice, shape)`` of each part, in packing order.
        size: length of the flat vector.
        agent_of: (size,) int, the follower each entry belongs to (-1: the leader).
    """

    def __init__(self, n: int, n1: int, m: int, n_state: int, held: bool = False,
                 pulls: bool = False):
        parts = [("x", (n, n1)), ("x0", (n1,)), ("d", (n, m)), ("xhat", (n, n1)),
                 ("dhat", (n, m)), ("Dhat", (n, m, m)), ("s", (n, n_state))]
        if held:
            parts.append(("h", (n, n1)))
        if pulls:
            parts.append(("r", (n, n1)))
        self.slices: dict[str, tuple[slice, tuple[int, ...]]] = {}
        start = 0
        for name, shape in parts:
            size = int(np.prod(shape))
            self.slices[name] = (slice(start, start + size), shape)
            start += size
        self.size = start
        self.agent_of = np.full(self.size, -1)
        for name, (sl, shape) in self.slices.items():
            if name != "x0":
                self.agent_of[sl] = np.repeat(np.arange(n), int(np.prod(shape[1:])))

    def pack(self, **parts) -> np.ndarray:
        """(size,) the flat state of ``parts``, one array per slice name."""
        y = np.empty(self.size)
        for name, (sl, _) in self.slices.items():
            y[sl] = np.ravel(parts[name])
        return y

    def view(self, y: np.ndarray, name: str) -> np.ndarray:
        """The part ``name`` of the flat state ``y (size,)``, in its shape (a view)."""
        sl, shape = self.slices[name]
        return y[sl].reshape(shape)

    def view_all(self, ys: np.ndarray, name: str) -> np.ndarray:
        """(K, *shape) the part ``name`` of the states ``ys (size, K)``."""
        sl, shape = self.slices[name]
        return ys[sl].T.reshape((ys.shape[1], *shape))

    def owner(self, k: int) -> tuple[str, int | None]:
        """What entry ``k`` is ("d of agent 2"), and its agent (None: the leader)."""
        agent = int(self.agent_of[k])
        name = next(nm for nm, (sl, _) in self.slices.items() if sl.start <= k < sl.stop)
        return f"{name} of {'the leader' if agent < 0 else f'agent {agent}'}", (
            None if agent < 0 else agent)
