"""The paper's sufficient conditions (Theorems 1 and 3, the constraints of (3.16))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.graphs.graph import Graph
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains
from controllers.theorems.checks import Check, certificate
from controllers.theorems.conditions import check_all
from controllers.theorems.theorem1 import best_theorem1, theorem1_value, u_matrix
from controllers.triggers import DynamicTrigger
from scenarios.linear import load_linear_scenario


def _theorem1_by_hand(A, C, E1, E2, G1, G2, P, d, h):
    """Scalar case: H = [[h, P C], [P C, P E2]], U = [[A - G1 C, E1 - G1 E2], [-G2 C, -G2 E2]];
    the 2 x 2 eigenvalues written out in closed form."""
    u11, u12, u21, u22 = A - G1 * C, E1 - G1 * E2, -G2 * C, -G2 * E2
    pc, pe = P * C, P * E2
    s11 = 2 * (h * u11 + pc * u21)
    s22 = 2 * (pc * u12 + pe * u22)
    s12 = h * u12 + pc * u22 + pc * u11 + pe * u21
    lmax_s = (s11 + s22) / 2 + math.sqrt(((s11 - s22) / 2) ** 2 + s12**2)
    eig_h = [(h + pe) / 2 + sg * math.sqrt(((h - pe) / 2) ** 2 + pc**2) for sg in (1, -1)]
    return lmax_s + 2 * d * max(abs(e) for e in eig_h) ** 2


PAPER_1 = dict(A=-12.0, C=-8.9142, E1=1.17, E2=14.2628, G1=1.2191, G2=1.1819, P=0.5609)


@pytest.mark.parametrize("h", [0.5, 3.0, 5.8, 40.0])
@pytest.mark.parametrize("d", [0.0, 0.803, 2.0])
def test_theorem1_value_matches_hand_computation(h, d):
    p = PAPER_1
    system = LinearSystem.from_values(p["A"], p["C"], p["E1"], p["E2"])
    G1, G2, P = (np.array([[p[k]]]) for k in ("G1", "G2", "P"))
    got = theorem1_value(system, G1, G2, P, d, np.array([[h]]))
    want = _theorem1_by_hand(**p, d=d, h=h)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(
        u_matrix(system, G1, G2),
        [[p["A"] - p["G1"] * p["C"], p["E1"] - p["G1"] * p["E2"]],
         [-p["G2"] * p["C"], -p["G2"] * p["E2"]]], rtol=1e-15)


def test_best_theorem1_finds_the_minimum_over_feasible_h1():
    p = PAPER_1
    system = LinearSystem.from_values(p["A"], p["C"], p["E1"], p["E2"])
    G1, G2, P = (np.array([[p[k]]]) for k in ("G1", "G2", "P"))
    d = 0.803
    val, H1, why = best_theorem1(system, G1, G2, P, d)
    assert why == ""
    base = (p["P"] * p["C"]) ** 2 / (p["P"] * p["E2"])  # H > 0  <=>  h1 > (PC)^2 / (P E2)
    assert H1[0, 0] > base
    # the expression is convex in h1: a dense grid over h1 > base brackets the optimum
    grid = base + np.logspace(-6, 3, 4001)
    vals = [_theorem1_by_hand(**p, d=d, h=float(h)) for h in grid]
    assert val == pytest.approx(min(vals), rel=1e-4)
    assert val <= min(vals) + 1e-9
    assert val == pytest.approx(_theorem1_by_hand(**p, d=d, h=float(H1[0, 0])), rel=1e-9)


def test_best_theorem1_infeasible_when_p_e2_not_positive():
    system = LinearSystem.from_values(-12.0, -8.9142, 1.17, 14.2628)
    G1, G2 = np.array([[1.0]]), np.array([[1.0]])
    for P in (-0.1, 0.0):
        val, H1, why = best_theorem1(system, G1, G2, np.array([[P]]), 0.8)
        assert val == math.inf and H1 is None
        assert f"P_i E2 has eigenvalue {P * 14.2628:.4g} <= 0, so H_i > 0 is impossible" in why
    # m = 2 with P E2 not symmetric: H cannot be symmetric
    s2 = LinearSystem.from_values(-1.0, [[1.0]], [[1.0, 0.0]], [[1.0, 2.0]])
    val, _, why = best_theorem1(s2, np.zeros((1, 1)), np.zeros((2, 1)),
                                np.array([[1.0], [0.0]]), 0.1)
    assert val == math.inf and "not symmetric" in why


@pytest.mark.slow
def test_check_all_on_paper_reports_honestly():
    sc = load_linear_scenario("paper")
    d = max(float(np.linalg.norm(D, 2)) for D in sc.D)
    assert d == pytest.approx(0.912)
    checks = check_all(sc.system, sc.graph, sc.observer, sc.coupling, d, sc.run.t_end,
                       sc.trigger("dynamic"))
    by_name = {(c.reading, c.name): c for c in checks}
    assert len(by_name) == len(checks)  # one line per reading and name
    k = by_name["", "k_i(t) >= 0 on [0, T] (3.15)"]
    assert not k.certified
    assert k.margin == pytest.approx(-0.5, abs=1e-7)  # min of sin(t)/2 on [0, 10]
    for c in checks:
        assert isinstance(c, Check) and math.isfinite(c.margin), c.line()
        assert c.reading in ("", "printed", "proof")
        assert c.certified <= (c.margin > 0), c.line()  # never certified with a failing margin
        assert c.line().startswith("certified" if c.certified else "NOT certified")
    t1 = [c for c in checks if c.name.startswith("Theorem 1") and c.reading == "printed"]
    assert len(t1) == 5
    # measured: the printed (3.8) holds for follower 2 only (margin +3.5, at ||H|| = 2.7 >= 1,
    # so the printed step holds there); follower 1 worst (-231)
    assert [c.certified for c in t1] == [False, True, False, False, False]
    assert not by_name["printed", "Theorem 3 (3.23)"].certified
    # (3.22) on its own holds for A = -12 (docs/paper.md, the conditions):
    # -(-24 + 2 * 0.5 * 4.127) = 19.87
    assert by_name["printed", "Theorem 3 (3.22)"].certified
    assert by_name["printed", "Theorem 3 (3.22)"].margin == pytest.approx(19.87, abs=0.01)
    assert not by_name["printed", "Theorem 3, jointly"].certified
    # the supported form (2 d ||H||) holds for every follower: measured decay rates 2.6-5.6
    t1s = [c for c in checks if c.name.startswith("Theorem 1") and c.reading == "proof"]
    assert len(t1s) == 5 and all(c.certified and c.margin > 2.5 for c in t1s)
    # so the proof reading's Theorem 3 holds jointly (measured +1.77, capped by r1 + 1/c2 <
    # r4); the certificate still fails on k_i(t) >= 0, shared by both readings
    joint = by_name["proof", "Theorem 3, jointly"]
    assert joint.certified and joint.margin == pytest.approx(1.765, abs=0.01)
    assert by_name["proof", "Theorem 3 (3.27) matrix, every K in the gains' box"].certified
    assert all(c.certified for c in checks if c.name.startswith("constraint under (3.16)"))
    assert certificate(checks, "proof")[1] == [k]
    assert not certificate(checks, "printed")[0]


def _invented():
    """Strongly stable scalar agents, small positive gains, fast observers."""
    system = LinearSystem.from_values(-20.0, 1.0, 0.1, 1.0)
    graph = Graph.ring(3, pinned=(0,))
    gains = ObserverGains.from_values(system, 3, 0.1, 10.0, 1.0)
    coupling = CouplingGains(["0.05*(1.5 + sin(t))"] * 3)
    return system, graph, gains, coupling


def test_theorem3_certified_on_a_well_conditioned_scenario():
    system, graph, gains, coupling = _invented()
    checks = check_all(system, graph, gains, coupling, 0.1, 10.0, DynamicTrigger(n=3))
    assert all(c.certified for c in checks), "\n".join(c.line() for c in checks)
    by_name = {(c.reading, c.name): c for c in checks}
    # measured: Theorem 1 value -6.97 per follower; the joint (c1, c2) margin is capped
    # by r4 - r1 - 1/c2 < 2 of the dynamic rule (measured 1.99)
    assert all(by_name["printed", f"Theorem 1 (3.8), follower {i}"].margin > 6.0
               for i in (1, 2, 3))
    for reading in ("printed", "proof"):
        joint = by_name[reading, "Theorem 3, jointly"].margin
        assert 1.5 < joint <= 2.0  # the search maximises the smallest of the three
        assert joint <= by_name[reading, "constraint under (3.16): r1 + 1/c2 < r4"].margin + 1e-9
        assert certificate(checks, reading) == (True, [])
    assert by_name["", "k_i(t) >= 0 on [0, T] (3.15)"].margin == pytest.approx(0.025, abs=1e-7)


def test_theorem3_fails_when_the_coupling_is_too_strong():
    system, graph, gains, _ = _invented()
    # kbar = 10: 2 kbar |L + Gamma| = 74.6 > -2 A = 40, so (3.22) cannot hold for any c1, c2
    checks = check_all(system, graph, gains, CouplingGains([10.0] * 3), 0.1, 10.0)
    by_name = {(c.reading, c.name): c for c in checks}
    assert not by_name["printed", "Theorem 3 (3.22)"].certified
    assert by_name["printed", "Theorem 3 (3.22)"].margin < 0
    assert all(by_name["printed", f"Theorem 1 (3.8), follower {i}"].certified for i in (1, 2, 3))
    # the matrix of (3.27) keeps the coupling's sign: K(L + Gamma) > 0 helps, and only
    # c2 K (L + Gamma)^2 K hurts, which c2 -> 0 removes; (3.23) then needs 1/c2 small: the
    # joint margin is what decides
    mat = by_name["proof", "Theorem 3 (3.27) matrix, every K in the gains' box"]
    assert mat.certified and mat.margin > by_name["printed", "Theorem 3 (3.22)"].margin
