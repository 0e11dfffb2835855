"""The broadcast medium: holds (zero-order, model), and an imperfect channel (loss, delay,
a failed radio), against plain per-agent bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from controllers.errors import ConfigError, UnknownName
from controllers.graphs.graph import Graph, ring_edges
from controllers.network.channel import Channel, ChannelConfig
from controllers.network.fixed import Network
from controllers.network.holds import (
    HOLD_NAMES,
    ClosedLoopHold,
    Hold,
    ModelHold,
    ZeroOrderHold,
    make_hold,
)

A_ROT = 0.4 * np.array([[0.0, -1.0], [1.0, 0.0]])  # the loop scenario's kind of A
A_DECAY = -0.2 * np.eye(2)


def _ring(n=5):
    return Graph.from_edges(n, ring_edges(n), np.r_[1.0, np.zeros(n - 1)])


@pytest.mark.parametrize("A", [A_ROT, A_DECAY, np.array([[-12.0]])])
def test_model_hold_is_the_matrix_exponential_to_round_off(A):
    hold = ModelHold(A)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, A.shape[0]))
    for tau in (0.0, 0.02, 0.37, 3.0):
        want = np.array([expm(A * tau) @ xi for xi in x])  # plain, per agent
        np.testing.assert_allclose(hold.propagate(x, tau), want, rtol=1e-13, atol=1e-15)
    # k steps of dt in place equal one jump of k dt to round-off
    y = x.copy()
    for _ in range(500):
        hold.propagate_inplace(y, 0.02)
    np.testing.assert_allclose(y, x @ expm(A * 10.0).T, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(ZeroOrderHold().propagate(x, 5.0), x)


def test_hold_names_are_checked():
    # the wording names the valid holds (what a user who mistyped one needs)
    with pytest.raises(UnknownName, match="unknown hold 'foh'; valid holds: zoh, model, closed$"):
        make_hold("foh", A_DECAY)
    with pytest.raises(UnknownName, match="needs the agents' nominal model A") as ei:
        make_hold("model", None)
    assert ei.value.valid == ("zoh",)


def test_holds_declare_their_capabilities_on_the_type():
    """What a caller may ask of a hold is an attribute of its type, the same for every
    instance; a hold class that forgets one is refused when it is defined."""
    kinds = (ZeroOrderHold, ModelHold, ClosedLoopHold)
    assert tuple(k.name for k in kinds) == HOLD_NAMES
    assert [(k.moves, k.carries_pull) for k in kinds] == [(False, False), (True, False),
                                                          (True, True)]
    assert all(issubclass(k, Hold) for k in kinds)
    with pytest.raises(TypeError):
        Hold()  # abstract
    with pytest.raises(TypeError, match="must declare 'moves'"):
        type("Vague", (Hold,), {"name": "vague"})


def test_model_hold_in_the_network_propagates_each_senders_last_broadcast():
    g = _ring(4)
    x0 = np.arange(8.0).reshape(4, 2)
    net = Network(g, x0, hold=ModelHold(A_ROT))
    dt, sent_at, sent = 0.02, np.zeros(4), x0.copy()
    rng = np.random.default_rng(1)
    for k in range(60):
        t = k * dt
        fire = rng.random(4) < 0.1
        xhat = rng.normal(size=(4, 2))
        net.broadcast_inplace(t, fire, xhat)
        sent_at[fire], sent[fire] = t, xhat[fire]
        for j in range(4):  # the value held of j is expm(A (t - t_k^j)) xhat_j(t_k^j)
            np.testing.assert_allclose(net.held[j], expm(A_ROT * (t - sent_at[j])) @ sent[j],
                                       rtol=1e-11, atol=1e-13)
        net.advance_inplace(dt)
    assert net.ideal and net.views is None


def _drive(net, steps=300, dt=0.02, p_fire=0.3, seed=3, n1=2):
    """Random broadcasts; returns the log of (t, fire, xhat) and the views seen each step."""
    rng = np.random.default_rng(seed)
    log, views = [], []
    for k in range(steps):
        t = k * dt
        fire = rng.random(net.graph.n) < p_fire
        xhat = rng.normal(size=(net.graph.n, n1))
        net.broadcast_inplace(t, fire, xhat)
        log.append((t, fire, xhat))
        views.append(None if net.views is None else net.views.copy())
        net.advance_inplace(dt)
    return log, views


def test_a_lossless_delay_free_channel_holds_what_the_ideal_one_holds():
    g = _ring(5)
    x0 = np.zeros((5, 2))
    for hold in (ZeroOrderHold(), ModelHold(A_ROT)):
        ideal = Network(g, x0, hold=hold)
        # a radio failure far beyond the run makes the channel non-ideal but changes nothing
        lossless = Network(g, x0, hold=hold, channel=ChannelConfig(fail_robot=0,
                                                                   fail_time=1e9))
        _drive(ideal)
        _drive(lossless)
        np.testing.assert_allclose(lossless.held, ideal.held, rtol=0, atol=1e-12)
        for i in range(5):
            for j in g.neighbours(i):
                np.testing.assert_allclose(lossless.views[i, j], ideal.held[j], atol=1e-12)
        np.testing.assert_array_equal(lossless.counts, ideal.counts)
        np.testing.assert_array_equal(lossless.received, ideal.received)


def test_with_loss_each_receiver_holds_the_last_copy_it_was_delivered():
    g = _ring(5)
    net = Network(g, np.zeros((5, 2)), channel=ChannelConfig(loss=0.4, seed=7))
    log, views = _drive(net)
    # replay with the channel's own draws: a second channel of the same seed
    ch = Channel(ChannelConfig(loss=0.4, seed=7), 5)
    last = np.zeros((5, 5, 2))
    delivered = np.zeros((5, 5), int)
    for k, (t, fire, xhat) in enumerate(log):
        for j in np.flatnonzero(fire):
            rx = g.neighbours(j)
            ok, _ = ch.deliveries(j, rx, t)
            for i in rx[ok]:
                last[i, j] = xhat[j]
                delivered[i, j] += 1
        for i in range(5):
            for j in g.neighbours(i):
                np.testing.assert_array_equal(views[k][i, j], last[i, j])
    np.testing.assert_array_equal(net.received, delivered)
    sent_copies = sum(int(f[j]) * len(g.neighbours(j)) for _, f, _ in log for j in range(5))
    lost = 1 - delivered.sum() / sent_copies
    assert 0.35 < lost < 0.45, lost  # 1500-odd copies: 0.4 +- 3 standard deviations
    # the sender does not know who missed it: its own held value is what it sent
    t, fire, xhat = log[-1]
    assert all(np.array_equal(net.held[j], xhat[j]) for j in np.flatnonzero(fire))


def test_a_delayed_copy_is_not_used_before_it_arrives_and_never_out_of_order():
    g = _ring(3)
    cfg = ChannelConfig(delay=0.05, jitter=0.1, seed=2)
    net = Network(g, np.full((3, 1), -1.0), channel=cfg)
    dt = 0.01
    prev = net.views[:, :, 0].copy()
    lags = []
    for k in range(400):
        t = k * dt
        fire = np.array([k % 3 == 0, k % 7 == 0, False])
        net.broadcast_inplace(t, fire, np.full((3, 1), float(k)))  # the value: its send step
        v = net.views[:, :, 0]
        for i in range(3):
            for j in g.neighbours(i):
                if v[i, j] >= 0:  # a copy sent at step v[i, j] is in use at step k
                    lags.append(t - v[i, j] * dt)
        # in order: a receiver's copy of j only ever moves forward in send time
        assert np.all(v >= prev)
        prev = v.copy()
        net.advance_inplace(dt)
    lags = np.array(lags)
    assert lags.min() >= cfg.delay - 1e-9  # never used before it arrived
    assert net.received[:, 2].sum() == 0 and net.received[0, 1] > 0


def test_a_failed_radio_sends_nothing_after_its_failure_and_still_hears():
    g = _ring(4)
    cfg = ChannelConfig(fail_robot=1, fail_time=0.5)
    net = Network(g, np.zeros((4, 2)), channel=cfg)
    log, views = _drive(net, steps=100, p_fire=0.5)
    assert max(net.instants[1]) < 0.5 and len(net.instants[1]) > 1
    # nobody's copy of robot 1 changes after 0.5 s; robot 1 still receives its neighbours
    k_fail = 25
    for k in range(k_fail + 1, 100):
        np.testing.assert_array_equal(views[k][:, 1], views[k_fail][:, 1])
    assert net.received[1, 0] > net.received[0, 1] > 0


def test_loss_and_delay_draws_are_reproducible_from_the_seed():
    g = _ring(5)
    runs = []
    for seed in (11, 11, 12):
        net = Network(g, np.zeros((5, 2)), channel=ChannelConfig(
            loss=0.3, burst=4.0, delay=0.02, jitter=0.05, seed=seed))
        _, views = _drive(net)
        runs.append((net.received, views[-1]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_bursts_have_the_asked_loss_rate_and_mean_length():
    loss, burst = 0.2, 5.0
    ch = Channel(ChannelConfig(loss=loss, burst=burst, seed=0), 2)
    ok = np.array([ch.deliveries(0, np.array([1]), float(k))[0][0] for k in range(40000)])
    assert abs((~ok).mean() - loss) < 0.02  # measured 0.199
    lost_runs = np.diff(np.flatnonzero(np.diff(np.r_[1, ok.astype(int), 1])))[::2]
    assert abs(lost_runs.mean() - burst) < 0.5  # geometric runs of mean 1 / P(bad -> good)


@pytest.mark.parametrize("kw, match", [
    ({"loss": 1.0}, r"loss must be a probability in \[0, 1\)"),
    ({"loss": float("nan")}, "loss must be"),
    ({"burst": 0.5}, "burst must be a mean burst length >= 1"),
    ({"delay": -0.1}, "delay must be a delay >= 0"),
    ({"loss": 0.9, "burst": 2.0}, "impossible for a Gilbert-Elliott channel"),
    ({"fail_robot": 1}, "fail_robot and fail_time go together"),
    ({"fail_robot": -1, "fail_time": 1.0}, "fail_robot must be a follower index"),
    ({"seed": -3}, "seed must be a whole number"),
])
def test_bad_channel_settings_are_refused_by_name(kw, match):
    with pytest.raises(ConfigError, match=match):
        ChannelConfig(**kw)


def test_a_failed_robot_outside_the_team_is_refused():
    with pytest.raises(ConfigError, match="fail_robot = 9 is outside the team 0..4"):
        Network(_ring(5), np.zeros((5, 2)), channel=ChannelConfig(fail_robot=9, fail_time=1.0))


def test_held_is_one_read_only_view_that_shows_every_broadcast_also_after_a_copy():
    import copy
    import pickle

    g = Graph.from_edges(3, ring_edges(3), pinning=[1.0, 0.0, 0.0])
    net = Network(g, np.zeros((3, 2)))
    held = net.held
    assert net.held is held and not held.flags.writeable
    with pytest.raises(ValueError):
        held[0, 0] = 1.0
    net.broadcast_inplace(0.1, np.array([False, True, False]), np.ones((3, 2)))
    np.testing.assert_array_equal(held, [[0, 0], [1, 1], [0, 0]])  # the view shows it
    net.broadcast_inplace(0.2, np.zeros(3, dtype=bool), np.full((3, 2), 5.0))  # nobody
    np.testing.assert_array_equal(net.held, [[0, 0], [1, 1], [0, 0]])
    assert net.counts.tolist() == [0, 1, 0] and net.instants[1] == [0.0, 0.1]
    for twin in (copy.deepcopy(net), pickle.loads(pickle.dumps(net))):
        twin.broadcast_inplace(0.3, np.array([True, False, False]), np.full((3, 2), 2.0))
        np.testing.assert_array_equal(twin.held, [[2, 2], [1, 1], [0, 0]])
        assert not twin.held.flags.writeable
    np.testing.assert_array_equal(net.held, [[0, 0], [1, 1], [0, 0]])  # the original kept
