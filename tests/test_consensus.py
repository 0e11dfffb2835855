"""Consensus law (3.15): vectorised law vs the per-agent loop, locality, sign convention."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_impl import agent_input, cancellation, law_input

from controllers.consensus import ConsensusLaw, disagreement
from controllers.errors import BadShape, BadValue
from controllers.gains import CouplingGains
from controllers.graph import Graph
from controllers.linear_plant import LinearPlant
from controllers.loop import Leader, SampledLoop
from controllers.observer import Observer
from controllers.system import LinearSystem
from scenarios.linear import load_linear_scenario


def _random_setup(seed: int):
    """A random connected weighted graph (spanning tree + extra edges), random dims and gains."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    n1, m = int(rng.integers(1, 4)), int(rng.integers(1, 3))
    order = rng.permutation(n)
    edges = [(int(order[k]), int(order[rng.integers(0, k)])) for k in range(1, n)]
    for _ in range(int(rng.integers(0, n))):
        i, j = rng.choice(n, 2, replace=False)
        if (i, j) not in edges and (j, i) not in edges:
            edges.append((int(i), int(j)))
    pin = np.where(rng.random(n) < 0.4, rng.uniform(0.1, 3.0, n), 0.0)
    pin[rng.integers(0, n)] = rng.uniform(0.1, 3.0)
    graph = Graph.from_edges(n, edges, pin, rng.uniform(0.1, 2.0, len(edges)))
    system = LinearSystem.from_values(rng.normal(size=(n1, n1)), rng.normal(size=(1, n1)),
                                      rng.normal(size=(n1, m)), rng.normal(size=(1, m)))
    exprs = [str(v) for v in rng.uniform(-1, 2, n)]
    exprs[0] = "sin(t)/2"
    return rng, graph, system, CouplingGains(exprs)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("compensate", [True, False])
def test_vectorised_law_equals_per_agent_loop(seed, compensate):
    rng, graph, system, gains = _random_setup(seed)
    law = ConsensusLaw(system, graph, gains, compensate=compensate)
    n, n1, m = graph.n, system.n1, system.m
    for t in rng.uniform(0, 10, 3):
        held = rng.normal(size=(n, n1))
        x0 = rng.normal(size=n1)
        dhat = rng.normal(size=(n, m))
        u = law(t, held, x0, dhat)
        assert u.shape == (n, n1)
        ref = np.array([agent_input(law, i, t, held, x0, dhat[i]) for i in range(n)])
        np.testing.assert_allclose(u, ref, rtol=0, atol=1e-12)  # round-off only


def test_input_ignores_non_neighbours_held_values():
    rng, graph, system, gains = _random_setup(3)
    law = ConsensusLaw(system, graph, gains)
    n, n1, m = graph.n, system.n1, system.m
    held, x0, dhat = rng.normal(size=(n, n1)), rng.normal(size=n1), rng.normal(size=(n, m))
    u = law(1.3, held, x0, dhat)
    checked = 0
    for i in range(n):
        for j in range(n):
            h2, d2 = held.copy(), dhat.copy()
            h2[j] += 10.0 * rng.normal(size=n1)
            d2[j] += 10.0
            u2 = law(1.3, h2, x0, d2)
            if j != i and graph.adjacency[i, j] == 0:
                np.testing.assert_array_equal(u2[i], u[i])  # bit for bit: not read at all
                checked += 1
            else:  # a neighbour's (or its own) held value does change u_i
                assert np.abs(u2[i] - u[i]).max() > 1e-6
    assert checked > 0
    # the leader only reaches pinned followers
    u3 = law(1.3, held, x0 + 5.0, dhat)
    pinned = graph.pinning > 0
    np.testing.assert_array_equal(u3[~pinned], u[~pinned])
    assert np.all(np.abs(u3[pinned] - u[pinned]).max(axis=1) > 1e-6)


def test_disagreement_sign_convention_by_hand():
    # path 0 -(2)- 1 -(3)- 2, leader pinned to 0 with gamma 1
    graph = Graph.from_edges(3, [(0, 1), (1, 2)], [1.0, 0.0, 0.0], weights=[2.0, 3.0])
    held = np.array([[1.0], [2.0], [4.0]])
    z = disagreement(graph, held, np.array([0.0]))
    # z0 = 2 (2 - 1) + 1 (0 - 1) = 1; z1 = 2 (1 - 2) + 3 (4 - 2) = 4; z2 = 3 (2 - 4) = -6
    np.testing.assert_array_equal(z[:, 0], [1.0, 4.0, -6.0])
    # in matrix form z = -(L + Gamma) h + gamma x0
    x0 = np.array([0.7])
    np.testing.assert_allclose(disagreement(graph, held, x0),
                               -graph.h_matrix @ held + graph.pinning[:, None] * x0, atol=1e-14)
    # agreement with the leader gives zero disagreement
    np.testing.assert_allclose(disagreement(graph, np.full((3, 1), 0.7), x0), 0.0, atol=1e-15)


def test_law_by_hand_and_compensation():
    system = LinearSystem.from_values(-12.0, -8.9142, 1.17, 14.2628)
    graph = Graph.from_edges(3, [(0, 1), (1, 2)], [1.0, 0.0, 0.0], weights=[2.0, 3.0])
    gains = CouplingGains([0.5, 2.0, "cos(t)"])
    held = np.array([[1.0], [2.0], [4.0]])
    dhat = np.array([[0.3], [-1.0], [2.0]])
    u = ConsensusLaw(system, graph, gains)(0.0, held, np.array([0.0]), dhat)
    # k (z) - E1 dhat with z = (1, 4, -6), k(0) = (0.5, 2, 1)
    np.testing.assert_allclose(u[:, 0], [0.5 - 1.17 * 0.3, 8.0 + 1.17, -6.0 - 1.17 * 2.0],
                               rtol=1e-14)
    u_nc = ConsensusLaw(system, graph, gains, compensate=False)(0.0, held, np.array([0.0]), dhat)
    np.testing.assert_allclose(u_nc[:, 0], [0.5, 8.0, -6.0], rtol=1e-14)
    # without compensation dhat is not used at all
    u_nc2 = ConsensusLaw(system, graph, gains, compensate=False)(0.0, held, np.array([0.0]),
                                                                  dhat * 100)
    np.testing.assert_array_equal(u_nc2, u_nc)


def test_law_rejects_gain_count_mismatch():
    system = LinearSystem.from_values(-1.0, 1.0, 1.0, 1.0)
    graph = Graph.ring(3)
    with pytest.raises(BadShape):
        ConsensusLaw(system, graph, CouplingGains([1.0, 1.0]))


# -- locality at the level of the sampled loop -----------------------------------------------
def _paper_loop(hold="zoh"):
    from controllers.hold import make_hold

    sc = load_linear_scenario("paper")
    lp = sc.continuous_loop()
    plant = LinearPlant(sc.system, sc.D, lp.x_init, lp.d_init)
    obs = Observer(sc.system, sc.observer, lp.xhat_init, lp.dhat_init, lp.Dhat_init)
    return SampledLoop(plant, obs, sc.trigger("static", threshold=0.01), lp.law(),
                       Leader(sc.system.A, lp.x0_init), 1e-3,
                       hold=make_hold(hold, sc.system.A, lp.graph, lp.coupling))


@pytest.mark.parametrize("hold", ["zoh", "model", "closed"])
def test_private_state_of_silent_agent_does_not_reach_others(hold):
    """Paper graph: follower 1 (0-based) talks to 2 and 4 only. Change its private plant and
    observer state: as long as it stays silent, nobody else's input changes, bit for bit,
    under every hold (the model and closed holds propagate only what was broadcast)."""
    ref, per = _paper_loop(hold), _paper_loop(hold)
    for _ in range(100):
        ref.step()
        per.step()
    j = 1
    per.plant.x[j] += 0.5
    per.plant.d[j] -= 0.3
    per.observer.xhat[j] += 0.02  # eps_1^2 = 4e-4, far below the threshold 0.01
    per.observer.dhat[j] += 0.1
    per.observer.Dhat[j] += 0.2
    diff_own = 0.0
    for _ in range(300):
        ra, rb = ref.step(), per.step()
        assert not rb.fire[j]  # the precondition: follower 1 never broadcasts
        np.testing.assert_array_equal(ra.fire, rb.fire)
        np.testing.assert_array_equal(ra.held, rb.held)
        others = np.arange(5) != j
        np.testing.assert_array_equal(ra.u[others], rb.u[others])
        np.testing.assert_array_equal(ra.xhat[others], rb.xhat[others])
        diff_own = max(diff_own, float(np.abs(ra.u[j] - rb.u[j]).max()))
    assert diff_own > 1e-3  # the perturbation was real: follower 1's own input changed
    assert ref.network.counts.sum() > 0  # and the others did communicate meanwhile


def test_broadcast_reaches_exactly_the_neighbours():
    """Same change, large enough that follower 1 broadcasts at once: at that step the inputs
    of its neighbours 2 and 4 change, those of 0 and 3 do not."""
    ref, per = _paper_loop(), _paper_loop()
    for _ in range(100):
        ref.step()
        per.step()
    per.observer.xhat[1] += 0.2  # eps_1^2 = 0.04 > 0.01
    ra, rb = ref.step(), per.step()
    assert rb.fire.tolist() == [False, True, False, False, False] and not ra.fire[1]
    changed = [not np.array_equal(ra.u[i], rb.u[i]) for i in range(5)]
    assert changed == [False, True, True, False, True]


@pytest.mark.parametrize("seed", range(4))
def test_compensation_limit_vectorised_equals_loop_and_caps(seed):
    rng, graph, system, gains = _random_setup(seed)
    law = ConsensusLaw(system, graph, gains, compensation_limit=0.5)
    free = ConsensusLaw(system, graph, gains)
    n, n1, m = graph.n, system.n1, system.m
    held, x0 = rng.normal(size=(n, n1)), rng.normal(size=n1)
    dhat = rng.normal(size=(n, m)) * np.where(rng.random(n) < 0.5, 0.01, 10.0)[:, None]
    u = law(0.4, held, x0, dhat)
    ref = np.array([agent_input(law, i, 0.4, held, x0, dhat[i]) for i in range(n)])
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-12)
    cancel = free(0.4, held, x0, np.zeros_like(dhat)) - u  # the subtracted E1 dhat term
    norms = np.linalg.norm(cancel, axis=1)
    raw = np.linalg.norm(dhat @ system.E1.T, axis=1)
    np.testing.assert_allclose(norms, np.minimum(raw, 0.5), rtol=1e-10, atol=1e-14)
    with pytest.raises(BadValue):
        ConsensusLaw(system, graph, gains, compensation_limit=0)


@pytest.mark.parametrize("gain", [1.0, 0.7, "1 + sin(t)/4"])
@pytest.mark.parametrize("limit", [None, 0.5])
def test_fast_law_matches_the_plain_reference_and_loop(gain, limit):
    """__call__ (-(L + Gamma) held + gamma x0, constant gains once) against the plain
    references law_input (the equation as written) and agent_input (a loop over agents):
    round-off only."""
    rng, graph, system, _ = _random_setup(5)
    gains = CouplingGains([gain] * graph.n)
    for compensate in (True, False):
        law = ConsensusLaw(system, graph, gains, compensate=compensate,
                           compensation_limit=limit)
        n, n1, m = graph.n, system.n1, system.m
        for t in (0.0, 1.3, 7.0):
            held, x0 = rng.normal(size=(n, n1)), rng.normal(size=n1)
            dhat = rng.normal(size=(n, m)) * rng.choice([0.01, 10.0], n)[:, None]
            u = law(t, held, x0, dhat)
            np.testing.assert_allclose(u, law_input(law, t, held, x0, dhat), rtol=0,
                                       atol=1e-12)
            ref = np.array([agent_input(law, i, t, held, x0, dhat[i]) for i in range(n)])
            np.testing.assert_allclose(u, ref, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(law.cancellation(dhat),
                                          cancellation(law, dhat))


@pytest.mark.parametrize("limit", [None, 0.15])
def test_cancellation_is_the_per_row_cap_bit_for_bit(limit):
    """The capped cancellation (checked for any row over the cap on a list) against the cap
    applied row by row in Python floats: the same bits, whether no row, some or all are over."""
    sc = load_linear_scenario("paper")
    law = ConsensusLaw(sc.system, sc.graph, sc.coupling, True, limit)
    rng = np.random.default_rng(4)
    n, m = sc.graph.n, sc.system.m
    for scale in (0.01, 0.1, 1.0):
        dhat = rng.normal(size=(n, m)) * scale
        got = law.cancellation(dhat)
        for i, row in enumerate((dhat @ sc.system.E1.T).tolist()):  # E1 selects: exact
            if limit is not None:
                norm = math.sqrt(row[0] * row[0] + row[1] * row[1]) if len(row) > 1 else abs(row[0])
                if norm > limit:
                    row = [c * (limit / norm) for c in row]
            assert got[i].tolist() == row


@pytest.mark.parametrize("gain", [1.0, 0.7, "1 + sin(t)/4"])
@pytest.mark.parametrize("limit", [None, 0.5])
def test_small_team_law_in_python_floats_is_the_array_law_bit_for_bit(gain, limit):
    """For up to SMALL_LAW followers __call__ evaluates the law in Python floats; it equals
    the numpy evaluation (which larger teams use) bit for bit: with and without the cap
    (rows over it and under), compensation, constant, unit and time-varying gains."""
    from controllers.consensus import SMALL_LAW

    for seed in range(3):
        rng, graph, system, _ = _random_setup(seed)
        assert graph.n <= SMALL_LAW
        gains = CouplingGains([gain] * graph.n)
        for compensate in (True, False):
            law = ConsensusLaw(system, graph, gains, compensate=compensate,
                               compensation_limit=limit)
            n, n1, m = graph.n, system.n1, system.m
            for t in (0.0, 1.3):
                held, x0 = rng.normal(size=(n, n1)), rng.normal(size=n1)
                dhat = rng.normal(size=(n, m)) * rng.choice([0.01, 10.0], n)[:, None]
                small = law(t, held, x0, dhat)
                arrays = law._call_arrays(t, held, x0, dhat, law._terms)
                assert small.shape == arrays.shape and small.tobytes() == arrays.tobytes()
