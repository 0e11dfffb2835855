"""The radio's link model (controllers.network.radio), the graph in force
(controllers.graphs.topology) and the law, holds and triggers on a graph that changes
(controllers.network.switching), on hand-made cases and the linear plant."""

from __future__ import annotations

import numpy as np
import pytest
from linear_plant import LinearPlant
from reference_impl import reachable_plain, weighted_agent_input

from controllers.errors import BadShape, BadValue, ConfigError, UnknownName
from controllers.graphs.graph import Graph, complete_edges
from controllers.graphs.topology import Topology
from controllers.law.consensus import disagreement_weighted
from controllers.model.leader import Leader
from controllers.network.radio import PathLoss, Radio, RadioConfig, ln
from controllers.observer.adaptive import Observer
from controllers.sim.loop import SampledLoop
from controllers.triggers import make_trigger


# -- the graph in force ------------------------------------------------------------------
def test_topology_may_be_directed_disconnected_or_unpinned():
    w = np.zeros((4, 4))
    w[1, 0] = w[2, 1] = 1.0  # 0 -> 1 -> 2 one way; 3 alone
    topo = Topology(w, [1.0, 0, 0, 0])
    assert topo.directed and topo.n_links == 2
    np.testing.assert_array_equal(topo.reachable_from_leader(), [True, True, True, False])
    assert not topo.has_rooted_spanning_tree()
    np.testing.assert_allclose(topo.laplacian.sum(axis=1), 0.0)
    np.testing.assert_array_equal(topo.degree, [1.0, 1.0, 1.0, 0.0])
    w[3, 2] = 0.5
    assert Topology(w, [1.0, 0, 0, 0]).has_rooted_spanning_tree()
    assert not Topology(w, np.zeros(4)).reachable_from_leader().any()  # nobody pinned
    with pytest.raises(BadValue, match="does not hear itself"):
        Topology(np.eye(2), [1.0, 0.0])
    with pytest.raises(BadShape):
        Topology(np.zeros((2, 2)), [1.0])


def test_reachability_against_a_per_node_search():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 9))
        hears = rng.random((n, n)) < 0.25
        np.fill_diagonal(hears, False)
        pinned = rng.random(n) < 0.2
        topo = Topology(hears.astype(float), pinned.astype(float))
        np.testing.assert_array_equal(topo.reachable_from_leader(),
                                      reachable_plain(hears, pinned))


# -- link geometry -----------------------------------------------------------------------
def _line(xs, z=0.5):
    return np.array([[x, 0.0, z] for x in xs], dtype=float)


def _radio(n=3, **kw):
    g = Graph.from_edges(n, complete_edges(n), np.r_[1.0, np.zeros(n - 1)])
    return Radio(RadioConfig(**kw), g.adjacency, g.pinning), g


def test_out_of_range_drops_a_link_and_hysteresis_holds_it_at_the_edge():
    radio, _ = _radio(2, range=2.0, hysteresis=0.3)
    hears = [radio.update(_line([0.0, d])).topology.hears[1, 0]
             for d in (1.0, 2.2, 2.29, 2.31, 2.2, 2.01, 1.99)]
    # up inside 2 m; stays up to 2.3 m; drops beyond; comes back only inside 2 m again
    assert hears == [True, True, True, False, False, False, True]
    radio, _ = _radio(2, range=2.0, hysteresis=0.3)
    assert not radio.update(_line([0.0, 2.2])).topology.hears[1, 0]  # starts outside


def test_unequal_ranges_give_one_direction_only():
    radio, _ = _radio(2, range=[3.0, 1.0], hysteresis=0.0)
    topo = radio.update(_line([0.0, 2.0])).topology
    # robot 0 reaches 3 m, so 1 hears 0; robot 1 reaches 1 m, so 0 does not hear 1
    assert topo.hears[1, 0] and not topo.hears[0, 1]
    assert topo.directed


def test_a_blocked_line_of_sight_drops_the_link_and_only_with_line_of_sight_on():
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[0, 2] = blocked[2, 0] = True
    radio, _ = _radio(3, range=10.0, line_of_sight=True)
    links = radio.update(_line([0.0, 1.0, 2.0]), blocked)
    assert not links.topology.hears[0, 2] and not links.topology.hears[2, 0]
    assert links.topology.hears[0, 1] and links.in_range[0, 2] and not links.clear[0, 2]
    radio, _ = _radio(3, range=10.0)  # line of sight off: the ridge does not matter
    assert radio.update(_line([0.0, 1.0, 2.0]), blocked).topology.hears[0, 2]


def test_the_leaders_pin_is_a_link_to_a_base_station():
    radio, _ = _radio(3, base=(0.0, 0.0, 0.5), base_range=1.5, hysteresis=0.0)
    links = radio.update(_line([1.0, 3.0, 0.5]))
    # only robot 0 is pinned in the configured graph: the base does not pin anyone else
    np.testing.assert_array_equal(links.topology.pins, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(radio.update(_line([2.0, 3.0, 0.5])).topology.pins, 0.0)


def test_only_configured_links_come_up():
    g = Graph.from_edges(3, [(0, 1), (1, 2)], [1.0, 0.0, 0.0])
    radio = Radio(RadioConfig(range=100.0), g.adjacency, g.pinning)
    assert not radio.update(_line([0.0, 1.0, 2.0])).topology.hears[0, 2]


@pytest.mark.parametrize("kw,match", [
    ({"range": 0.0}, "range must be finite and > 0"),
    ({"range": float("inf")}, "range must be finite and > 0"),
    ({"range": [1.0, -2.0]}, "range must be finite and > 0"),
    ({"hysteresis": -0.1}, "hysteresis must be a finite margin >= 0"),
    ({"base": (0, 0, 0)}, "base and base_range go together"),
    ({"link_timeout": -1.0}, "link_timeout must be a time >= 0"),
])
def test_bad_radio_values_are_refused(kw, match):
    with pytest.raises(ConfigError, match=match):
        RadioConfig(**kw)
    with pytest.raises(UnknownName, match="valid: wait, broadcast"):
        RadioConfig(link_up="sometimes")


# -- the path-loss model -----------------------------------------------------------------
def test_ln_is_the_natural_logarithm():
    x = np.concatenate([np.geomspace(1e-300, 1e300, 2001), [1.0, 2.0, 0.5, 10.0]])
    np.testing.assert_allclose(ln(x), np.log(x), rtol=4e-16, atol=1e-300)
    assert ln(np.array([1.0]))[0] == 0.0


def test_packet_error_rate_follows_the_log_distance_model():
    pl = PathLoss(exponent=3.0, tx_power=-20.0, sensitivity=-85.0, shadowing=0.0)
    d50 = pl.median_distance()
    assert d50 == pytest.approx(10 ** (25 / 30))  # (P_t - PL0 - S) / (10 n) decades
    per = pl.per(np.array([0.5 * d50, d50, 2 * d50]), np.zeros(3))
    assert per[1] == pytest.approx(0.5, abs=1e-12)
    # 10 n log10(2) = 9 dB of margin either side: 1 / (1 + e^9)
    assert per[0] == pytest.approx(1 / (1 + np.exp(9.03)), rel=1e-2)
    assert per[2] == pytest.approx(1 - 1 / (1 + np.exp(9.03)), rel=1e-3)
    # 3 dB of shadowing gain at the median distance is 3 dB of margin
    assert pl.per(np.array([d50]), np.array([3.0]))[0] == pytest.approx(1 / (1 + np.exp(3)))


def test_shadowing_is_correlated_over_distance_travelled_as_gudmundson():
    """The AR(1) shadowing per link has the stationary spread sigma and the correlation
    exp(-D / d_c) after the antennas travel D (both ends together)."""
    n, steps = 40, 400
    pl = PathLoss(shadowing=4.0, decorrelation=2.0)
    g = Graph.from_edges(n, complete_edges(n), np.r_[1.0, np.zeros(n - 1)])
    radio = Radio(RadioConfig(path_loss=pl, seed=1), g.adjacency, g.pinning)
    pts = np.zeros((n, 3))
    xs = []
    for k in range(steps):
        pts[:, 0] = 0.05 * k  # every robot moves 5 cm a step: a link travels 10 cm
        radio.update(pts)
        xs.append(radio._shadow[np.triu_indices(n, 1)].copy())
    xs = np.array(xs)
    assert xs.std() == pytest.approx(4.0, rel=0.05)
    lag = 10  # 1 m of travel per link
    c = np.mean(xs[:-lag] * xs[lag:]) / xs.var()
    assert c == pytest.approx(np.exp(-1.0 / 2.0), abs=0.05)
    np.testing.assert_array_equal(radio._shadow, radio._shadow.T)  # reciprocal


# -- the law on a graph in force ---------------------------------------------------------
def test_the_weighted_law_against_a_per_agent_loop(paper):
    law = paper.continuous_loop().law()
    rng = np.random.default_rng(0)
    n = paper.n
    for _ in range(20):
        w = rng.random((n, n)) * (rng.random((n, n)) < 0.5)
        np.fill_diagonal(w, 0.0)
        pins = rng.random(n) * (rng.random(n) < 0.5)
        own = rng.normal(size=(n, 2))
        views = rng.normal(size=(n, n, 2))
        x0, dhat = rng.normal(size=2), rng.normal(size=(n, law.system.E1.shape[1]))
        u = law.with_weights(0.3, own, views, x0, dhat, w, pins)
        for i in range(n):
            np.testing.assert_allclose(
                u[i], weighted_agent_input(law, i, 0.3, own, views, x0, dhat[i], w, pins),
                rtol=1e-13, atol=1e-13)
        z = disagreement_weighted(w, pins, own, views, x0)
        assert z.shape == (n, 2)


# -- switching on the linear plant ----------------------------------------------------------
class ScriptedLinks:
    """A link source for the linear plant: the agents sit on a line at scripted points."""

    def __init__(self, radio, points):
        self.radio, self.points, self.k = radio, points, 0

    def __call__(self):
        pts = self.points(self.k)
        self.k += 1
        return self.radio.update(pts)


def _loop(paper, points, trigger=None, hold=None, **radio_kw):
    cl = paper.continuous_loop()
    law = cl.law()
    plant = LinearPlant(paper.system, paper.D, cl.x_init, cl.d_init)
    obs = Observer(paper.system, paper.observer, cl.xhat_init, cl.dhat_init, cl.Dhat_init)
    radio = Radio(RadioConfig(**radio_kw), law.graph.adjacency, law.graph.pinning)
    trig = paper.trigger("dynamic") if trigger is None else trigger
    h = None if hold is None else hold(paper, law)
    return SampledLoop(plant, obs, trig, law, Leader(paper.system.A, cl.x0_init), 0.01,
                       links=ScriptedLinks(radio, points), hold=h)


def _far(k_from, k_to, who, base):
    """Points: everyone at x = i (1 m apart, all in range), ``who`` 50 m away for steps
    k_from <= k < k_to."""
    def points(k):
        p = _line(np.arange(base, dtype=float))
        if k_from <= k < k_to:
            p[who, 0] = 50.0
        return p
    return points


def test_with_every_link_up_the_switching_loop_is_the_fixed_one(paper):
    """A radio that never takes a link down gives the configured graph's run (the weighted
    law is the vectorised law up to round-off)."""
    fixed_cl = paper.continuous_loop()
    plant = LinearPlant(paper.system, paper.D, fixed_cl.x_init, fixed_cl.d_init)
    obs = Observer(paper.system, paper.observer, fixed_cl.xhat_init, fixed_cl.dhat_init,
                   fixed_cl.Dhat_init)
    fixed = SampledLoop(plant, obs, paper.trigger("dynamic"), fixed_cl.law(),
                        Leader(paper.system.A, fixed_cl.x0_init), 0.01)
    switching = _loop(paper, _far(0, 0, 0, paper.n), range=1000.0)
    for _ in range(200):
        a, b = fixed.step(), switching.step()
        np.testing.assert_array_equal(a.fire, b.fire)
        np.testing.assert_allclose(b.u, a.u, rtol=1e-12, atol=1e-12)
    assert switching.network.forced_change.sum() == 0


@pytest.mark.parametrize("rule", ["wait", "broadcast"])
def test_a_newly_heard_neighbour_counts_from_its_first_broadcast_after_link_up(paper, rule):
    """Agent 2 is out of range for the first 50 steps. Under "wait" its neighbours leave it
    out of their sums until it broadcasts after the link came up; under "broadcast" the
    link-up makes it broadcast at once and it is in force from that step on."""
    quiet = make_trigger("static", paper.n, threshold=1e9)  # the rule never fires
    loop = _loop(paper, _far(1, 50, 2, paper.n), trigger=quiet, range=5.0, link_up=rule,
                 link_timeout=0.0)
    net = loop.network
    nbrs = np.flatnonzero(paper.continuous_loop().law().graph.adjacency[:, 2] > 0)
    for _ in range(50):  # steps 0..49 (t = 0 .. 0.49): 2 is away from step 1 on
        loop.step()
    assert not net.in_force[nbrs, 2].any()
    rec = loop.step()  # step 50: back in range
    if rule == "wait":
        assert not rec.fire[2] and not net.in_force[nbrs, 2].any()
        assert net.forced_link_up.sum() == 0
    else:
        assert rec.fire[2] and net.in_force[nbrs, 2].all()
        assert net.forced_link_up[2] == 1
    assert net.lost_range[nbrs, 2].sum() == 0  # it never spoke while away


@pytest.mark.parametrize("timeout", [0.0, 0.2])
def test_a_silent_neighbour_leaves_the_sum_after_the_timeout(paper, timeout):
    loop = _loop(paper, _far(10, 1000, 2, paper.n), range=5.0, link_timeout=timeout)
    net = loop.network
    nbrs = np.flatnonzero(paper.continuous_loop().law().graph.adjacency[:, 2] > 0)
    for _ in range(10):
        loop.step()
    assert net.in_force[nbrs, 2].all()
    seen = []
    for _ in range(40):
        loop.step()
        seen.append(bool(net.in_force[nbrs, 2].any()))
    # in force while the timeout runs (steps at t = 0.10 .. 0.10 + timeout), gone after
    expect = int(round(timeout / 0.01))
    assert seen == [True] * expect + [False] * (40 - expect)
    assert net.weights[nbrs, 2].sum() == 0.0


def test_renormalised_weights_keep_the_configured_degree(paper):
    loop = _loop(paper, _far(1, 1000, 2, paper.n), range=5.0, renormalise=True,
                 link_timeout=0.0)
    for _ in range(5):
        loop.step()
    net = loop.network
    adj = paper.continuous_loop().law().graph.adjacency
    deg = adj.sum(axis=1)
    hears_any = net.weights.sum(axis=1) > 0
    np.testing.assert_allclose(net.weights.sum(axis=1)[hears_any], deg[hears_any])
    assert net.weights[:, 2].sum() == 0.0


def test_a_neighbourhood_change_makes_a_closed_hold_sender_announce(paper):
    """Under the closed hold a robot whose neighbourhood in force changed broadcasts at once
    (its pull point and degree changed); its copies carry the new degree."""
    from controllers.network.holds import make_hold

    def closed(p, law):
        return make_hold("closed", p.system.A, law.graph, law.gains)

    quiet = make_trigger("static", paper.n, threshold=1e9)
    loop = _loop(paper, _far(20, 1000, 2, paper.n), trigger=quiet, hold=closed, range=5.0,
                 announce=True, link_timeout=0.0)
    adj = paper.continuous_loop().law().graph.adjacency
    nbrs = np.flatnonzero(adj[:, 2] > 0)
    for _ in range(20):
        rec = loop.step()
        assert not rec.fire.any()
    rec = loop.step()  # 2 leaves: every neighbour of 2 lost a neighbour, and 2 all of them
    want = np.zeros(paper.n, dtype=bool)
    want[nbrs] = True
    want[2] = True
    np.testing.assert_array_equal(rec.fire, want)
    net = loop.network
    assert net.forced_change.sum() == want.sum()
    q_now = net.weights.sum(axis=1) + net.pins
    for i in nbrs:
        for j in np.flatnonzero(net.in_force[:, i]):
            assert net._views_q[j, i] == q_now[i]  # the copy carries the sender's degree
    announce_off = _loop(paper, _far(20, 1000, 2, paper.n), trigger=quiet, hold=closed,
                         range=5.0, link_timeout=0.0)  # the default: no announcement
    for _ in range(21):
        rec = announce_off.step()
    assert not rec.fire.any()


def test_a_team_that_loses_the_leader_keeps_running(paper):
    """Base station out of reach of everyone: nobody is pinned in force, the loop runs."""
    loop = _loop(paper, lambda k: _line(np.arange(paper.n) + 100.0), range=5.0,
                 base=(0.0, 0.0, 0.5), base_range=2.0)
    for _ in range(50):
        loop.step()
    assert np.all(loop.network.pins == 0.0)
    assert np.all(np.isfinite(loop.observer.xhat))


def test_switching_runs_are_reproducible_from_the_seed(paper):
    pl = PathLoss(tx_power=-40.0, sensitivity=-85.0)  # half the copies lost at ~1.5 m

    def run(seed):
        loop = _loop(paper, _far(0, 0, 0, paper.n), range=100.0, path_loss=pl, seed=seed,
                     trigger=make_trigger("periodic", paper.n, period=0.05))
        fires = [loop.step().fire for _ in range(100)]
        return np.array(fires), loop.network.lost_channel.copy()

    a, b, c = run(0), run(0), run(1)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[1].sum() > 0 and not np.array_equal(a[1], c[1])
