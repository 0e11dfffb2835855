"""Adaptive observer (3.4)-(3.5): convergence, the sampled stepper against a plain loop, shapes."""

from __future__ import annotations

import numpy as np
import pytest
from reference_impl import PlainObserver, observer_rhs
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import place_poles

from controllers.errors import ConfigError
from controllers.graphs.graph import Graph
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import Observer, ObserverGains
from controllers.sim.continuous import ContinuousLoop
from controllers.sim.events import simulate
from controllers.triggers import make_trigger
from scenarios.linear import load_linear_scenario

# A small 2-state system with a 2-dimensional sinusoidal disturbance (D_i a rotation at w_i).
A2 = np.array([[0.0, 1.0], [-2.0, -1.0]])
C2 = np.eye(2)
E1_2 = np.eye(2)
E2_2 = np.array([[0.0, 0.0], [1.0, 0.0]])
OMEGAS = (1.0, 2.0, 0.5)
POLES = (-4.0, -5.0, -6.0, -7.0)


def _known_d_setup():
    """Per-agent gains placing the poles of the (known-D) error dynamics at POLES.

    With Dhat = D and P = 0 the error e = (x - xhat, d - dhat) obeys e' = U_i e, with
    U_i = [[A - G1 C, E1 - G1 E2], [-G2 C, D_i - G2 E2]], whatever the input u.
    """
    system = LinearSystem.from_values(A2, C2, E1_2, E2_2)
    Ds = np.array([[[0.0, w], [-w, 0.0]] for w in OMEGAS])
    G1, G2, U = [], [], []
    for D in Ds:
        Aa = np.block([[A2, E1_2], [np.zeros((2, 2)), D]])
        Ca = np.hstack([C2, E2_2])
        G = place_poles(Aa.T, Ca.T, POLES).gain_matrix.T
        G1.append(G[:2])
        G2.append(G[2:])
        U.append(Aa - G @ Ca)
    gains = ObserverGains.from_values(system, 3, np.array(G1), np.array(G2), np.zeros((3, 2, 2)))
    return system, gains, Ds, U


def test_known_d_observer_rhs_error_dynamics_are_exact():
    """observer_rhs alone: plant + observer integrated tightly, errors equal expm(U t) e(0)."""
    system, gains, Ds, U = _known_d_setup()
    for i in range(3):
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(U[i]).real), sorted(POLES), atol=1e-8)
    rng = np.random.default_rng(11)
    x0, d0 = rng.uniform(-2, 2, (3, 2)), rng.uniform(-2, 2, (3, 2))

    def f(t, z):
        x, d, xh, dh = z.reshape(4, 3, 2)
        u = np.array([[np.sin(3 * t), np.cos(t)]] * 3) * np.arange(1, 4)[:, None]  # any input
        y = x @ C2.T + d @ E2_2.T
        dx = x @ A2.T + u + d @ E1_2.T
        dd = np.einsum("iab,ib->ia", Ds, d)
        dxh, ddh, dDh = observer_rhs(system, gains, xh, dh, Ds, y, u)
        assert np.all(dDh == 0.0)  # P = 0: no adaptation
        return np.concatenate([dx, dd, dxh, ddh]).ravel()

    z0 = np.concatenate([x0, d0, np.zeros((3, 2)), np.zeros((3, 2))]).ravel()
    ts = np.linspace(0.0, 3.0, 7)
    sol = solve_ivp(f, (0, 3.0), z0, method="DOP853", t_eval=ts, rtol=1e-11, atol=1e-12)
    x, d, xh, dh = sol.y.T.reshape(len(ts), 4, 3, 2).transpose(1, 0, 2, 3)
    e = np.concatenate([x - xh, d - dh], axis=2)  # (K, N, 4)
    for k, t in enumerate(ts):
        pred = np.array([expm(U[i] * t) @ e[0, i] for i in range(3)])
        # DOP853 at rtol 1e-11 on states of size ~2: deviation measured ~1e-11
        np.testing.assert_allclose(e[k], pred, rtol=0, atol=1e-8)
    # the decay itself: |e(3)| <= ||expm(3 U_i)|| |e(0)|, with ||expm(3 U_i)|| <= 1e-3
    for i in range(3):
        bound = np.linalg.norm(expm(U[i] * 3.0), 2) * np.linalg.norm(e[0, i])
        assert np.linalg.norm(e[-1, i]) <= bound * (1 + 1e-6) + 1e-8
        assert bound < 5e-3
    assert np.abs(e[0]).max() > 0.5  # started far off


def test_known_d_closed_loop_estimation_errors_decay():
    """The same through the closed-loop simulator (fast right-hand side), with Dhat0 = D."""
    system, gains, Ds, U = _known_d_setup()
    rng = np.random.default_rng(0)
    loop = ContinuousLoop(
        system, Graph.ring(3, pinned=(0,)), gains, CouplingGains([1.0, "1 + sin(t)/2", 2.0]), Ds,
        rng.uniform(-2, 2, (3, 2)), rng.uniform(-2, 2, (3, 2)), rng.uniform(-2, 2, 2),
        np.zeros((3, 2)), np.zeros((3, 2)), Ds.copy(),
    )
    tr = simulate(loop, make_trigger("continuous", 3), 3.0, dt_out=0.05)
    np.testing.assert_array_equal(tr.Dhat, np.broadcast_to(Ds, tr.Dhat.shape))  # P = 0
    e = np.concatenate([tr.state_error, tr.disturbance_error], axis=2)
    for k in range(0, len(tr.t), 10):
        pred = np.array([expm(U[i] * tr.t[k]) @ e[0, i] for i in range(3)])
        # Radau at rtol 1e-9: measured deviation from the exact error dynamics ~5e-10
        np.testing.assert_allclose(e[k], pred, rtol=0, atol=1e-7)
    # slowest pole -4 (with transient growth): ||expm(3 U_i)|| < 1e-3, |e(0)| < 4
    assert np.abs(e[0]).max() > 0.5
    assert np.abs(e[-1]).max() < 4e-3


@pytest.mark.parametrize("mechanism", ["continuous", "dynamic"])
def test_unknown_d_paper_observer_converges(mechanism):
    """Paper Section 4, D unknown (Dhat0 = 0): errors fall by orders of magnitude, Dhat -> D."""
    sc = load_linear_scenario("paper")
    tr = simulate(sc.continuous_loop(), sc.trigger(mechanism), 5.0, dt_out=0.05, rtol=1e-8,
                  atol=1e-10)
    se = np.abs(tr.state_error).max(axis=(1, 2))
    de = np.abs(tr.disturbance_error).max(axis=(1, 2))
    dD = np.abs(tr.Dhat[:, :, 0, 0] - sc.D[None, :, 0, 0]).max(axis=1)
    assert se[0] > 1.0 and de[0] > 1.0 and dD[0] == pytest.approx(0.912)
    # seed 1 at t = 5 s, measured (both mechanisms): |x - xhat| 1.7e-6, |d - dhat| 1.7e-5,
    # |Dhat - D| 9.6e-6 (from 1.8, 1.9, 0.91); the bounds leave a factor ~50-100.
    assert se[-1] < 1e-4
    assert de[-1] < 1e-3
    assert dD[-1] < 1e-3
    # ... while the disturbance itself has grown like exp(0.8 t): it is tracked, not small
    assert np.abs(tr.d[-1]).max() > 10.0
    # and most of the way there already: at t = 4 s, |Dhat - D| < 0.1 (measured 0.059)
    assert dD[np.searchsorted(tr.t, 4.0)] < 0.1


def _random_observer(seed: int, n=4, n1=2, n2=3, m=2):
    rng = np.random.default_rng(seed)
    system = LinearSystem.from_values(
        rng.normal(size=(n1, n1)) - 2 * np.eye(n1), rng.normal(size=(n2, n1)),
        rng.normal(size=(n1, m)), rng.normal(size=(n2, m)),
    )
    gains = ObserverGains.from_values(
        system, n, rng.normal(size=(n, n1, n2)), rng.normal(size=(n, m, n2)),
        rng.normal(size=(n, m, n2)) * 0.3,
    )
    obs = Observer(system, gains, rng.normal(size=(n, n1)), rng.normal(size=(n, m)),
                   rng.normal(size=(n, m, m)) * 0.5)
    return system, gains, obs, rng


def _plain_step(system, gains, xhat, dhat, Dhat, y, u, dt, substeps):
    """Reference: RK4 over each agent separately, numpy per agent, y and u held."""
    s = system
    out_x, out_d, out_D = [], [], []
    for i in range(xhat.shape[0]):
        G1, G2, P = gains.G1[i], gains.G2[i], gains.P[i]

        def f(x, d, D, i=i, G1=G1, G2=G2, P=P):
            ytil = y[i] - s.C @ x - s.E2 @ d
            return (s.A @ x + u[i] + s.E1 @ d + G1 @ ytil, D @ d + G2 @ ytil,
                    np.outer(P @ ytil, d))

        x, d, D = xhat[i].copy(), dhat[i].copy(), Dhat[i].copy()
        h = dt / substeps
        for _ in range(substeps):
            k1 = f(x, d, D)
            k2 = f(x + h / 2 * k1[0], d + h / 2 * k1[1], D + h / 2 * k1[2])
            k3 = f(x + h / 2 * k2[0], d + h / 2 * k2[1], D + h / 2 * k2[2])
            k4 = f(x + h * k3[0], d + h * k3[1], D + h * k3[2])
            x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            d = d + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            D = D + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        out_x.append(x)
        out_d.append(d)
        out_D.append(D)
    return np.array(out_x), np.array(out_d), np.array(out_D)


@pytest.mark.parametrize(("seed", "substeps"), [(0, 1), (1, 3), (2, 10)])
def test_step_inplace_matches_plain_per_agent_loop(seed, substeps):
    system, gains, obs, rng = _random_observer(seed)
    xhat, dhat, Dhat = obs.xhat.copy(), obs.dhat.copy(), obs.Dhat.copy()
    for _ in range(5):
        y = rng.normal(size=(obs.n, system.n2))
        u = rng.normal(size=(obs.n, system.n1))
        obs.step_inplace(y, u, 0.01, substeps)
        xhat, dhat, Dhat = _plain_step(system, gains, xhat, dhat, Dhat, y, u, 0.01, substeps)
        # same arithmetic in a different order: agreement to round-off (~1e-15 measured)
        np.testing.assert_allclose(obs.xhat, xhat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs.dhat, dhat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs.Dhat, Dhat, rtol=0, atol=1e-12)
    assert np.abs(obs.Dhat - _random_observer(seed)[2].Dhat).max() > 1e-3  # it did adapt


def test_output_error_and_observer_rhs_shapes():
    system, gains, obs, rng = _random_observer(5)
    y = rng.normal(size=(4, 3))
    ytil = np.array([y[i] - system.C @ obs.xhat[i] - system.E2 @ obs.dhat[i] for i in range(4)])
    for i in range(4):
        np.testing.assert_allclose(
            ytil[i], y[i] - system.C @ obs.xhat[i] - system.E2 @ obs.dhat[i], atol=1e-14)
    dx, dd, dD = observer_rhs(system, gains, obs.xhat, obs.dhat, obs.Dhat, y,
                              np.zeros((4, 2)))
    assert dx.shape == (4, 2) and dd.shape == (4, 2) and dD.shape == (4, 2, 2)
    np.testing.assert_allclose(dD[2], np.outer(gains.P[2] @ ytil[2], obs.dhat[2]), atol=1e-14)


def test_gains_accept_shared_and_per_agent_scalars():
    scalar = LinearSystem.from_values(-12.0, -8.9142, 1.17, 14.2628)
    g = ObserverGains.from_values(scalar, 3, [1.0, 2.0, 3.0], 0.5, [[0.1]])
    assert g.G1.shape == (3, 1, 1) and g.G1[2, 0, 0] == 3.0
    np.testing.assert_array_equal(g.G2[:, 0, 0], [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(g.P[:, 0, 0], [0.1, 0.1, 0.1])
    assert g.n == 3


def test_gain_shape_errors_name_matrix_and_shapes():
    scalar = LinearSystem.from_values(-12.0, -8.9142, 1.17, 14.2628)
    with pytest.raises(ConfigError, match=r"G1 must have shape \(5, 1, 1\) .* got shape \(4,\)"):
        ObserverGains.from_values(scalar, 5, [1, 2, 3, 4], [1] * 5, [1] * 5)
    with pytest.raises(ConfigError, match=r"G2 must have shape \(5, 1, 1\) .* got shape \(6,\)"):
        ObserverGains.from_values(scalar, 5, [1] * 5, [1] * 6, [1] * 5)
    system = LinearSystem.from_values(A2, C2, E1_2, E2_2)
    with pytest.raises(ConfigError, match=r"P must have shape \(3, 2, 2\) .* or \(2, 2\) "
                                          r"\(shared\), got shape \(3, 2\)"):
        ObserverGains.from_values(system, 3, np.zeros((2, 2)), np.zeros((2, 2)),
                                  np.zeros((3, 2)))
    with pytest.raises(ConfigError, match=r"G1 has a non-finite entry at index \(1,\)"):
        ObserverGains.from_values(scalar, 3, [1, np.nan, 1], 1, 1)


def test_observer_initial_state_shape_errors():
    system, gains, _, _ = _random_observer(0)
    with pytest.raises(ConfigError, match=r"xhat0 must have shape \(4, 2\), got shape \(4, 3\)"):
        Observer(system, gains, np.zeros((4, 3)), np.zeros((4, 2)), np.zeros((4, 2, 2)))
    with pytest.raises(ConfigError, match=r"Dhat0 must have shape \(4, 2, 2\), got shape \(4, 2\)"):
        Observer(system, gains, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2)))


# -- the fast per-step path against the plain one -------------------------------------------
def _transport_observer(n=8, seed=0):
    """The robots' observer (shared gains), as scenarios.robots builds it."""
    from controllers.observer.design import design_observer, nominal_exosystem
    from models.paper_form import paper_matrices

    system = paper_matrices(-0.2 * np.eye(2))
    D0 = nominal_exosystem(0.5)
    gains = design_observer(system, D0, [-4.0, -5.0, -6.0, -7.0, -8.0, -9.0], n, 0.3)
    rng = np.random.default_rng(seed)
    obs = Observer(system, gains, rng.normal(size=(n, 2)), rng.normal(size=(n, 4)) * 0.1,
                   np.broadcast_to(D0, (n, 4, 4)) + rng.normal(size=(n, 4, 4)) * 0.01)
    return system, gains, obs, rng


def _twin(obs):
    return Observer(obs.system, obs.gains, obs.xhat, obs.dhat, obs.Dhat)


@pytest.mark.parametrize("substeps", [1, 2, 3])
@pytest.mark.parametrize("shared", [True, False])
def test_fast_step_matches_reference_over_hundreds_of_steps(substeps, shared):
    """step_inplace (packed, one matrix product per stage) against the plain reference (RK4
    on the equations as written, tests/reference_impl.py), a few hundred steps with random
    held y and u: the same integrator, so the difference is round-off (measured <= 2e-15
    relative, shared gains; 5e-16 per agent)."""
    if shared:
        system, gains, fast, rng = _transport_observer()
        steps, dt, scale = 300, 0.02, 0.3
    else:
        system, gains, fast, rng = _random_observer(7)
        steps, dt, scale = 40, 0.01, 0.3  # a random system: short, it need not be stable
    assert fast._shared is shared
    ref = PlainObserver.like(fast)
    for _ in range(steps):
        y = rng.normal(size=(fast.n, system.n2)) * scale
        u = rng.normal(size=(fast.n, system.n1)) * scale
        fast.step_inplace(y, u, dt, substeps)
        ref.step_inplace(y, u, dt, substeps)
    for a, b in ((fast.xhat, ref.xhat), (fast.dhat, ref.dhat), (fast.Dhat, ref.Dhat)):
        assert np.all(np.isfinite(b))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("seed", [0, 1])
def test_packed_rhs_matrix_is_the_observer_rhs(seed):
    """[s, y, u, dhat (x) [s, y]] @ M reproduces observer_rhs term by term."""
    from controllers.observer.adaptive import packed_rhs_matrix

    for system, gains, obs, rng in (_random_observer(seed), _transport_observer(5, seed)):
        n, n1, n2, m = obs.n, system.n1, system.n2, system.m
        M = packed_rhs_matrix(system, gains)
        y, u = rng.normal(size=(n, n2)), rng.normal(size=(n, n1))
        x, d, D = obs.xhat, obs.dhat, obs.Dhat
        s = np.hstack([x, d, D.reshape(n, m * m)])
        sy = np.hstack([s, y])
        feats = np.hstack([s, y, u, (d[:, :, None] * sy[:, None, :]).reshape(n, -1)])
        f = feats @ M if M.ndim == 2 else np.einsum("nk,nks->ns", feats, M)
        dx, dd, dD = observer_rhs(system, gains, x, d, D, y, u)
        np.testing.assert_allclose(f, np.hstack([dx, dd, dD.reshape(n, -1)]), rtol=0,
                                   atol=1e-12)


def test_estimates_are_views_that_a_step_replaces():
    """Arrays read before a step keep their values; the views are writable; setters copy."""
    system, gains, obs, rng = _transport_observer(3)
    x_before, D_before = obs.xhat, obs.Dhat
    kept = x_before.copy(), D_before.copy()
    obs.step_inplace(rng.normal(size=(3, 4)), rng.normal(size=(3, 2)), 0.02, 2)
    np.testing.assert_array_equal(x_before, kept[0])
    np.testing.assert_array_equal(D_before, kept[1])
    assert not np.array_equal(obs.xhat, kept[0])
    before = obs.xhat[1, 0]
    obs.xhat[1] += 0.5  # in place, as the tests of the consensus law do: it must stick
    assert obs.xhat[1, 0] == before + 0.5
    ref = _twin(obs)
    assert ref.xhat[1, 0] == obs.xhat[1, 0]
    obs.dhat = np.zeros((3, 4))
    assert np.all(obs.dhat == 0.0) and obs.Dhat.shape == (3, 4, 4)
    assert obs.all_finite()
    # a copy (pickle, deepcopy) rebuilds its buffers and steps exactly like the original
    import copy

    twin = copy.deepcopy(obs)
    y, u = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
    twin.step_inplace(y, u, 0.02, 2)
    obs.step_inplace(y, u, 0.02, 2)
    np.testing.assert_array_equal(twin.Dhat, obs.Dhat)
    twin.xhat[0] += 1.0  # the deep copy shares nothing with the original
    assert twin.xhat[0, 0] == obs.xhat[0, 0] + 1.0
    obs.Dhat[2, 1, 1] = np.nan
    assert not obs.all_finite() and twin.all_finite()


@pytest.mark.parametrize("substeps", [1, 2])
def test_fast_step_is_its_packed_evaluation_bit_for_bit(substeps):
    """step_inplace (preallocated buffers, the trailing all-zero exosystem entries left out of
    the products) against the same packed RK4 written out entry by entry in Python floats
    (tests/reference_impl.py): the same bits, signs of zero included, step after step. The
    robots' observer has such entries (an exosystem no agent adapts there), a random one
    need not."""
    from reference_impl import packed_observer_step

    for system, _, obs, rng in (_transport_observer(4, 1), _random_observer(3)):
        for _ in range(4):
            y = rng.normal(size=(obs.n, system.n2)) * 0.3
            u = rng.normal(size=(obs.n, system.n1)) * 0.3
            want = packed_observer_step(obs, y, u, 0.02, substeps)
            obs.step_inplace(y, u, 0.02, substeps)
            for got, ref in zip((obs.xhat, obs.dhat, obs.Dhat), want, strict=True):
                assert got.tobytes() == ref.tobytes()
    S = 2 + 4 + 16
    assert _transport_observer(4, 1)[2]._make_buffers()["T"].shape[1] < S  # rows left out


def test_all_finite_sees_every_entry():
    _, _, obs, _ = _transport_observer(3)
    assert obs.all_finite()
    for bad in (np.inf, -np.inf, np.nan):
        for view, idx in ((obs.xhat, (2, 1)), (obs.dhat, (0, 3)), (obs.Dhat, (1, 3, 2))):
            keep = view[idx]
            view[idx] = bad
            assert not obs.all_finite()
            view[idx] = keep
            assert obs.all_finite()
