"""The linear plant's continuous loop (controllers.sim.continuous, flat_loop, events,
reference): fast rhs vs plain rhs, Jacobian, Radau vs RK4, determinism, divergence reporting
and argument checks."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from reference_impl import flat_loop_rhs

from controllers.errors import BadShape, ConfigError, SimulationDiverged
from controllers.graphs.graph import Graph
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains
from controllers.sim.continuous import ContinuousLoop, Trajectory
from controllers.sim.events import simulate
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.reference import simulate_reference
from controllers.triggers import make_trigger

MECHANISMS = ["dynamic", "static", "continuous", "relative", "periodic"]


def _vector_loop(seed: int = 4) -> ContinuousLoop:
    """A non-scalar loop (n1 = 2, n2 = 3, m = 2, N = 4) to exercise every index path."""
    rng = np.random.default_rng(seed)
    n, n1, n2, m = 4, 2, 3, 2
    system = LinearSystem.from_values(rng.normal(size=(n1, n1)), rng.normal(size=(n2, n1)),
                                      rng.normal(size=(n1, m)), rng.normal(size=(n2, m)))
    graph = Graph.from_edges(n, [(0, 1), (1, 2), (2, 3), (0, 2)], [0.5, 0, 0, 1.5],
                             [1.0, 2.0, 0.7, 0.3])
    gains = ObserverGains.from_values(system, n, rng.normal(size=(n, n1, n2)),
                                      rng.normal(size=(n, m, n2)), rng.normal(size=(n, m, n2)))
    return ContinuousLoop(system, graph, gains, CouplingGains(["sin(t)", 1.0, "cos(2*t)", 0.5]),
                      rng.normal(size=(n, m, m)), rng.normal(size=(n, n1)),
                      rng.normal(size=(n, m)), rng.normal(size=n1), rng.normal(size=(n, n1)),
                      rng.normal(size=(n, m)), rng.normal(size=(n, m, m)))


def _loops(paper):
    yield "paper", paper.continuous_loop()
    yield "vector", _vector_loop()


@pytest.mark.parametrize("mechanism", MECHANISMS)
def test_fast_rhs_equals_plain_rhs(paper, mechanism):
    rng = np.random.default_rng(7)
    for _, loop in _loops(paper):
        lp = FlatLoop(loop, make_trigger(mechanism, loop.n))
        for _ in range(5):
            y = rng.normal(size=lp.layout.size) * rng.uniform(0.1, 5.0)
            lp.set_held(rng.normal(size=lp.held.shape))
            t = float(rng.uniform(0, 10))
            fast, plain = lp.rhs(t, y), flat_loop_rhs(lp, t, y)
            # two orderings of the same sums: round-off only (measured <= 1.5e-14 on |f| ~ 50)
            np.testing.assert_allclose(fast, plain, rtol=1e-12, atol=1e-12)


def _assert_jacobian_is_the_central_difference(lp, t, y):
    J = lp.jac(t, y)
    fd = np.empty_like(J)
    for k in range(lp.layout.size):
        h = 1e-6 * max(1.0, abs(y[k]))
        e = np.zeros(lp.layout.size)
        e[k] = h
        fd[:, k] = (lp.rhs(t, y + e) - lp.rhs(t, y - e)) / (2 * h)
    # rhs is at most quadratic in y, so central differences are exact but for round-off
    # (~1e-16 |f| / h ~ 5e-9 measured, i.e. 2e-10 of max |J|)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("mechanism", MECHANISMS)
def test_jacobian_equals_central_differences(paper, mechanism):
    rng = np.random.default_rng(8)
    for _, loop in _loops(paper):
        lp = FlatLoop(loop, make_trigger(mechanism, loop.n))
        y = rng.normal(size=lp.layout.size)
        lp.set_held(rng.normal(size=lp.held.shape))
        t = 0.77
        _assert_jacobian_is_the_central_difference(lp, t, y)


@pytest.mark.parametrize("hold", ["model", "closed"])
@pytest.mark.parametrize("mechanism", MECHANISMS)
def test_model_hold_rhs_and_jacobian(paper, mechanism, hold):
    """Under the model hold the held values are state (h' = A h, read by the law and eps);
    under the closed hold also the pull points (r' = A r, h' = A h + k q (r - h))."""
    rng = np.random.default_rng(9)
    for _, loop in _loops(paper):
        loop = dataclasses.replace(loop, hold=hold)
        lp = FlatLoop(loop, make_trigger(mechanism, loop.n))
        assert ("h" in lp.layout.slices) == (mechanism != "continuous")  # nothing to hold there
        assert ("r" in lp.layout.slices) == (mechanism != "continuous" and hold == "closed")
        y = rng.normal(size=lp.layout.size) * 2.0
        t = 1.3
        np.testing.assert_allclose(lp.rhs(t, y), flat_loop_rhs(lp, t, y), rtol=1e-12, atol=1e-12)
        _assert_jacobian_is_the_central_difference(lp, t, y)


@pytest.mark.slow
def test_radau_agrees_with_rk4_reference(paper):
    loop = paper.continuous_loop()
    fast = simulate(loop, paper.trigger("static", threshold=0.02), 1.0, dt_out=1e-2)
    ref = simulate_reference(loop, paper.trigger("static", threshold=0.02), 1.0, h=1e-4,
                             dt_out=1e-2)
    assert fast.counts.tolist() == ref.counts.tolist() == [10, 0, 0, 3, 0]  # measured
    # measured: event times 1.6e-10 apart, states 1.3e-10 (Radau rtol 1e-9 vs RK4 h = 1e-4,
    # whose error ~h^4 |f''''| is of the same order); the bounds leave a factor ~500.
    for ea, eb in zip(fast.events, ref.events, strict=True):
        np.testing.assert_allclose(ea, eb, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(fast.t, ref.t)
    for name in ("x", "x0", "d", "xhat", "dhat", "Dhat", "held", "u"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-7,
                                   err_msg=name)


def test_same_seed_same_run_other_seed_other_run(paper):
    trig = {"threshold": 0.05}
    a = simulate(paper.continuous_loop(3), paper.trigger("static", **trig), 0.5, dt_out=1e-2)
    b = simulate(paper.continuous_loop(3), paper.trigger("static", **trig), 0.5, dt_out=1e-2)
    for f in dataclasses.fields(Trajectory):
        if f.name in ("events", "stats", "mechanism"):
            continue
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)
    for ea, eb in zip(a.events, b.events, strict=True):
        np.testing.assert_array_equal(ea, eb)
    assert a.counts.sum() > 0
    c = paper.continuous_loop(4)
    assert not np.array_equal(c.x_init, paper.continuous_loop(3).x_init)
    assert not np.array_equal(c.d_init, paper.continuous_loop(3).d_init)
    assert not np.array_equal(c.x0_init, paper.continuous_loop(3).x0_init)
    # the drawn initial states follow the scenario: uniform in [-2, 2]
    assert np.abs(c.x_init).max() <= 2.0 and np.abs(c.d_init).max() <= 2.0


def test_trajectory_records_what_it_says(paper):
    tr = simulate(paper.continuous_loop(), paper.trigger("dynamic"), 0.5, dt_out=1e-2)
    k = len(tr.t)
    assert k == 51 and tr.t[-1] == 0.5
    assert tr.x.shape == (k, 5, 1) and tr.Dhat.shape == (k, 5, 1, 1)
    assert tr.trigger_state.shape == (k, 5, 1)
    np.testing.assert_array_equal(tr.x[0], paper.continuous_loop().x_init)
    np.testing.assert_allclose(tr.trigger_state[0, :, 0], 0.1)  # eta0 of the paper preset
    # the leader is exact: x0(t) = exp(A t) x0(0)
    np.testing.assert_allclose(tr.x0[:, 0], np.exp(-12.0 * tr.t) * tr.x0[0, 0],
                               rtol=1e-6, atol=1e-12)
    assert set(tr.stats) >= {"method", "steps", "nfev", "restarts", "wall_s"}
    assert all(np.all(np.isfinite(getattr(tr, nm))) for nm in ("x", "xhat", "dhat", "Dhat"))


def _diverging_loop(paper) -> ContinuousLoop:
    """Follower 2 gets D = 1000 and no observer injection: d_2 ~ exp(1000 t) overflows by
    t = ln(1e308) / 1000 ~ 0.71 s; nothing reaches the others (no broadcasts)."""
    loop = paper.continuous_loop()
    D = loop.D.copy()
    D[2] = 1000.0
    G1, G2, P = (a.copy() for a in (loop.observer.G1, loop.observer.G2, loop.observer.P))
    for a in (G1, G2, P):
        a[2] = 0.0
    return dataclasses.replace(loop, D=D, observer=ObserverGains(G1, G2, P))


@pytest.mark.parametrize("method", ["RK45", "Radau"])
def test_divergence_names_time_and_agent(paper, method):
    loop = _diverging_loop(paper)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow inside the solver's trials
        with pytest.raises(SimulationDiverged, match=r"failed at t = 0\.70\d* s.*agent 2") as ei:
            simulate(loop, make_trigger("static", 5, threshold=1e300), 2.0, dt_out=1e-2,
                     method=method, rtol=1e-3, atol=1e-3)
    err = ei.value
    assert err.agent == 2
    assert 0.69 < err.time < 0.72  # measured 0.7038 (RK45), 0.7006 (Radau)
    part = err.partial
    assert isinstance(part, Trajectory)
    assert len(part.t) == 71 and part.t[-1] == pytest.approx(0.70)  # all grid points so far
    assert np.all(np.isfinite(part.x)) and np.abs(part.d[-1, 2, 0]) > 1e250
    assert np.abs(part.x[-1, [0, 1, 3, 4]]).max() < 10.0  # the others are unaffected


def test_reference_divergence_names_time_and_agent(paper):
    loop = _diverging_loop(paper)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(SimulationDiverged, match=r"non-finite at t = 0\.704 s \(d of agent 2\)"
                           ) as ei:
            simulate_reference(loop, make_trigger("static", 5, threshold=1e300), 2.0, h=1e-3,
                               dt_out=1e-2)
    assert ei.value.agent == 2 and ei.value.time == pytest.approx(0.704)
    assert len(ei.value.partial.t) == 71 and np.all(np.isfinite(ei.value.partial.d))


def test_argument_errors(paper):
    loop = paper.continuous_loop()
    trig = paper.trigger("static")
    with pytest.raises(ConfigError, match=r"t_end = 1.0 must be a positive multiple of "
                                          r"dt_out = 0.3"):
        simulate(loop, trig, 1.0, dt_out=0.3)
    with pytest.raises(ConfigError, match="must be a positive multiple"):
        simulate_reference(loop, trig, 1.0, h=1e-3, dt_out=0.3)
    with pytest.raises(ConfigError, match=r"dt_out = 0.001 must be a multiple of h = 0.0003"):
        simulate_reference(loop, trig, 1.0, h=3e-4, dt_out=1e-3)
    with pytest.raises(ConfigError, match="unknown method 'Euler'; valid: Radau, DOP853"):
        simulate(loop, trig, 1.0, method="Euler")
    with pytest.raises(BadShape):  # a trigger for 3 agents, the loop has 5
        simulate(loop, make_trigger("static", 3), 1.0)
    with pytest.raises(ConfigError, match=r"x_init must have shape \(5, 1\), got shape \(4, 1\)"):
        dataclasses.replace(loop, x_init=np.zeros((4, 1)))
