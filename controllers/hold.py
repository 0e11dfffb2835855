"""What a broadcast value stands for between two broadcasts: the hold.

The paper's law (3.15) uses ``xhat_j(t_k^j)``, the estimate agent j broadcast last, held
constant until its next broadcast: a zero-order hold (``"zoh"``). A neighbour that knows the
nominal model every agent shares (``A``) can do better: propagate the last broadcast as a team in
consensus would move, ``h_j(t) = expm(A (t - t_k^j)) xhat_j(t_k^j)`` (the model-based hold of
Garcia, Cao and Casbeer, "Decentralized event-triggered consensus with general linear
dynamics", Automatica 2014): ``"model"``. What is then left for a broadcast to tell is what
the model did not predict (slip, bumps, gusts), not the team's common motion.

Under either hold an agent knows exactly what its neighbours hold of it (they use only what it
sent and the shared ``A``), so its trigger's error ``eps_i = xhat_i - h_i`` and its own term
in (3.15) use the same ``h_i``.

Both holds act on (..., n1) arrays, vectorised over agents; the propagation matrices
``expm(A tau)`` are cached per step length ``tau``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .errors import ConfigError

HOLD_NAMES = ("zoh", "model")


class ZeroOrderHold:
    """``h(t) = xhat(t_k)``: the paper's (3.15)."""

    name = "zoh"
    moves = False  # held values never change between broadcasts

    def propagate(self, values: np.ndarray, tau: float) -> np.ndarray:
        """``values`` (..., n1) held ``tau`` [s] later (a new array)."""
        return np.array(values, dtype=float, copy=True)

    def propagate_inplace(self, values: np.ndarray, tau: float) -> None:
        """Advance ``values`` (..., n1) by ``tau`` [s] in place (nothing to do)."""


class ModelHold:
    """``h(t) = expm(A (t - t_k)) xhat(t_k)``, with ``A`` (n1, n1) the shared nominal model."""

    name = "model"
    moves = True

    def __init__(self, A: np.ndarray):
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or not np.all(np.isfinite(A)):
            raise ConfigError(f"the model hold needs a finite square A, got shape {A.shape}")
        self.A = A
        self._cache: dict[float, np.ndarray] = {}

    def transition(self, tau: float) -> np.ndarray:
        """(n1, n1) ``expm(A tau)``, cached per ``tau`` (rounded to 1e-12 s)."""
        key = round(float(tau), 12)
        phi = self._cache.get(key)
        if phi is None:
            if len(self._cache) > 4096:  # irregular lags (random delays): keep it bounded
                self._cache.clear()
            phi = self._cache[key] = expm(self.A * key)
            phi.setflags(write=False)
        return phi

    def propagate(self, values: np.ndarray, tau: float) -> np.ndarray:
        """``values`` (..., n1) carried ``tau`` [s] on: ``values @ expm(A tau)^T``."""
        return np.asarray(values, dtype=float) @ self.transition(tau).T

    def propagate_inplace(self, values: np.ndarray, tau: float) -> None:
        """Advance ``values`` (..., n1) by ``tau`` [s] in place."""
        values[...] = values @ self.transition(tau).T


def make_hold(name: str, A: np.ndarray | None = None):
    """The hold called ``name`` (one of :data:`HOLD_NAMES`); ``"model"`` needs the model ``A``."""
    if name == "zoh":
        return ZeroOrderHold()
    if name == "model":
        if A is None:
            raise ConfigError("hold = \"model\" needs the agents' nominal model A, and this "
                              "plant has none; valid here: \"zoh\"")
        return ModelHold(A)
    raise ConfigError(f"unknown hold {name!r}; valid holds: {', '.join(HOLD_NAMES)}")
