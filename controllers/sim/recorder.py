"""Sampling a run of the linear plant's continuous loop on its output grid, with its event
times.

Both simulators (:mod:`controllers.sim.events`, :mod:`controllers.sim.reference`) feed a
:class:`Recorder` and turn it into a :class:`~controllers.sim.continuous.Trajectory`.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import BadValue, SimulationDiverged
from controllers.sim.continuous import Trajectory
from controllers.sim.flat_loop import FlatLoop


class Recorder:
    """Collects samples on the output grid and the event times."""

    def __init__(self, n: int, t_end: float, dt_out: float):
        k = int(round(t_end / dt_out))
        if k < 1 or abs(k * dt_out - t_end) > 1e-9 * max(1.0, t_end):
            raise BadValue(f"t_end = {t_end} must be a positive multiple of dt_out = {dt_out}")
        self.grid = np.linspace(0.0, t_end, k + 1)
        self.next = 0
        self.samples: list[np.ndarray] = []
        self.helds: list[np.ndarray] = []
        self.events = [[0.0] for _ in range(n)]

    def take(self, loop: FlatLoop, t_hi: float, evaluate, inclusive: bool = True) -> None:
        """Record every grid time in ``[next, t_hi]`` using ``evaluate(ts) -> (size, K)``."""
        hi = np.searchsorted(self.grid, t_hi + 1e-12, side="right" if inclusive else "left")
        if hi <= self.next:
            return
        ts = self.grid[self.next : hi]
        ys = evaluate(ts)
        held = loop.held_all(ys)
        self.samples.append(ys.T)
        self.helds.append(held)
        self.next = hi

    def check_finite(self, loop: FlatLoop, t: float, y: np.ndarray) -> None:
        """Raise :class:`~controllers.errors.SimulationDiverged` (with the trajectory so far)
        when the flat state ``y`` at ``t`` [s] has a non-finite entry
        (:meth:`FlatLoop.non_finite` names it)."""
        bad = loop.non_finite(t, y)
        if bad is not None:
            raise self.diverged(loop, bad[0], t, bad[1])

    def diverged(self, loop: FlatLoop, message: str, t: float,
                 agent: int | None) -> SimulationDiverged:
        """The error to raise when the run fails at ``t`` [s]; ``partial`` holds what was
        recorded so far."""
        err = SimulationDiverged(message, t, agent)
        err.partial = self.finish(loop, {})
        return err

    def finish(self, loop: FlatLoop, stats: dict) -> Trajectory:
        """The :class:`Trajectory` of the grid times recorded so far; ``u`` is recomputed
        from the recorded states and broadcasts."""
        n_done = self.next
        ys = np.concatenate(self.samples, 0) if self.samples else np.zeros((0, loop.layout.size))
        held = (np.concatenate(self.helds, 0) if self.helds
                else np.zeros((0, *loop.layout.slices["xhat"][1])))
        ts = self.grid[:n_done]
        parts = {nm: ys[:, sl].reshape((len(ts), *shape))
                 for nm, (sl, shape) in loop.layout.slices.items()}
        u = np.array([loop.law_at(t)(t, h, x0, dh)
                      for t, h, x0, dh in zip(ts, held, parts["x0"], parts["dhat"],
                                              strict=True)])
        u = u.reshape(held.shape)
        return Trajectory(
            mechanism=loop.trigger.name, t=ts, x=parts["x"], x0=parts["x0"], d=parts["d"],
            xhat=parts["xhat"], dhat=parts["dhat"], Dhat=parts["Dhat"],
            trigger_state=parts["s"], held=held, u=u,
            events=[np.array(e) for e in self.events], stats=stats,
        )


def constant(y: np.ndarray):
    """An 'interpolant' that returns ``y`` at every requested time: (size, K)."""
    return lambda ts: np.repeat(y[:, None], len(ts), axis=1)
