"""The proof reading of the paper's conditions (docs/theorems.md): Theorem 3's matrix of
(3.27) over the box of the gains, Theorem 1 in the form the step (3.13) supports, and the
robots' output map with an accelerometer."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.errors import BadValue
from controllers.graphs.graph import Graph
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.theorems.conditions import check_all
from controllers.theorems.theorem1 import (
    best_theorem1,
    best_theorem1_supported,
    h_matrix,
    theorem1_supported_value,
    theorem1_value,
)
from controllers.theorems.theorem3 import (
    box_vertices,
    coupling_lmax,
    coupling_matrix,
    matrix_reading_value,
)
from scenarios.linear import load_linear_scenario


def _random_case(rng, n=4, n1=2):
    """A random undirected weighted graph with a pin, a random A and E1, a random box."""
    adj = np.triu(rng.uniform(0, 2, (n, n)) * (rng.uniform(size=(n, n)) < 0.7), 1)
    adj = adj + adj.T
    pins = rng.uniform(0, 1.5, n) * (rng.uniform(size=n) < 0.5)
    pins[0] = 1.0
    hmat = np.diag(adj.sum(1)) - adj + np.diag(pins)
    A = rng.normal(size=(n1, n1)) - 2 * np.eye(n1)
    system = LinearSystem.from_values(A, np.eye(n1), rng.normal(size=(n1, 1)), np.ones((n1, 1)))
    lo = rng.uniform(-0.5, 1.0, n)
    box = np.stack([lo, lo + rng.uniform(0, 1.5, n) * (rng.uniform(size=n) < 0.8)], axis=1)
    return system, hmat, box


@pytest.mark.parametrize("seed", range(6))
def test_matrix_reading_is_the_maximum_over_the_box(seed):
    """Brute force: lmax of the full (N n1)-square matrix of (3.27) at random K in the box
    never exceeds the vertex maximum, which a vertex attains (the maximum is exact)."""
    rng = np.random.default_rng(seed)
    system, hmat, box = _random_case(rng)
    for c1, c2 in [(0.1, 0.05), (1.0, 0.7), (0.01, 3.0)]:
        top = matrix_reading_value(system, hmat, box, c1, c2)
        ks = rng.uniform(box[:, 0], box[:, 1], size=(400, len(box)))
        brute = max(np.linalg.eigvalsh(coupling_matrix(system, hmat, k, c1, c2))[-1]
                    for k in ks)
        assert brute <= top + 1e-9
        at_vertices = max(np.linalg.eigvalsh(coupling_matrix(system, hmat, v, c1, c2))[-1]
                          for v in box_vertices(box))
        assert at_vertices == pytest.approx(top, abs=1e-9)


def test_matrix_reading_is_convex_along_segments():
    """The argument for the vertex check: lmax is convex in k (so no interior maximum)."""
    rng = np.random.default_rng(7)
    system, hmat, box = _random_case(rng, n=5)
    for _ in range(50):
        k0, k1 = rng.uniform(box[:, 0], box[:, 1], size=(2, len(box)))
        f = [np.linalg.eigvalsh(coupling_matrix(system, hmat, k0 + s * (k1 - k0), 0.4, 1.3))[-1]
             for s in np.linspace(0, 1, 11)]
        chord = np.linspace(f[0], f[-1], 11)
        assert np.all(np.array(f) <= chord + 1e-9)


def test_matrix_reading_never_worse_than_the_printed_322():
    """(3.22) bounds the coupling part by 2 kbar ||L+Gamma|| (1 + c2 kbar ||L+Gamma||):
    the matrix value is never above it."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        system, hmat, box = _random_case(rng)
        kbar, hn = float(np.abs(box).max()), float(np.linalg.norm(hmat, 2))
        for c1, c2 in [(0.2, 0.3), (2.0, 0.01)]:
            printed = (np.linalg.eigvalsh(system.A + system.A.T + c1 * system.E1 @ system.E1.T)[-1]
                       + 2 * kbar * hn * (1 + c2 * kbar * hn))
            assert matrix_reading_value(system, hmat, box, c1, c2) <= printed + 1e-9


def test_box_vertices_and_refusals():
    v = box_vertices(np.array([[0.3, 0.3], [0.0, 1.0], [2.0, 2.0]]))
    assert v.tolist() == [[0.3, 0.0, 2.0], [0.3, 1.0, 2.0]]  # a fixed gain adds no vertex
    with pytest.raises(BadValue, match="vertices"):
        box_vertices(np.tile([0.0, 1.0], (15, 1)))
    with pytest.raises(BadValue, match="c2"):
        coupling_lmax(np.eye(2), np.array([[0.0, 1.0]] * 2), -1.0)


def test_gain_ranges_per_follower():
    gains = CouplingGains(["sin(t)/2", "0.3", "cos(t)/4"])
    r = gains.ranges(10.0)
    np.testing.assert_allclose(r, [[-0.5, 0.5], [0.3, 0.3], [-0.25, 0.25]], atol=1e-6)


PAPER_1 = dict(A=-12.0, C=-8.9142, E1=1.17, E2=14.2628, G1=1.2191, G2=1.1819, P=0.5609)


def _paper_follower(p_scale=1.0):
    p = PAPER_1
    system = LinearSystem.from_values(p["A"], p["C"], p["E1"], p["E2"])
    G1, G2 = np.array([[p["G1"]]]), np.array([[p["G2"]]])
    return system, G1, G2, np.array([[p["P"] * p_scale]])


@pytest.mark.parametrize("s", [1e-3, 0.05, 1.0, 30.0])
def test_supported_theorem1_is_scale_invariant(s):
    """Scaling H (P_i and H_i1 together) scales the supported value by s: the sign, and the
    normalised margin, do not change; the printed value's sign does (2 d ||H||^2)."""
    system, G1, G2, P = _paper_follower()
    H1, d = np.array([[10.5]]), 0.912
    v = theorem1_supported_value(system, G1, G2, P, d, H1)
    vs = theorem1_supported_value(system, G1, G2, s * P, d, s * H1)
    assert vs == pytest.approx(s * v, rel=1e-10)
    norm = np.linalg.norm(h_matrix(system, P, H1), 2)
    norm_s = np.linalg.norm(h_matrix(system, s * P, s * H1), 2)
    assert vs / norm_s == pytest.approx(v / norm, rel=1e-10)
    # the normalised search gives one verdict and one margin at every scale of P
    r1, _, _ = best_theorem1_supported(system, G1, G2, P, d, normalised=True)
    rs, _, _ = best_theorem1_supported(system, G1, G2, s * P, d, normalised=True)
    assert rs == pytest.approx(r1, rel=1e-5) and (rs < 0) == (r1 < 0)


def test_printed_theorem1_passes_falsely_when_h_is_scaled_down():
    """The printed (3.8) at follower 1 fails (-231); with P_i and H_i1 scaled by 1e-3 it
    holds as printed, because 2 d ||H||^2 vanishes faster than the first term: the checker
    does not certify such a line (||H|| < 1, where the step (3.13) does not give it)."""
    system, G1, G2, P = _paper_follower()
    H1 = np.array([[10.5]])
    assert theorem1_value(system, G1, G2, P, 0.912, H1) > 0
    small = theorem1_value(system, G1, G2, 1e-3 * P, 0.912, 1e-3 * H1)
    assert small < 0  # a false pass of the printed form
    val, H1s, _ = best_theorem1(system, G1, G2, 1e-3 * P, 0.912)
    assert val < 0 and np.linalg.norm(h_matrix(system, 1e-3 * P, H1s), 2) < 1
    gains_small = _gains(system, G1, G2, 1e-3 * P)
    checks = check_all(system, Graph.ring(1, pinned=(0,)), gains_small, CouplingGains([0.1]),
                       0.912, 10.0)
    line = next(c for c in checks if c.reading == "printed" and c.name.startswith("Theorem 1"))
    assert line.margin > 0 and not line.certified and "||H_i|| < 1" in line.detail


def _gains(system, G1, G2, P):
    from controllers.observer.adaptive import ObserverGains

    return ObserverGains.from_values(system, 1, G1, G2, P)


@pytest.mark.slow
def test_paper_scenario_both_readings_stay_honest():
    """Every certified line of `detc check paper` holds when recomputed from its parts."""
    sc = load_linear_scenario("paper")
    d = max(float(np.linalg.norm(D, 2)) for D in sc.D)
    checks = check_all(sc.system, sc.graph, sc.observer, sc.coupling, d, sc.run.t_end,
                       sc.trigger("dynamic"))
    for c in checks:
        if c.certified:
            assert c.margin > 0, c.line()
    assert any(c.reading == "printed" for c in checks) and any(c.reading == "proof"
                                                                for c in checks)


def test_imu_output_map_ranks():
    """With y = [x; v - u; a - A v - u'] and d = (f, f'/w0): E2 constant of full column rank
    4, P E2 symmetric positive definite for P = E2^T, [C E2] square and invertible; today's
    y = [x; v - u] has E2 of rank 2, so every P E2 is singular."""
    from models.paper_form import imu_exosystem, imu_matrices, paper_matrices

    A = -0.2 * np.eye(2)
    s = imu_matrices(A, 0.6)
    assert (s.n1, s.n2, s.m) == (2, 6, 4)
    assert np.linalg.matrix_rank(s.E2) == 4
    PE2 = s.E2.T @ s.E2
    assert np.allclose(PE2, PE2.T) and np.linalg.eigvalsh(PE2)[0] > 0
    assert np.linalg.matrix_rank(np.hstack([s.C, s.E2])) == 6
    np.testing.assert_allclose(s.C[:2], np.eye(2))
    np.testing.assert_allclose(s.C[2:4], A)
    # the output equation: p' = A x + u + f, p'' = A p' + u' + f', so the three blocks are
    # x, A x + f and f' = w0 d2; d' = D d with the exosystem of f'' = -w^2 f
    rng = np.random.default_rng(0)
    x, f, fdot, u, udot = rng.normal(size=(5, 2))
    v = A @ x + u + f
    a = A @ v + udot + fdot
    d = np.concatenate([f, fdot / 0.6])
    np.testing.assert_allclose(s.C @ x + s.E2 @ d, np.concatenate([x, v - u, a - A @ v - udot]))
    D = imu_exosystem(0.9, 0.6)
    ddot = D @ d
    np.testing.assert_allclose(ddot[:2], fdot)  # f' = w0 d2
    np.testing.assert_allclose(ddot[2:] * 0.6, -0.81 * f)  # f'' = -w^2 f
    assert np.linalg.norm(D, 2) == pytest.approx(max(0.6, 0.81 / 0.6))
    old = paper_matrices(A)
    assert np.linalg.matrix_rank(old.E2) == 2
    with pytest.raises(BadValue):
        imu_matrices(A, 0.0)
