"""Consensus law (3.15): vectorised law vs the per-agent loop, locality, sign convention."""

from __future__ import annotations

import math

import numpy as np
import pytest
from linear_plant import LinearPlant
from reference_impl import agent_input, cancellation, law_input

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph
from controllers.law.consensus import ConsensusLaw, disagreement
from controllers.model.gains import CouplingGains
from controllers.model.leader import Leader
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import Observer
from controllers.sim.loop import SampledLoop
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
    from controllers.network.holds import make_hold

    sc = load_linear_scenario("paper")
    lp = sc.continuous_loop()
    plant = LinearPlant(sc.system, sc.D, lp.x_init, lp.d_init)
    obs = Observer(sc.system, sc.observer, lp.xhat_init, lp.dhat_init, lp.Dhat_init)
    return SampledLoop(plant, obs, sc.trigger("static", threshold=0.01), lp.law(),
                       Leader(sc.system.A, lp.x0_init), 1e-3,
                       hold=make_hold(hold, sc.system.A, lp.graph, lp.coupling))


@pytest.mark.parametrize("hold", ["zoh", "model", "closed"])
@pytest.mark.slow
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
    """For up to SMALL_LAW followers the law's twin (kernels off) evaluates the law in Python
    floats; it equals the plain numpy law of controllers/law/consensus.py (which larger teams
    use) bit for bit on these inputs: with and without the cap (rows over it and under),
    compensation, constant, unit and time-varying gains."""
    from controllers import kernels
    from controllers.kernels.law import SMALL_LAW

    for seed in range(3):
        rng, graph, system, _ = _random_setup(seed)
        assert graph.n <= SMALL_LAW
        gains = CouplingGains([gain] * graph.n)
        for compensate in (True, False):
            law = kernels.fast(ConsensusLaw(system, graph, gains, compensate=compensate,
                                            compensation_limit=limit))
            law._kernel = None
            n, n1, m = graph.n, system.n1, system.m
            for t in (0.0, 1.3):
                held, x0 = rng.normal(size=(n, n1)), rng.normal(size=n1)
                dhat = rng.normal(size=(n, m)) * rng.choice([0.01, 10.0], n)[:, None]
                small = law(t, held, x0, dhat)
                arrays = ConsensusLaw.__call__(law, t, held, x0, dhat)
                assert small.shape == arrays.shape and small.tobytes() == arrays.tobytes()


# -- the compiled law (law_kernel) --------------------------------------------------------
def _kernel_laws(system, graph, gains, compensate, limit):
    """The same law's twin three times: its Python paths (no kernel: the plain numpy law past
    SMALL_LAW), law_kernel as a plain Python function, and law_kernel compiled."""
    import numba

    from controllers import kernels
    from controllers.kernels.law import law_kernel

    laws = []
    for kernel in (None, law_kernel, "compiled"):
        law = kernels.fast(ConsensusLaw(system, graph, gains, compensate=compensate,
                                        compensation_limit=limit))
        if kernel == "compiled":
            kernel = kernels.compiled(law_kernel) or numba.njit(law_kernel)
        law._kernel = kernel
        laws.append(law)
    return laws


def _kernel_system(rng, n1: int, m: int, kind: str) -> LinearSystem:
    """A random system whose E1 (n1, m) is general (with zeros, and a zero row: an empty
    column of E1^T), a diagonal or a selection."""
    if kind == "diagonal":
        E1 = np.diag(rng.uniform(0.5, 2.0, n1))
        m = n1
    elif kind == "selection":
        E1 = np.zeros((n1, m))
        for r in range(n1):
            E1[r, rng.integers(0, m)] = 1.0
    else:
        E1 = rng.normal(size=(n1, m)) * (rng.random((n1, m)) < 0.7)
        if n1 > 1:
            E1[rng.integers(0, n1)] = 0.0
    return LinearSystem.from_values(rng.normal(size=(n1, n1)), rng.normal(size=(1, n1)),
                                    E1, rng.normal(size=(1, m)))


def _kernel_graph(rng, n: int) -> Graph:
    order = rng.permutation(n)
    edges = [(int(order[k]), int(order[rng.integers(0, k)])) for k in range(1, n)]
    for _ in range(int(rng.integers(0, n + 1))):
        i, j = rng.choice(n, 2, replace=False) if n > 1 else (0, 0)
        if i != j and (i, j) not in edges and (j, i) not in edges:
            edges.append((int(i), int(j)))
    pin = np.where(rng.random(n) < 0.4, rng.uniform(0.1, 3.0, n), 0.0)
    pin[rng.integers(0, n)] = rng.uniform(0.1, 3.0)
    w = rng.uniform(0.1, 2.0, len(edges)) * 10.0 ** rng.integers(-3, 4, len(edges))
    return Graph.from_edges(n, edges, pin, w)


def _kernel_inputs(rng, n: int, n1: int, m: int):
    """held, x0, dhat: random values of mixed magnitudes with signed zeros, dhat rows of
    small, large, zero, NaN and infinite values (the cap binds on some rows, not others)."""
    held = rng.normal(size=(n, n1)) * 10.0 ** rng.integers(-6, 7, (n, n1))
    held[rng.random((n, n1)) < 0.2] = 0.0
    held[rng.random((n, n1)) < 0.2] = -0.0
    x0 = rng.normal(size=n1)
    x0[rng.random(n1) < 0.3] = -0.0
    dhat = rng.normal(size=(n, m)) * rng.choice([0.0, 0.01, 1.0, 10.0, 1e6], n)[:, None]
    special = rng.random(n)
    dhat[special < 0.1] = np.nan
    dhat[(special >= 0.1) & (special < 0.15), 0] = np.inf
    dhat[(special >= 0.15) & (special < 0.25)] = -0.0
    return held, x0, dhat


def _same_bits(a, b):
    assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 9, 12, 20])
@pytest.mark.parametrize("kind", ["general", "diagonal", "selection"])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # inf * 0, lim / 1e-300
@pytest.mark.parametrize("compiled", [False, True])
def test_law_kernel_is_the_fixed_law_bit_for_bit(n, kind, compiled):
    """__call__ through law_kernel (plain Python, then compiled) against today's paths
    (_call_rows up to SMALL_LAW followers, _call_arrays above): the same bytes for constant
    unit, constant mixed and time-varying gains, with and without compensation, with no cap
    and caps that bind on no row, some rows, every row, with NaN and infinite rows, signed
    zeros, and a fresh array every call."""
    rng = np.random.default_rng(1000 * n + len(kind))
    graph = _kernel_graph(rng, n)
    system = _kernel_system(rng, int(rng.integers(1, 4)), int(rng.integers(1, 4)), kind)
    n1, m = system.n1, system.m
    mixed = [str(v) for v in rng.choice([0.0, -0.5, 0.7, 1.0, 3.0], n)]
    varying = ["1 + sin(t)/4"] * n
    varying[0] = "0.5*cos(2*t)"
    for gains in (CouplingGains([1.0] * n), CouplingGains(mixed), CouplingGains(varying)):
        for compensate in (True, False):
            for limit in (None, 0.5, 1e-9, 1e12):
                ref, plain, fast = _kernel_laws(system, graph, gains, compensate, limit)
                law = fast if compiled else plain
                for t in (0.0, 1.3, 7.1):
                    held, x0, dhat = _kernel_inputs(rng, n, n1, m)
                    want = ref(t, held, x0, dhat)
                    got = law(t, held, x0, dhat)
                    _same_bits(got, want)
                    again = law(t, held, x0, dhat)
                    _same_bits(again, want)
                    assert not np.shares_memory(got, again)
                # a read-only, non-contiguous held
                held = np.asfortranarray(_kernel_inputs(rng, n, n1, m)[0])
                held.setflags(write=False)
                _same_bits(law(0.4, held, x0, dhat), ref(0.4, held, x0, dhat))


@pytest.mark.parametrize("compiled", [False, True])
def test_law_kernel_keeps_the_sign_of_zero_of_each_path(compiled):
    """Where every term of agent 0's sum is -0.0, _call_rows (from its first term) gives
    -0.0 and numpy's reduction (from its identity 0.0) +0.0: the kernel gives each path's."""
    from controllers.kernels.law import SMALL_LAW

    rng = np.random.default_rng(3)
    for n in (4, SMALL_LAW + 3):
        graph = Graph.ring(n, pinned=(1,))
        system = _kernel_system(rng, 2, 2, "diagonal")
        ref, plain, fast = _kernel_laws(system, graph, CouplingGains([1.0] * n), False, None)
        law = fast if compiled else plain
        held = np.full((n, 2), -0.0)
        held[0] = 0.0  # lap[0, 0] < 0 times +0.0: -0.0; a_0j >= 0 times -0.0: -0.0
        x0 = np.array([-0.0, -0.0])
        want = ref(0.0, held, x0, np.zeros((n, 2)))
        assert math.copysign(1.0, want[0, 0]) == (-1.0 if n <= SMALL_LAW else 1.0)
        _same_bits(law(0.0, held, x0, np.zeros((n, 2))), want)


@pytest.mark.parametrize("n", [1, 2, 4, 7, 8, 9, 15, 16, 17, 33, 128, 129])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # inf * 0, lim / 1e-300
@pytest.mark.parametrize("compiled", [False, True])
def test_law_kernel_is_the_weighted_law_bit_for_bit(n, compiled):
    """with_weights through law_kernel against its numpy code: numpy's pairwise row sum of
    the weights (8 accumulators from 8 followers on), the views with each agent's own value,
    gains, compensation and caps; the same bytes (past PAIRWISE_BLOCK the numpy code runs)."""
    rng = np.random.default_rng(n)
    graph = _kernel_graph(rng, n)
    system = _kernel_system(rng, 2, 3, "general")
    n1, m = system.n1, system.m
    for gains in (CouplingGains([1.0] * n), CouplingGains(["1 + sin(t)/4"] * n)):
        for compensate, limit in ((True, None), (True, 0.5), (False, None)):
            ref, plain, fast = _kernel_laws(system, graph, gains, compensate, limit)
            law = fast if compiled else plain
            for t in (0.0, 2.2):
                w = (rng.uniform(0, 2, (n, n)) * 10.0 ** rng.integers(-8, 9, (n, n))
                     * (rng.random((n, n)) < 0.6))
                np.fill_diagonal(w, 0.0)
                if n > 2:
                    w[1] = 0.0  # an agent that hears no one
                pins = rng.uniform(0, 2, n) * (rng.random(n) < 0.5)
                own, x0, dhat = _kernel_inputs(rng, n, n1, m)
                views = rng.normal(size=(n, n, n1))
                views[rng.random((n, n, n1)) < 0.2] = -0.0
                want = ref.with_weights(t, own, views, x0, dhat, w, pins)
                _same_bits(law.with_weights(t, own, views, x0, dhat, w, pins), want)
                ro = views.copy()
                ro.setflags(write=False)
                _same_bits(law.with_weights(t, own, ro, x0, dhat, w, pins), want)


def test_law_copies_without_its_kernel():
    """The compiled kernel is left out of the state (pickle, deepcopy) and got again."""
    import copy

    from controllers import kernels

    rng, graph, system, gains = _random_setup(2)
    law = kernels.fast(ConsensusLaw(system, graph, gains, compensation_limit=0.5))
    assert law._kernel is not None and "_kernel" not in law.__getstate__()
    other = copy.deepcopy(law)
    assert (other._kernel is None) == (law._kernel is None)
    held, x0 = rng.normal(size=(graph.n, system.n1)), rng.normal(size=system.n1)
    dhat = rng.normal(size=(graph.n, system.m))
    _same_bits(other(0.3, held, x0, dhat), law(0.3, held, x0, dhat))


@pytest.mark.parametrize("compiled", [False, True])
def test_law_kernel_leaves_other_shapes_to_the_python_paths(compiled):
    """Inputs the kernel does not take (numpy broadcasting a one-column cancellation over
    two columns, a leader of another size, too few agents) give what today's paths give:
    the same bytes or the same error."""
    rng = np.random.default_rng(7)
    for n in (4, 11):
        graph = _kernel_graph(rng, n)
        system = _kernel_system(rng, 1, 2, "general")  # E1 (1, 2): a one-column cancellation
        ref, plain, fast = _kernel_laws(system, graph, CouplingGains([0.7] * n), True, 0.5)
        law = fast if compiled else plain
        dhat = rng.normal(size=(n, 2))
        for held, x0 in ((rng.normal(size=(n, 2)), rng.normal(size=2)),
                         (rng.normal(size=(n, 1)), rng.normal(size=3)),
                         (rng.normal(size=(n - 1, 1)), rng.normal(size=1))):
            try:
                want = ref(0.2, held, x0, dhat)
            except Exception as e:  # noqa: BLE001 (whatever today's path raises)
                with pytest.raises(type(e)):
                    law(0.2, held, x0, dhat)
            else:
                _same_bits(law(0.2, held, x0, dhat), want)
        w = rng.random((n, n))
        own, views = rng.normal(size=(n, 2)), rng.normal(size=(n, n, 2))
        _same_bits(law.with_weights(0.2, own, views, x0[:1].repeat(2), dhat, w, w[0]),
                   ref.with_weights(0.2, own, views, x0[:1].repeat(2), dhat, w, w[0]))
