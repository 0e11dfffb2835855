"""Adaptive state and disturbance observer, (3.4)-(3.5), vectorised over agents.

For every follower i::

    yhat_i  = C xhat_i + E2 dhat_i
    xhat_i' = A xhat_i + u_i + E1 dhat_i + G_i1 (y_i - yhat_i)
    dhat_i' = Dhat_i dhat_i + G_i2 (y_i - yhat_i)
    Dhat_i' = P_i (y_i - yhat_i) dhat_i^T

The last line is the update law of the exosystem estimate; the paper prints it without the
dot, but its proof (3.12) differentiates ``tr(Dtilde^T Dtilde)`` with it (paper-notes item 1).
Shapes: ``xhat (N, n1)``, ``dhat (N, m)``, ``Dhat (N, m, m)``, ``y (N, n2)``, ``u (N, n1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .system import LinearSystem, as_matrix


@dataclass(frozen=True)
class ObserverGains:
    """Per-agent observer gains.

    Attributes:
        G1: (N, n1, n2) state-injection gains ``G_i1``.
        G2: (N, m, n2) disturbance-injection gains ``G_i2``.
        P: (N, m, n2) adaptation gains ``P_i`` of the ``Dhat_i`` law.
    """

    G1: np.ndarray
    G2: np.ndarray
    P: np.ndarray

    @classmethod
    def from_values(cls, system: LinearSystem, n_agents: int, G1, G2, P) -> ObserverGains:
        """Accept per-agent stacks, one matrix shared by all, or per-agent scalars (n = 1)."""
        n1, n2, m = system.n1, system.n2, system.m
        return cls(
            _stack("G1", G1, n_agents, (n1, n2)),
            _stack("G2", G2, n_agents, (m, n2)),
            _stack("P", P, n_agents, (m, n2)),
        )

    @property
    def n(self) -> int:
        return self.G1.shape[0]


def _stack(name: str, value, n: int, shape: tuple[int, int]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape == (n, *shape):
        return as_matrix(name, arr, (n, *shape))
    if arr.shape == shape:
        return np.broadcast_to(as_matrix(name, arr, shape), (n, *shape)).copy()
    if shape == (1, 1) and arr.shape == (n,):
        return as_matrix(name, arr, (n,)).reshape(n, 1, 1)
    if arr.ndim == 0 and shape == (1, 1):
        return np.full((n, 1, 1), float(arr))
    raise ConfigError(
        f"{name} must have shape ({n}, {shape[0]}, {shape[1]}) (one per agent) or "
        f"{shape} (shared), got shape {arr.shape}"
    )


def mat_vec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched ``M_i v_i``: (N, a, b) x (N, b) -> (N, a)."""
    return np.matmul(M, v[..., None])[..., 0]


def observer_rhs(
    system: LinearSystem,
    gains: ObserverGains,
    xhat: np.ndarray,
    dhat: np.ndarray,
    Dhat: np.ndarray,
    y: np.ndarray,
    u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time derivatives ``(xhat', dhat', Dhat')`` of the observer, shapes as the inputs."""
    ytil = y - xhat @ system.C.T - dhat @ system.E2.T
    dx = xhat @ system.A.T + u + dhat @ system.E1.T + mat_vec(gains.G1, ytil)
    dd = mat_vec(Dhat, dhat) + mat_vec(gains.G2, ytil)
    dD = mat_vec(gains.P, ytil)[:, :, None] * dhat[:, None, :]
    return dx, dd, dD


class Observer:
    """The observers of all N followers, stepped in discrete time.

    Used by the sampled control loop (robots): between two control instants the measurement
    ``y`` and the input ``u`` are held (zero-order hold) and the observer ODE is integrated by
    ``substeps`` classical Runge-Kutta steps. The paper plant's continuous-time simulation
    uses :func:`observer_rhs` directly.
    """

    def __init__(
        self,
        system: LinearSystem,
        gains: ObserverGains,
        xhat0: np.ndarray,
        dhat0: np.ndarray,
        Dhat0: np.ndarray,
    ):
        n = gains.n
        self.system = system
        self.gains = gains
        self.xhat = as_matrix("xhat0", xhat0, (n, system.n1)).copy()
        self.dhat = as_matrix("dhat0", dhat0, (n, system.m)).copy()
        self.Dhat = as_matrix("Dhat0", Dhat0, (n, system.m, system.m)).copy()
        # the three injection gains stacked, so one batched product serves them all
        self._gains = np.concatenate([gains.G1, gains.G2, gains.P], axis=1)
        self._T = (system.A.T, system.C.T, system.E1.T, system.E2.T)

    def _rhs(self, x, d, D, y, u):
        """:func:`observer_rhs` with the gains stacked (the per-step path)."""
        AT, CT, E1T, E2T = self._T
        n1, m = self.system.n1, self.system.m
        g = mat_vec(self._gains, y - x @ CT - d @ E2T)
        dx = x @ AT + u + d @ E1T + g[:, :n1]
        dd = mat_vec(D, d) + g[:, n1 : n1 + m]
        dD = g[:, n1 + m :, None] * d[:, None, :]
        return dx, dd, dD

    @property
    def n(self) -> int:
        return self.xhat.shape[0]

    def output_error(self, y: np.ndarray) -> np.ndarray:
        """(N, n2) innovation ``y - yhat``."""
        return y - self.xhat @ self.system.C.T - self.dhat @ self.system.E2.T

    def step_inplace(self, y: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> None:
        """Advance all estimates by ``dt`` [s] with ``y (N, n2)`` and ``u (N, n1)`` held."""
        h = dt / substeps
        rhs = self._rhs
        x, d, D = self.xhat, self.dhat, self.Dhat
        for _ in range(substeps):
            k1 = rhs(x, d, D, y, u)
            k2 = rhs(x + 0.5 * h * k1[0], d + 0.5 * h * k1[1], D + 0.5 * h * k1[2], y, u)
            k3 = rhs(x + 0.5 * h * k2[0], d + 0.5 * h * k2[1], D + 0.5 * h * k2[2], y, u)
            k4 = rhs(x + h * k3[0], d + h * k3[1], D + h * k3[2], y, u)
            x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            d = d + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            D = D + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self.xhat, self.dhat, self.Dhat = x, d, D
