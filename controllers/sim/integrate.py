"""The classical fourth-order Runge-Kutta step, the one plain integrator of the project.

Used by the event simulator's reference (:func:`controllers.sim.reference.simulate_reference`),
the tests' sampled linear plant (tests/linear_plant.py) and their plain observer step
(tests/reference_impl.py). The observer's fast packed step
(:meth:`~controllers.observer.adaptive.Observer.step_inplace`) is the same scheme specialised to
preallocated buffers, checked against that plain step in tests/test_observer.py.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

State = np.ndarray | tuple[np.ndarray, ...]


def _each(fn, *states):
    """Apply ``fn`` to the arrays of one or several states of the same structure."""
    if isinstance(states[0], tuple):
        return tuple(fn(*parts) for parts in zip(*states, strict=True))
    return fn(*states)


def rk4_step(f: Callable[[float, State], State], t: float, y: State, h: float) -> State:
    """One classical RK4 step of ``y' = f(t, y)`` from ``(t, y)`` over ``h`` [s].

    ``y`` is an array or a tuple of arrays (a state kept in parts, e.g. ``(x, d)``); ``f``
    returns derivatives of the same structure. Returns a new state; ``y`` is not modified.
    Arithmetic order: ``y + h/2 k1``, ``y + h/2 k2``, ``y + h k3``, then
    ``y + h/6 (k1 + 2 k2 + 2 k3 + k4)``.
    """
    k1 = f(t, y)
    k2 = f(t + h / 2, _each(lambda a, k: a + h / 2 * k, y, k1))
    k3 = f(t + h / 2, _each(lambda a, k: a + h / 2 * k, y, k2))
    k4 = f(t + h, _each(lambda a, k: a + h * k, y, k3))
    return _each(lambda a, b1, b2, b3, b4: a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4),
                 y, k1, k2, k3, k4)
