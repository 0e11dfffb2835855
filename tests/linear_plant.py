"""A test helper: the paper's plant (3.2)-(3.3) as a *sampled* plant, so that the sampled
loop (:class:`controllers.sim.loop.SampledLoop`, which the robots run) can be tested on the
paper's followers. N linear followers with exosystem disturbances, as true dynamics (what the
observers do not see); the leader (3.1) is :class:`controllers.model.leader.Leader`. (A
scenario file with ``plant = "linear"`` runs on the continuous simulator,
:func:`controllers.sim.events.simulate`, not on this.)

``x_i' = A x_i + u_i + E1 d_i``, ``y_i = C x_i + E2 d_i``, ``d_i' = D_i d_i``.

:class:`LinearPlant` also offers the sampled plant interface of the control loop
(``measure``, ``apply``, ``advance``), the same one the MuJoCo robots implement, so the
one control loop drives either plant.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import BadShape
from controllers.model.system import LinearSystem, as_matrix
from controllers.observer.adaptive import mat_vec
from controllers.sim.integrate import rk4_step
from controllers.sim.loop import Plant


class LinearPlant(Plant):
    """The linear plant as a sampled :class:`~controllers.sim.loop.Plant`: the true state of
    the followers (its actuators realise the input as given).

    Args:
        system: model matrices.
        D: (N, m, m) true exosystem matrices ``D_i`` (unknown to the observers).
        x_init: (N, n1) follower states at t = 0.
        d_init: (N, m) disturbance states at t = 0.
        substeps: RK4 steps per :meth:`advance` call (the input is held over the call).
    """

    def __init__(self, system: LinearSystem, D, x_init, d_init, substeps: int = 10):
        x_init = np.asarray(x_init, dtype=float)
        if x_init.ndim != 2:
            raise BadShape(f"x(0) must have shape (N, {system.n1}), got {x_init.shape}")
        n = x_init.shape[0]
        self.system = system
        self.D = as_matrix("D", D, (n, system.m, system.m))
        self.x = as_matrix("x(0)", x_init, (n, system.n1)).copy()
        self.d = as_matrix("d(0)", d_init, (n, system.m)).copy()
        self.u = np.zeros_like(self.x)
        self.time = 0.0
        self.substeps = int(substeps)

    # model matrices, as the robots expose them
    A = property(lambda self: self.system.A)
    C = property(lambda self: self.system.C)
    E1 = property(lambda self: self.system.E1)
    E2 = property(lambda self: self.system.E2)
    n_agents = property(lambda self: self.x.shape[0])

    def rhs(self, x, d, u):
        """Time derivatives ``(x', d')`` of the true followers."""
        s = self.system
        return x @ s.A.T + u + d @ s.E1.T, mat_vec(self.D, d)

    def output(self, x, d) -> np.ndarray:
        """(N, n2) measurements ``C x_i + E2 d_i``."""
        return x @ self.system.C.T + d @ self.system.E2.T

    # -- the sampled plant interface ---------------------------------------------------
    def measure(self) -> np.ndarray:
        """(N, n2) what each follower's sensors give it now."""
        return self.output(self.x, self.d)

    def apply(self, u: np.ndarray) -> None:
        """Hold the inputs ``u (N, n1)`` until the next call."""
        self.u = np.array(u, dtype=float)

    def advance(self, dt: float) -> None:
        """Integrate the true plant by ``dt`` [s] (classical RK4, ``substeps`` steps)."""
        h = dt / self.substeps
        u = self.u

        def f(_t, s):
            return self.rhs(*s, u)

        state = (self.x, self.d)
        for _ in range(self.substeps):
            state = rk4_step(f, 0.0, state, h)
        self.x, self.d = state
        self.time += dt

    def true_state(self) -> np.ndarray:
        """(N, n1) true follower states (for scoring only; agents never read it)."""
        return self.x.copy()

    def ground_truth_disturbance(self) -> np.ndarray:
        """(N, n1) the disturbance the followers feel, ``E1 d_i``."""
        return self.d @ self.system.E1.T
