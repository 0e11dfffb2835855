"""The closed-loop hold: a broadcast carries the sender's pull point, and its holders predict
the sender's return to it. Checked against plain per-agent integration, in the network (ideal
and lossy), in the sampled loop and in the linear plant's continuous simulator, and the names
refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from linear_plant import LinearPlant
from scipy.linalg import expm

from controllers.errors import BadShape, ConfigError, UnknownName
from controllers.graphs.graph import Graph, ring_edges
from controllers.model.gains import CouplingGains
from controllers.model.leader import Leader
from controllers.network.channel import ChannelConfig
from controllers.network.fixed import Network
from controllers.network.holds import ClosedLoopHold, make_hold
from controllers.observer.adaptive import Observer
from controllers.sim.loop import SampledLoop
from scenarios.linear import load_linear_scenario, parse

A_ROT = 0.4 * np.array([[0.0, -1.0], [1.0, 0.0]])
A_DECAY = -0.2 * np.eye(2)


def _graph(n=5):
    return Graph.from_edges(n, ring_edges(n), np.r_[1.0, 0.0, 1.0, np.zeros(n - 3)])


def _rk4(f, y, t, tau, steps=2000):
    h = tau / steps
    for k in range(steps):
        s = t + k * h
        k1 = f(s, y)
        k2 = f(s + h / 2, y + h / 2 * k1)
        k3 = f(s + h / 2, y + h / 2 * k2)
        k4 = f(s + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


@pytest.mark.parametrize("A", [A_ROT, A_DECAY])
@pytest.mark.parametrize("gain", [0.8, "sin(t)/2 + 0.3"])
@pytest.mark.slow
def test_the_pair_is_the_integral_of_the_predicted_closed_loop(A, gain):
    """Per agent, plainly: h' = A h + k(t) q (r - h), r' = A r (RK4, 2000 steps), against the
    closed form (matrix exponential and the gain's integral by Gauss-Legendre)."""
    g = _graph()
    gains = CouplingGains([gain] * g.n)
    hold = ClosedLoopHold(A, g, gains)
    q = g.adjacency.sum(1) + g.pinning
    rng = np.random.default_rng(0)
    h, r = rng.normal(size=(g.n, 2)), rng.normal(size=(g.n, 2))
    t, tau = 0.7, 1.3
    got_h, got_r = h.copy(), r.copy()
    for k in range(65):  # 65 control steps of 0.02 s
        hold.propagate_pair_inplace(got_h, got_r, t + k * 0.02, 0.02)
    for i in range(g.n):
        def f(s, y, i=i):
            hh, rr = y[:2], y[2:]
            return np.r_[A @ hh + gains(s)[i] * q[i] * (rr - hh), A @ rr]
        want = _rk4(f, np.r_[h[i], r[i]], t, tau)
        np.testing.assert_allclose(got_h[i], want[:2], rtol=0, atol=1e-11)
        np.testing.assert_allclose(got_r[i], want[2:], rtol=0, atol=1e-11)
    # one jump of 1.3 s for one sender equals the 65 steps
    one_h, one_r = hold.propagate_pair(h[2], r[2], 2, t, tau)
    np.testing.assert_allclose(one_h, got_h[2], atol=1e-12)
    np.testing.assert_allclose(one_r, r[2] @ expm(A * tau).T, atol=1e-12)


def test_the_prediction_is_the_senders_own_law_while_nobody_else_broadcasts():
    """The team in consensus on the leader, agent 1 broadcasts 5 cm off. Nobody else
    broadcasts, so what its holders predict, h_1, must be the motion of an agent that
    follows the law (3.15) exactly: h_1' = A h_1 + u_1 with u_1 the ConsensusLaw's input from
    the held values (checked by central differences on a 1 ms grid: error O(dt^2))."""
    from controllers.law.consensus import ConsensusLaw
    from controllers.model.system import LinearSystem

    g, A = _graph(), A_ROT
    gains = CouplingGains([0.9] * g.n)
    system = LinearSystem.from_values(A, np.eye(2), np.eye(2), np.zeros((2, 2)))
    law = ConsensusLaw(system, g, gains, compensate=False)
    x0 = np.array([1.0, -0.5])
    net = Network(g, np.tile(x0, (g.n, 1)), hold=ClosedLoopHold(A, g, gains), x0=x0)
    fire = np.arange(g.n) == 1
    xhat = np.tile(x0, (g.n, 1))
    xhat[1] += [0.05, -0.03]
    net.broadcast_inplace(0.0, fire, xhat, x0)
    np.testing.assert_allclose(net.pull[1], x0, atol=1e-15)  # its neighbours sit on x0
    dt, held, lead = 1e-3, [], []
    for k in range(2001):
        held.append(net.held.copy())
        lead.append(expm(A * k * dt) @ x0)
        net.advance_inplace(dt)
    held = np.array(held)
    worst = 0.0
    for k in range(1, 2000, 37):
        rate = (held[k + 1, 1] - held[k - 1, 1]) / (2 * dt)
        u = law(k * dt, held[k], lead[k], np.zeros((g.n, 2)))
        worst = max(worst, float(np.abs(rate - (A @ held[k, 1] + u[1])).max()))
        # the silent agents are held exactly on the leader
        np.testing.assert_allclose(held[k, [0, 2, 3, 4]], np.tile(lead[k], (4, 1)), atol=1e-12)
    assert worst < 1e-6
    # and the prediction goes home: agent 1 (two neighbours, not pinned: q = 2) keeps
    # exp(-k q 2 s) = exp(-3.6) of its 5.8 cm offset
    off = np.linalg.norm(held[-1, 1] - lead[-1])
    assert off == pytest.approx(np.linalg.norm([0.05, -0.03]) * np.exp(-0.9 * 2 * 2.0), rel=1e-9)


def test_a_lossless_delay_free_channel_holds_what_the_ideal_one_holds_with_pulls():
    g = _graph()
    gains = CouplingGains(["1 + sin(t)/3"] * g.n)
    hold = ClosedLoopHold(A_ROT, g, gains)
    x0 = np.array([0.3, 0.1])
    team = np.random.default_rng(2).normal(size=(g.n, 2))
    ideal = Network(g, team, hold=hold, x0=x0)
    lossless = Network(g, team, hold=hold, x0=x0,
                       channel=ChannelConfig(fail_robot=0, fail_time=1e9))
    rng = np.random.default_rng(3)
    for k in range(300):
        t = 0.02 * k
        fire = rng.random(g.n) < 0.2
        xhat = rng.normal(size=(g.n, 2))
        lead = expm(A_ROT * t) @ x0
        for net in (ideal, lossless):
            net.broadcast_inplace(t, fire, xhat, lead)
            net.advance_inplace(0.02)
    np.testing.assert_allclose(lossless.held, ideal.held, atol=1e-12)
    np.testing.assert_allclose(lossless.pull, ideal.pull, atol=1e-12)
    for i in range(g.n):
        for j in g.neighbours(i):
            np.testing.assert_allclose(lossless.views[i, j], ideal.held[j], atol=1e-12)


def test_a_late_copy_lands_propagated_from_its_send_time():
    """A 0.1 s delay: the receiver's copy, once landed, is what it would hold had it heard
    the broadcast at once (the pair propagated from the send time)."""
    g = _graph()
    gains = CouplingGains(["1 + sin(t)/3"] * g.n)
    hold = ClosedLoopHold(A_DECAY, g, gains)
    x0 = np.array([0.3, 0.1])
    team = np.zeros((g.n, 2))
    ideal = Network(g, team, hold=hold, x0=x0)
    late = Network(g, team, hold=hold, x0=x0, channel=ChannelConfig(delay=0.1))
    fire = np.arange(g.n) == 2
    xhat = np.full((g.n, 2), 0.04)
    for net in (ideal, late):
        net.broadcast_inplace(0.0, fire, xhat, x0)
    for _ in range(5):  # 0.1 s
        for net in (ideal, late):
            net.advance_inplace(0.02)
    for i in g.neighbours(2):
        np.testing.assert_allclose(late.views[i, 2], ideal.held[2], atol=1e-12)


def _paper_sampled(hold, threshold=1e-4, **replace):
    sc = load_linear_scenario("paper")
    lp = dataclasses.replace(sc.continuous_loop(), **replace)
    plant = LinearPlant(sc.system, sc.D, lp.x_init, lp.d_init)
    obs = Observer(sc.system, sc.observer, lp.xhat_init, lp.dhat_init, lp.Dhat_init)
    return sc, SampledLoop(plant, obs, sc.trigger("static", threshold=threshold), lp.law(),
                           Leader(sc.system.A, lp.x0_init), 1e-3,
                           hold=make_hold(hold, sc.system.A, lp.graph, lp.coupling))


@pytest.mark.slow
def test_a_team_in_consensus_sends_nothing_under_the_closed_hold():
    """The linear plant, sampled at 1 ms, with its time-varying gains: every agent on the
    leader with exact estimates and no disturbance. The closed hold predicts that (every pull
    point is the leader) and sends nothing over 10 s; the zero-order hold sends."""
    sc = load_linear_scenario("paper")
    n = sc.n
    ones, zeros = np.ones((n, 1)), np.zeros((n, 1))
    kw = dict(x_init=ones, x0_init=np.ones(1), xhat_init=ones, d_init=zeros,
              dhat_init=zeros, Dhat_init=np.zeros((n, 1, 1)))
    sent = {}
    for hold in ("zoh", "closed"):
        _, loop = _paper_sampled(hold, **kw)
        for _ in range(10_000):
            loop.step()
        sent[hold] = int(loop.network.counts.sum())
    assert sent["closed"] == 0 < sent["zoh"]


def test_closed_hold_errors_and_where_it_is_read():
    with pytest.raises(UnknownName) as ei:
        make_hold("foh", A_DECAY)
    assert ei.value.name == "foh" and ei.value.valid == ("zoh", "model", "closed")
    with pytest.raises(UnknownName, match="needs the law's graph and coupling gains") as ei:
        make_hold("closed", A_DECAY)  # the closed hold is made whole, or not at all
    assert ei.value.valid == ("zoh", "model")
    with pytest.raises(BadShape):
        ClosedLoopHold(A_DECAY, _graph(), CouplingGains([1.0] * 4))
    with pytest.raises(ConfigError, match="needs the leader's x0"):
        Network(_graph(), np.zeros((5, 2)),
                hold=ClosedLoopHold(A_DECAY, _graph(), CouplingGains([1.0] * 5)))
    from scenarios import load
    data = load("paper")
    with pytest.raises(ConfigError, match=r"\[network\] unknown hold 'clozed'; valid "
                                          r"holds: zoh, model, closed"):
        parse({**data, "network": {"hold": "clozed"}})
    assert parse({**data, "network": {"hold": "closed"}}).continuous_loop().hold == "closed"


def test_the_sampled_loop_refuses_a_closed_hold_that_predicts_another_law():
    """The closed hold predicts the law it was made from: one made from another graph (or
    other gains) than the loop's law is refused before anything runs."""
    from controllers.errors import BadValue

    sc = load_linear_scenario("paper")
    lp = sc.continuous_loop()
    plant = LinearPlant(sc.system, sc.D, lp.x_init, lp.d_init)
    obs = Observer(sc.system, sc.observer, lp.xhat_init, lp.dhat_init, lp.Dhat_init)
    other_gains = CouplingGains([1.0] * sc.n)
    for graph, gains in ((_graph(), lp.coupling), (lp.graph, other_gains)):
        with pytest.raises(BadValue, match="predicts a law of another graph"):
            SampledLoop(plant, obs, sc.trigger("static"), lp.law(),
                        Leader(sc.system.A, lp.x0_init), 1e-3,
                        hold=ClosedLoopHold(sc.system.A, graph, gains))


# -- the linear plant's continuous simulator ------------------------------------------------------
def test_continuous_closed_hold_propagates_as_the_closed_form_between_events():
    """No event for 0.1 s (a threshold nobody reaches), estimates and leader off consensus:
    the pairs (h, r) the ODE carries, with the paper's time-varying gains, equal
    ClosedLoopHold's closed form from t = 0 (with A = -12 the values fall from O(1) to
    O(1e-1) in 0.1 s; measured 2e-14 for both the RK4 reference at h = 1e-4 and Radau)."""
    import dataclasses

    from controllers.sim.events import simulate
    from controllers.sim.flat_loop import FlatLoop
    from controllers.sim.integrate import rk4_step

    sc = load_linear_scenario("paper")
    base = sc.continuous_loop(hold="closed")
    loop = dataclasses.replace(base, x0_init=np.array([0.7]), xhat_init=np.random.default_rng(
        2).normal(size=base.xhat_init.shape))
    assert base.coupling.constant is None  # the gains vary in time: Gauss-Legendre is tested
    lp = FlatLoop(loop, sc.trigger("static", threshold=1e6))
    y0 = lp.initial()
    h0, r0 = lp.layout.view(y0, "h").copy(), lp.layout.view(y0, "r").copy()
    # the pull points at t = 0: (sum_j a_ij h_j + gamma_i x0) / q_i, as the module computes
    hold = ClosedLoopHold(loop.system.A, loop.graph, loop.coupling)
    idx = np.arange(loop.n)
    np.testing.assert_allclose(r0, hold.pull(h0, None, loop.x0_init, idx), atol=1e-15)
    assert np.abs(r0 - h0).max() > 0.5  # the agents are far from where they are pulled
    y, dt = y0, 1e-4
    for k in range(1000):
        y = rk4_step(lp.rhs, k * dt, y, dt)
    want_h, want_r = hold.propagate_pair(h0, r0, idx, 0.0, 0.1)
    assert np.abs(want_h - h0).max() > 1.0
    np.testing.assert_allclose(lp.layout.view(y, "h"), want_h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lp.layout.view(y, "r"), want_r, rtol=0, atol=1e-12)
    tr = simulate(loop, sc.trigger("static", threshold=1e6), 0.1, dt_out=0.05)
    assert tr.counts.sum() == 0
    np.testing.assert_allclose(tr.held[-1], want_h, rtol=0, atol=1e-8)


@pytest.mark.slow
def test_continuous_closed_hold_radau_agrees_with_rk4_reference_and_pulls_at_broadcasts():
    from controllers.sim.events import simulate
    from controllers.sim.flat_loop import FlatLoop
    from controllers.sim.reference import simulate_reference

    sc = load_linear_scenario("paper")
    loop = sc.continuous_loop(hold="closed")
    trig = dict(threshold=0.005)
    fast = simulate(loop, sc.trigger("static", **trig), 1.0, dt_out=1e-2)
    ref = simulate_reference(loop, sc.trigger("static", **trig), 1.0, h=1e-4, dt_out=1e-2)
    # measured: [21, 0, 0, 11, 0] for both, event times 4e-10 apart, states 7e-11
    assert fast.counts.tolist() == ref.counts.tolist() and fast.counts.sum() > 10
    for ea, eb in zip(fast.events, ref.events, strict=True):
        np.testing.assert_allclose(ea, eb, rtol=0, atol=1e-7)
    for name in ("x", "xhat", "held", "u"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-7,
                                   err_msg=name)
    # a broadcast sets the senders' h to xhat and r to their pull from the new h; others keep
    lp = FlatLoop(loop, sc.trigger("static", **trig))
    y = np.random.default_rng(4).normal(size=lp.layout.size)
    fire = np.array([True, False, True, False, False])
    y2 = lp.broadcast(y, fire)
    h2 = lp.layout.view(y2, "h")
    np.testing.assert_array_equal(h2[fire], lp.layout.view(y, "xhat")[fire])
    pulls = ClosedLoopHold(loop.system.A, loop.graph, loop.coupling).pull(
        h2, None, lp.layout.view(y, "x0"), np.flatnonzero(fire))
    np.testing.assert_allclose(lp.layout.view(y2, "r")[fire], pulls, atol=1e-14)
    np.testing.assert_array_equal(lp.layout.view(y2, "r")[~fire], lp.layout.view(y, "r")[~fire])


@pytest.mark.parametrize("A", [-0.2 * np.eye(2), np.array([[-0.3, 0.1], [0.0, -0.5]])])
@pytest.mark.parametrize("gain", [0.8, "1 + sin(t)/4"])
def test_the_pair_in_place_is_its_closed_form_bit_for_bit(A, gain):
    """propagate_pair_inplace (the decay and a diagonal transition spread to the values' shape
    once, kept while they are the cached ones) against _carried, the closed form on new
    arrays: the same bits for a sender's own values (N, n1) and every receiver's (N, N, n1),
    step after step, alternating shapes; constant and time-varying gains."""
    g = _graph()
    n = g.n
    hold = ClosedLoopHold(A, g, CouplingGains([gain] * n))
    rng = np.random.default_rng(6)
    for shape in ((n, 2), (n, n, 2), (n, 2), (n, 2)):
        for t in (0.0, 0.02, 0.04):
            h, r = rng.normal(size=shape), rng.normal(size=shape)
            f = hold.decay(t, 0.02)
            want = hold._carried(h, r, f[:, None], 0.02)
            hold.propagate_pair_inplace(h, r, t, 0.02)
            assert h.tobytes() == want[0].tobytes() and r.tobytes() == want[1].tobytes()
