"""Event-trigger rules: each fires exactly when its inequality holds, and eta stays positive."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_impl import dynamic_step_state
from scipy.integrate import solve_ivp

from controllers.errors import ConfigError
from controllers.sim.events import simulate
from controllers.triggers import (
    RULE_NAMES,
    ContinuousTrigger,
    DynamicTrigger,
    PeriodicTrigger,
    RelativeTrigger,
    StaticTrigger,
    make_trigger,
    parameter_names,
)
from scenarios.linear import load_linear_scenario

PAPER_DYN = dict(xi=2.0, r1=-1.0, r2=0.6, r3=-0.5, r4=1.0, alpha=3.0, eta0=0.1)


# -- the sampled rules (check_inplace) ---------------------------------------------------------
def _drive(trigger, eps_rows, z_rows=None, dt=0.01):
    """Feed one row of eps_sq (and z_sq) per step; return the (K, N) fire masks."""
    fires = []
    for k, eps in enumerate(eps_rows):
        z = np.zeros_like(eps) if z_rows is None else z_rows[k]
        fires.append(trigger.check_inplace(k * dt, np.asarray(eps, float), z, dt))
    return np.array(fires)


def test_static_fires_at_the_crossing_step_and_not_before():
    c = 0.04
    trig = StaticTrigger(n=3, threshold=c)
    # agent 0 reaches c exactly at step 4, agent 1 stays just below, agent 2 crosses at step 7
    eps = np.zeros((10, 3))
    eps[:, 0] = c * np.arange(10) / 4.0  # == c at k = 4 (margin exactly 0 fires)
    eps[:, 1] = c * (1 - 1e-12)
    eps[:, 2] = np.where(np.arange(10) < 7, 0.9 * c, 1.5 * c)
    eps[0] = 10 * c  # nobody fires at t = 0 (the initial broadcast is implicit)
    fires = _drive(trig, eps)
    assert np.flatnonzero(fires[:, 0]).tolist()[0] == 4
    assert not fires[:, 1].any()
    assert np.flatnonzero(fires[:, 2]).tolist() == [7, 8, 9]
    assert not fires[:4, 0].any() and not fires[:7, 2].any()
    np.testing.assert_array_equal(trig.last, [0.09, 0.0, 0.09])  # the last event times


def test_relative_fires_when_eps_reaches_sigma_z_plus_offset():
    sigma, offset = 0.5, 1e-3
    trig = RelativeTrigger(n=2, sigma=sigma, offset=offset)
    k = np.arange(12)
    z_sq = np.stack([np.full(12, 0.2), 0.1 + 0.01 * k], axis=1)
    thr = sigma * z_sq + offset
    eps = np.stack([thr[:, 0] * np.where(k < 5, 0.99, 1.0), thr[:, 1] * (0.5 + 0.1 * k)], axis=1)
    fires = _drive(trig, eps, z_sq)
    assert np.flatnonzero(fires[:, 0])[0] == 5  # ratio 0.99 before, exactly 1 at step 5
    assert np.flatnonzero(fires[:, 1])[0] == 5  # 0.5 + 0.1 k >= 1 first at k = 5
    assert not fires[:5].any()


def test_periodic_fires_every_period():
    dt, period = 0.01, 0.05
    trig = PeriodicTrigger(n=2, period=period)
    fires = _drive(trig, np.zeros((31, 2)), dt=dt)
    steps = np.flatnonzero(fires[:, 0])
    assert steps.tolist() == [5, 10, 15, 20, 25, 30]
    np.testing.assert_array_equal(fires[:, 0], fires[:, 1])
    assert trig.last[0] == pytest.approx(0.30, abs=1e-12)
    # a period that is not a multiple of dt fires at the first step at or after it
    trig = PeriodicTrigger(n=1, period=0.025)
    fires = _drive(trig, np.zeros((12, 1)), dt=dt)
    assert np.flatnonzero(fires[:, 0]).tolist() == [3, 6, 9]


def test_continuous_fires_at_every_step_after_zero():
    trig = ContinuousTrigger(n=3)
    fires = _drive(trig, np.zeros((5, 3)))
    assert not fires[0].any() and fires[1:].all()
    assert fires.sum(0).tolist() == [4, 4, 4]


def _eta_exact(t, dt, eta, eps, p):
    """Reference ZOH update of (3.17), written from the closed-form integral."""
    xi, a = p["xi"], p["alpha"]
    forced = p["r2"] * math.exp(-a * t) * (math.exp(-a * dt) - math.exp(-xi * dt)) / (xi - a)
    return math.exp(-xi * dt) * eta + p["r1"] * eps * (1 - math.exp(-xi * dt)) / xi + forced


def test_dynamic_fires_at_the_crossing_step_and_eta_follows_317():
    p = PAPER_DYN
    dt = 0.01
    trig = DynamicTrigger(n=3, **p)
    eta = np.full(3, p["eta0"])
    # the margin xi eta - r3 exp(-alpha t) - r4 eps reaches 0 at step CROSS[i]
    cross, frac_before = [3, 6, 20], [0.999, 0.5, 0.0]
    fired_at = [[] for _ in range(3)]
    for k in range(25):
        t = k * dt
        thr = (p["xi"] * eta - p["r3"] * math.exp(-p["alpha"] * t)) / p["r4"]
        frac = np.array([1.0 if k == cross[i] else frac_before[i] for i in range(3)])
        eps = frac * thr
        np.testing.assert_allclose(trig.state[:, 0], eta, rtol=1e-13, atol=0)
        fire = trig.check_inplace(t, eps, np.zeros(3), dt)
        for i in np.flatnonzero(fire):
            fired_at[i].append(k)
        eta = np.array([_eta_exact(t, dt, eta[i], 0.0 if fire[i] else eps[i], p)
                        for i in range(3)])
    assert fired_at == [[3], [6], [20]]
    assert trig.last[1] == pytest.approx(0.06, abs=1e-15)


def test_dynamic_step_state_matches_an_ode_solver():
    p = dict(PAPER_DYN, alpha=0.7)
    trig = DynamicTrigger(n=2, **p)
    t, dt, eps = 0.3, 0.05, np.array([0.02, 0.3])
    got = trig.step_state(t, dt, np.array([[0.4], [1.2]]), eps)
    for i, e0 in enumerate((0.4, 1.2)):
        sol = solve_ivp(lambda s, e, i=i: -p["xi"] * e + p["r1"] * eps[i]
                        + p["r2"] * np.exp(-p["alpha"] * s), (t, t + dt), [e0],
                        rtol=1e-12, atol=1e-14)
        assert got[i, 0] == pytest.approx(sol.y[0, -1], rel=1e-10)
    # alpha == xi: the limit branch of the closed form
    trig = DynamicTrigger(n=1, **dict(PAPER_DYN, alpha=2.0))
    got = trig.step_state(0.1, 0.05, np.array([[0.4]]), np.array([0.0]))[0, 0]
    sol = solve_ivp(lambda s, e: -2.0 * e + 0.6 * np.exp(-2.0 * s), (0.1, 0.15), [0.4],
                    rtol=1e-12, atol=1e-14)
    assert got == pytest.approx(sol.y[0, -1], rel=1e-10)


def test_max_dt_paper_values():
    trig = DynamicTrigger(n=5, **PAPER_DYN)
    # rho = 1: ln 2 / xi = 0.3466; ratio r1 r3 / (r4 r2) = 5/6: ln(6/5) / alpha = 0.06077
    assert trig.max_dt() == pytest.approx(math.log(1.2) / 3.0, rel=1e-12)
    assert DynamicTrigger(n=1, **dict(PAPER_DYN, alpha=0.0)).max_dt() == pytest.approx(
        math.log(2.0) / 2.0, rel=1e-12)
    # r3 <= r2 r4 / r1 violates (3.16): no sampling step keeps the guarantee
    assert DynamicTrigger(n=1, **dict(PAPER_DYN, r3=-0.7)).max_dt() == 0.0
    assert StaticTrigger(n=1).max_dt() == math.inf


def test_dynamic_constraints_report():
    trig = DynamicTrigger(n=5, **PAPER_DYN)
    cons = {text: (holds, margin) for text, holds, margin in trig.constraints(c2=2.0)}
    assert cons["r3 > r2 r4 / r1"] == (True, pytest.approx(-0.5 + 0.6))
    assert cons["r1 + 1/c2 < r4"] == (True, pytest.approx(1.0 + 1.0 - 0.5))
    bad = DynamicTrigger(n=5, **dict(PAPER_DYN, r3=-0.7))
    assert dict((t, h) for t, h, _ in bad.constraints())["r3 > r2 r4 / r1"] is False


def test_reset_restores_initial_state():
    trig = DynamicTrigger(n=2, **PAPER_DYN)
    fires = _drive(trig, np.full((5, 2), 10.0))
    assert fires.sum(0).tolist() == [4, 4]
    assert trig.last.tolist() == [0.04, 0.04]
    trig.reset()
    assert trig.last.tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(trig.state, [[0.1], [0.1]])


# -- the continuous-time simulator ---------------------------------------------------------
def test_continuous_static_events_are_exact_threshold_crossings(paper):
    c = 0.01
    tr = simulate(paper.continuous_loop(), paper.trigger("static", threshold=c), 0.5, dt_out=1e-3)
    assert tr.counts.sum() >= 10  # measured [14, 0, 0, 5, 0]
    # the min inter-event time (4.1e-3 s) exceeds dt_out: at most one event per grid interval,
    # so each jump of the held estimate is xhat(t_e) - held_before = eps at the event.
    assert tr.min_inter_event_times().min() > 2e-3
    jumps = np.diff(tr.held, axis=0)[:, :, 0]
    for i in range(tr.held.shape[1]):
        idx = np.flatnonzero(jumps[:, i] != 0.0)
        assert len(idx) == tr.counts[i]
        ev = tr.events[i][1:]
        np.testing.assert_array_equal(np.searchsorted(tr.t, ev), idx + 1)  # jumps where events are
        # margin c - |eps|^2 = 0 at the event: Brent xtol 1e-10 s makes it ~1e-12 relative
        np.testing.assert_allclose(jumps[idx, i] ** 2, c, rtol=1e-6)
    # between events the margin stays positive on the output grid (measured min 2.6e-5)
    margin = c - ((tr.xhat - tr.held) ** 2).sum(-1)
    assert margin.min() > 0.0


def test_continuous_dynamic_events_are_margin_zeros(paper):
    kw = dict(r4=20.0)  # a larger r4 makes the paper's dynamic rule fire early on (seed 1)
    p = paper.triggers["dynamic"] | kw
    loop = paper.continuous_loop()
    tr = simulate(loop, paper.trigger("dynamic", **kw), 0.25, dt_out=1e-3)
    assert tr.counts.tolist() == [7, 0, 0, 3, 0]  # measured
    eta = tr.trigger_state[..., 0]
    assert eta.min() > 0
    # margins > 0 on the grid between events (measured min 8.7e-4)
    eps_sq = ((tr.xhat - tr.held) ** 2).sum(-1)
    margin = p["xi"] * eta - p["r3"] * np.exp(-p["alpha"] * tr.t)[:, None] - p["r4"] * eps_sq
    assert margin.min() > 0.0
    # at each event, re-simulate exactly to the event time and evaluate the margin there with
    # the estimate held before the event: it is 0 up to the root tolerance and the solver's
    # rtol 1e-9 on eta and xhat (measured |margin| / terms < 4e-10).
    held_before = {i: tr.held[np.searchsorted(tr.t, tr.events[i][1:]) - 1, i, 0]
                   for i in range(5)}
    for i in (0, 3):
        for k, te in enumerate(tr.events[i][1:4]):  # the first three events of each agent
            end = simulate(loop, paper.trigger("dynamic", **kw), float(te), dt_out=float(te))
            for j in range(5):  # the rerun went through the same events before te
                np.testing.assert_allclose(end.events[j][end.events[j] < te - 1e-9],
                                           tr.events[j][tr.events[j] < te - 1e-9], atol=1e-8)
            eta_e = end.trigger_state[-1, i, 0]
            eps_e = (end.xhat[-1, i, 0] - held_before[i][k]) ** 2
            terms = p["xi"] * eta_e - p["r3"] * math.exp(-p["alpha"] * te)
            assert abs(terms - p["r4"] * eps_e) <= 1e-6 * terms


def test_continuous_periodic_events_every_period(paper):
    tr = simulate(paper.continuous_loop(), paper.trigger("periodic", period=0.1), 0.5, dt_out=1e-2)
    for ev in tr.events:
        np.testing.assert_allclose(ev, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5][: len(ev)], atol=1e-8)
        assert len(ev) >= 5  # 0.5 itself may fall on the last step or not


# -- construction errors ---------------------------------------------------------------------
def test_make_trigger_rejects_unknown_name():
    with pytest.raises(ConfigError, match="unknown trigger 'dynamc'; valid triggers: dynamic, "
                                          "static, relative, periodic, continuous"):
        make_trigger("dynamc", 3)
    with pytest.raises(ConfigError, match="unknown trigger 'x'"):
        parameter_names("x")


@pytest.mark.parametrize(
    ("name", "param", "valid"),
    [("dynamic", "r5", "xi, r1, r2, r3, r4, alpha, eta0"), ("static", "sigma", "threshold"),
     ("relative", "threshold", "sigma, offset"), ("periodic", "dt", "period"),
     ("continuous", "period", "none")],
)
def test_make_trigger_rejects_unknown_parameter(name, param, valid):
    with pytest.raises(ConfigError, match=f"trigger '{name}' has no parameter '{param}'; "
                                          f"valid: {valid}"):
        make_trigger(name, 3, **{param: 1.0})


def test_make_trigger_builds_every_rule():
    for name in RULE_NAMES:
        trig = make_trigger(name, 4)
        assert trig.name == name and trig.n == 4
        assert set(parameter_names(name)) <= set(vars(trig))


@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        (dict(r1=0.0), r"r1 must be < 0 .* got r1 = 0.0"),
        (dict(r1=0.5), r"r1 must be < 0"),
        (dict(r3=0.0), r"r3 must be < 0 .* got r3 = 0.0"),
        (dict(r3=1.0), r"r3 must be < 0"),
        (dict(r4=0.0), r"r4 must be > 0 .* got r4 = 0.0"),
        (dict(r4=-1.0), r"r4 must be > 0"),
        (dict(xi=0.0), r"xi must be > 0 for every agent"),
        (dict(xi=[2.0, -1.0, 2.0]), r"xi must be > 0 for every agent, got \[2.0, -1.0, 2.0\]"),
        (dict(xi=[2.0, 2.0]), r"xi must be one number or 3 \(one per agent\), got shape \(2,\)"),
        (dict(eta0=0.0), r"eta\(0\) must be > 0"),
        (dict(eta0=-1.0), r"eta\(0\) must be > 0"),
        (dict(alpha=-0.1), r"alpha must be >= 0"),
        (dict(r1=float("nan")), r"r1 must be < 0"),
    ],
)
def test_dynamic_trigger_rejects_invalid_parameters(kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        DynamicTrigger(n=3, **kw)


@pytest.mark.parametrize(
    ("cls", "kw", "pattern"),
    [(StaticTrigger, dict(threshold=0.0), "static threshold must be > 0"),
     (RelativeTrigger, dict(sigma=-1.0), "relative sigma must be > 0"),
     (RelativeTrigger, dict(offset=0.0), "relative offset must be > 0"),
     (PeriodicTrigger, dict(period=float("inf")), "period must be > 0"),
     (ContinuousTrigger, dict(n=0), "at least one agent")],
)
def test_other_triggers_reject_invalid_parameters(cls, kw, pattern):
    with pytest.raises(ConfigError, match=pattern):
        cls(**({"n": 2} | kw))


# -- Proposition 2: eta_i > 0 ----------------------------------------------------------------
@st.composite
def dynamic_params(draw):
    xi = draw(st.lists(st.floats(0.1, 10.0), min_size=1, max_size=4))
    r1 = draw(st.floats(-5.0, -0.01))
    r2 = draw(st.floats(0.01, 5.0))
    r4 = draw(st.floats(0.01, 5.0))
    r3 = draw(st.floats(0.01, 0.99)) * r2 * r4 / r1  # r2 r4 / r1 < r3 < 0
    alpha = draw(st.floats(0.0, 3.0))
    eta0 = draw(st.floats(1e-3, 10.0))
    return dict(xi=np.array(xi), r1=r1, r2=r2, r3=r3, r4=r4, alpha=alpha, eta0=eta0)


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(p=dynamic_params(), dt_frac=st.floats(0.01, 0.99), data=st.data())
def test_proposition2_sampled_eta_stays_positive_random_eps(p, dt_frac, data):
    n = len(p["xi"])
    trig = DynamicTrigger(n=n, **p)
    dt = dt_frac * min(trig.max_dt(), 1.0)
    assert dt > 0
    eps_rows = data.draw(st.lists(st.lists(st.floats(0.0, 10.0), min_size=n, max_size=n),
                                  min_size=1, max_size=30))
    for k, eps in enumerate(eps_rows):
        # t = 0 is the implicit broadcast, so eps(0) = 0 there (as the loop guarantees)
        trig.check_inplace(k * dt, np.array(eps) if k else np.zeros(n), np.zeros(n), dt)
        assert np.all(trig.state[:, 0] > 0)


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(p=dynamic_params(), dt_frac=st.floats(0.01, 0.99), data=st.data())
def test_proposition2_sampled_eta_stays_positive_adversarial_eps(p, dt_frac, data):
    """eps_sq drawn as a fraction of the current threshold: often just below it (worst case)."""
    n = len(p["xi"])
    trig = DynamicTrigger(n=n, **p)
    dt = dt_frac * min(trig.max_dt(), 1.0)
    fracs = data.draw(st.lists(st.lists(st.one_of(st.floats(0.0, 1.5), st.just(1 - 1e-9)),
                                        min_size=n, max_size=n), min_size=1, max_size=30))
    for k, fr in enumerate(fracs):
        t = k * dt
        thr = (trig.xi * trig.state[:, 0] - p["r3"] * math.exp(-p["alpha"] * t)) / p["r4"]
        eps = np.array(fr) * thr if k else np.zeros(n)  # eps(0) = 0: the implicit broadcast
        fire = trig.check_inplace(t, eps, np.zeros(n), dt)
        clear = np.abs(np.array(fr) - 1.0) > 1e-9  # at ratio 1 rounding decides
        np.testing.assert_array_equal(fire[clear], ((np.array(fr) > 1.0) & (k > 0))[clear])
        assert np.all(trig.state[:, 0] > 0)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True, database=None)
@given(seed=st.integers(0, 10_000), r4=st.floats(1.0, 30.0), eta0=st.floats(0.01, 1.0))
@pytest.mark.slow
def test_proposition2_continuous_eta_stays_positive(seed, r4, eta0):
    sc = load_linear_scenario("paper")
    tr = simulate(sc.continuous_loop(seed), sc.trigger("dynamic", r4=r4, eta0=eta0), 0.5,
                  dt_out=1e-2)
    assert np.all(np.isfinite(tr.trigger_state))
    assert tr.trigger_state.min() > 0


def test_dynamic_step_state_with_cached_factors_is_bitwise_the_reference():
    """step_state keeps the dt-only factors between calls; the result is the plain formula's
    bit for bit, also when dt changes and for xi == alpha (the psi limit)."""
    rng = np.random.default_rng(3)
    for xi, alpha in ((2.0, 0.05), ([0.5, 1.0, 3.0, 0.05], 0.05), ([0.5, 1.0, 3.0, 0.05], 0.0)):
        tr = make_trigger("dynamic", 4, xi=xi, r1=-1.0, r2=0.003, r3=-0.0025, r4=1.0,
                          alpha=alpha, eta0=0.001)
        for dt in (0.02, 0.02, 0.01, 0.02, 1e-3):
            for t in rng.uniform(0, 20, 3):
                state = rng.uniform(1e-4, 1e-2, (4, 1))
                eps = rng.uniform(0, 1e-3, 4)
                np.testing.assert_array_equal(tr.step_state(t, dt, state, eps),
                                              dynamic_step_state(tr, t, dt, state, eps))


def test_dynamic_cached_step_follows_parameter_changes():
    from controllers.triggers import DynamicTrigger

    tr = DynamicTrigger(3, xi=2.0, r1=-1.0, r2=0.6, r3=-0.5, r4=1.0, alpha=0.5, eta0=1.0)
    state = np.array([[0.5], [1.0], [2.0]])
    eps = np.array([0.1, 0.0, 0.3])
    for change in (lambda: None, lambda: tr.xi.__setitem__(1, 5.0),
                   lambda: setattr(tr, "alpha", 0.1), lambda: setattr(tr, "r1", -3.0),
                   lambda: setattr(tr, "r2", 0.2), lambda: setattr(tr, "xi", np.full(3, 0.7))):
        change()
        np.testing.assert_array_equal(tr.step_state(1.0, 0.02, state, eps),
                                      dynamic_step_state(tr, 1.0, 0.02, state, eps))


_RULES = [
    ("dynamic", dict(xi=2.0, r1=-1.0, r2=0.0005, r3=-0.0004, r4=1.0, alpha=0.0, eta0=0.001)),
    ("dynamic", dict(xi=[1.0, 2.0, 0.5, 3.0, 2.0], r1=-0.7, r2=0.002, r3=-0.001, r4=0.8,
                     alpha=0.3, eta0=0.002)),
    ("static", dict(threshold=4e-4)),
    ("relative", dict(sigma=0.05, offset=1e-4)),
    ("periodic", dict(period=0.05)),
]


@pytest.mark.parametrize("n", [5, 20])
@pytest.mark.parametrize("rule, dwell", [(k, d) for k in range(len(_RULES)) for d in (0.0, 0.05)
                                         if not (d and _RULES[k][0] == "periodic")])
def test_check_inplace_is_the_full_rule_bit_for_bit(rule, dwell, n):
    """check_inplace, with its quiet-instant path (no margin at or below zero, no heartbeat,
    no request left from the dwell: only the state moves; for the dynamic rule of a few agents
    in Python floats), against the rule taken in full at every instant
    (tests/reference_impl.py): the same broadcasts, states, counts and dwell requests, bit for
    bit, through broadcasts, heartbeats and a NaN error, for a team below SMALL_RULE and one
    above it."""
    from reference_impl import sampled_check

    from controllers import kernels
    from controllers.kernels.triggers import SMALL_RULE

    name, params = _RULES[rule]  # (a clock takes no dwell)
    dt = 0.01
    assert (n <= SMALL_RULE) == (n == 5)
    if isinstance(params.get("xi"), list):
        params = {**params, "xi": (params["xi"] * n)[:n]}
    fast, ref = (make_trigger(name, n, **params, **({"dwell": dwell} if dwell else {}))
                 for _ in range(2))
    kernels.fast(fast)  # the twin the loop runs (the dynamic rule's; the others have none)
    rng = np.random.default_rng(rule)
    quiet = 0
    for k in range(400):
        t = k * dt
        eps = rng.uniform(0.0, 1.0, n) ** (6 if n == 5 else 20) * 2e-3  # some quiet instants
        if k == 350:
            eps[1] = np.nan  # from here agent 1's dynamic state is NaN: its margin too
        z = rng.uniform(0.0, 0.02, n)
        force = (rng.uniform(size=n) < 0.1) if k % 25 == 7 else None
        got = fast.check_inplace(t, eps.copy(), z, dt, None if force is None else force.copy())
        want = sampled_check(ref, t, eps.copy(), z, dt, force)
        assert got.dtype == bool and got.tolist() == want.tolist()
        quiet += not want.any()
        for attr in ("state", "last", "fired", "dwell_delayed", "_asked"):
            assert getattr(fast, attr).tobytes() == getattr(ref, attr).tobytes(), (k, attr)
    assert 0 < ref.fired.sum() and quiet > 40  # both paths were taken


def test_exp_of_both_zeros_is_one():
    """DynamicTrigger keeps exp(-alpha t) by its argument compared with ==, which does not tell
    -0 from +0: both give exactly 1."""
    from controllers.portable import exp_scalar

    assert exp_scalar(0.0) == exp_scalar(-0.0) == 1.0
    tr = DynamicTrigger(2, alpha=0.0)
    assert tr._exp_at(0.0) == tr._exp_at(3.0) == 1.0
    tr.alpha = 0.5
    assert tr._exp_at(3.0) == exp_scalar(-1.5)  # a new argument: computed afresh


# -- the compiled check of the dynamic rule (controllers/kernels/triggers.py) -------------------
def _compiled_dynamic_check(monkeypatch):
    """The numba-compiled dynamic_check (also when DETC_JIT=0 is set for the run)."""
    from controllers import kernels
    from controllers.kernels.triggers import dynamic_check

    monkeypatch.setenv(kernels.ENV, "1")
    k = kernels.compiled(dynamic_check)
    assert k is not None
    return k


def _kernel_against_numpy(kernel, n, dwell, alpha, r4, seed):
    """Drive the twin of a DynamicTrigger whose check is ``kernel`` and the twin with its
    kernel off (its Python path, which test_check_inplace_is_the_full_rule_bit_for_bit holds to the
    full rule) through the same instants; after every check the returned mask and every piece of the
    rule's state must be the same bytes. The inputs: quiet instants, broadcasts, heartbeats, t = 0
    (twice), margins exactly zero, eps_sq of -0.0, +0.0 and NaN (first agent and others, so both
    quiet-instant tests meet a NaN where they differ), a NaN state, and dwell requests left set
    while ``_asked_any`` says none (the quiet instant then leaves them, the full rule would not)."""
    xi = np.random.default_rng(seed + 100).uniform(0.5, 3.0, n)
    params = dict(xi=xi, r1=-0.7, r2=0.002, r3=-0.001, r4=r4, alpha=alpha, eta0=0.002)
    from controllers import kernels

    fast, ref = (DynamicTrigger(n, **params, dwell=dwell) for _ in range(2))
    kernels.fast(fast)._kernel = kernel
    kernels.fast(ref)._kernel = None
    rng = np.random.default_rng(seed)
    dt = 0.01
    paths = {"quiet": 0, "fire": 0}
    p = math.log(0.5) / math.log(1.0 - 0.5 / n)  # each agent over 3e-3 with odds 1 / (2n)
    for k in range(-1, 300):
        t = max(k, 0) * dt
        eps = rng.uniform(0.0, 1.0, n) ** p * 6e-3
        roll = rng.uniform()
        if roll < 0.08:  # a margin exactly zero: xi eta - r3 e - r4 eps == 0
            i = int(rng.integers(n))
            g0 = ref.xi[i] * ref.state[i, 0] - ref.r3 * ref._exp_at(t)
            eps[i] = g0 if r4 == 1.0 else g0 / r4
        elif roll < 0.16:
            eps[rng.integers(n)] = np.nan
        elif roll < 0.22:
            eps[0] = np.nan
        elif roll < 0.30:
            eps[rng.uniform(size=n) < 0.5] = -0.0
        elif roll < 0.36:
            eps[:] = 0.0
        force = (rng.uniform(size=n) < 0.2) if rng.uniform() < 0.15 else None
        if k == 100:  # the clock back at 0 after broadcasts long ago, every request set
            t, eps[:] = 0.0, 1.0
            for tr in (fast, ref):
                tr.last = np.full(n, -1.0)
                if dwell:
                    tr._asked, tr._asked_any = np.ones(n, bool), True
        if k == 260:  # a NaN state for one agent from here on
            for tr in (fast, ref):
                tr.state = tr.state.copy()
                tr.state[n // 2, 0] = np.nan
        elif k < 260 and np.isnan(ref.state).any():  # a NaN eps_sq made a NaN eta: a new one
            for tr in (fast, ref):
                tr.state = np.where(np.isnan(tr.state), 0.0015, tr.state)
        if dwell and rng.uniform() < 0.05 and not ref._asked_any:
            stale = rng.uniform(size=n) < 0.3
            for tr in (fast, ref):
                tr._asked = stale.copy()
        got = fast.check_inplace(t, eps.copy(), eps, dt, None if force is None else force.copy())
        want = ref.check_inplace(t, eps.copy(), eps, dt, None if force is None else force.copy())
        assert got.dtype == bool and got.shape == (n,)
        assert got.tobytes() == want.tobytes(), k
        assert fast.state.shape == (n, 1) and fast.state.dtype == np.float64
        for attr in ("state", "last", "fired", "dwell_delayed", "_asked"):
            assert getattr(fast, attr).tobytes() == getattr(ref, attr).tobytes(), (k, attr)
        assert fast._asked_any == ref._asked_any, k
        paths["fire" if want.any() else "quiet"] += 1
    assert paths["quiet"] > 20 and paths["fire"] > 20  # both paths were taken
    assert ref.fired.sum() > 0 and (not dwell or ref.dwell_delayed.sum() > 0)


_KERNEL_CASES = [(n, dwell, alpha, r4) for n in (1, 4, 16, 17, 40) for dwell in (0.0, 0.05)
                 for alpha, r4 in ((0.0, 1.0), (0.3, 0.8), (0.3, 1.0))]


@pytest.mark.parametrize("n, dwell, alpha, r4", _KERNEL_CASES)
def test_dynamic_check_plain_function_is_the_numpy_path_bit_for_bit(n, dwell, alpha, r4):
    """dynamic_check uncompiled (a plain Python function) in place of the compiled one."""
    from controllers.kernels.triggers import dynamic_check

    _kernel_against_numpy(dynamic_check, n, dwell, alpha, r4, seed=n + int(100 * dwell))


@pytest.mark.parametrize("n, dwell, alpha, r4", _KERNEL_CASES)
def test_dynamic_check_compiled_is_the_numpy_path_bit_for_bit(n, dwell, alpha, r4,
                                                               monkeypatch):
    """dynamic_check compiled by numba."""
    kernel = _compiled_dynamic_check(monkeypatch)
    _kernel_against_numpy(kernel, n, dwell, alpha, r4, seed=n + int(100 * dwell))


def test_dynamic_check_is_left_to_numpy_where_it_does_not_apply(monkeypatch):
    """A subclass (a rule of the user's own) gets no twin; on the twin, an int instant, other
    dtypes or shapes and a heartbeat that is not a bool mask take the plain path
    (dynamic_check is not called); the kernel is not pickled (nor copied) and comes back with
    the object."""
    import copy
    import pickle

    from reference_impl import PlainDynamicTrigger

    from controllers import kernels
    from controllers.kernels import triggers as twin

    calls = []

    def spy(*args):
        calls.append(1)
        return twin.dynamic_check(*args)

    eps = np.full(3, 1e-3)
    plain = kernels.fast(PlainDynamicTrigger(3))
    assert type(plain) is PlainDynamicTrigger and not hasattr(plain, "_kernel")
    tr = kernels.fast(DynamicTrigger(3, dwell=0.05))
    assert type(tr) is twin.FastDynamicTrigger
    tr._kernel = spy
    tr.check_inplace(1, eps, eps, 0.01)  # an int instant: numpy's exp, as before
    tr.check_inplace(0.5, eps.astype(np.float32), eps, 0.01)
    with pytest.raises(TypeError):  # numpy's refusal, as before
        bad = kernels.fast(DynamicTrigger(3))
        bad._kernel = spy
        bad.check_inplace(0.5, eps, eps, 0.01, np.ones(3, dtype=int))
    tr.check_inplace(0.5, eps, eps, 0.01, np.ones(1, dtype=bool))  # a broadcast heartbeat
    assert calls == []
    tr.check_inplace(0.5, eps, eps, 0.01)
    assert calls == [1]
    monkeypatch.setenv("DETC_JIT", "0")
    for other in (pickle.loads(pickle.dumps(tr)), copy.deepcopy(tr), copy.copy(tr)):
        assert "_kernel" not in other.__getstate__() and other._kernel is None
        assert other.state.tobytes() == tr.state.tobytes()
