"""The one RK4 step: its order on known solutions, and states in parts equal to flat ones."""

from __future__ import annotations

import numpy as np

from controllers.sim.integrate import rk4_step


def test_rk4_step_is_the_fourth_order_taylor_polynomial_on_a_linear_ode():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3))
    y, h = rng.normal(size=3), 0.1
    hA = h * A
    taylor = np.eye(3) + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    np.testing.assert_allclose(rk4_step(lambda t, v: A @ v, 0.0, y, h), taylor @ y,
                               rtol=1e-14, atol=1e-15)


def test_rk4_step_integrates_a_cubic_in_time_exactly():
    # y' = t^3 (Simpson's rule is exact for cubics), from t = 0.5 over h = 0.25
    y1 = rk4_step(lambda t, v: np.array([t**3]), 0.5, np.array([2.0]), 0.25)
    np.testing.assert_allclose(y1, 2.0 + (0.75**4 - 0.5**4) / 4, rtol=1e-15)


def test_a_state_in_parts_steps_as_the_same_state_flat():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(5, 5))
    y = rng.normal(size=5)
    y_before = y.copy()

    def flat(t, v):
        return A @ v * np.cos(t)

    def parts(t, v):
        f = flat(t, np.concatenate([v[0], v[1].ravel()]))
        return f[:1], f[1:].reshape(2, 2)

    a = rk4_step(flat, 0.3, y, 0.05)
    x, d = rk4_step(parts, 0.3, (y[:1], y[1:].reshape(2, 2)), 0.05)
    assert isinstance(x, np.ndarray) and d.shape == (2, 2)
    np.testing.assert_array_equal(np.concatenate([x, d.ravel()]), a)
    np.testing.assert_array_equal(y, y_before)  # the input is not modified
