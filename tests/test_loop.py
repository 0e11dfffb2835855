"""The sampled control loop on the linear plant: bookkeeping, convergence, agreement with the
continuous-time simulator, and its argument checks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from linear_plant import LinearPlant
from reference_impl import plain_loop

from controllers.errors import BadShape, BadValue, ConfigError, SimulationDiverged
from controllers.model.leader import Leader
from controllers.observer.adaptive import Observer
from controllers.sim.events import simulate
from controllers.sim.loop import SampledLoop, stack_records
from controllers.triggers import make_trigger


def _make(paper, trigger, ctrl_dt, D=None, plant_type=LinearPlant):
    cl = paper.continuous_loop()
    plant = plant_type(paper.system, paper.D if D is None else D, cl.x_init, cl.d_init)
    obs = Observer(paper.system, paper.observer, cl.xhat_init, cl.dhat_init, cl.Dhat_init)
    return SampledLoop(plant, obs, trigger, cl.law(), Leader(paper.system.A, cl.x0_init),
                       ctrl_dt)


def _run(loop, t_end):
    recs, xs = [], []
    for _ in range(int(round(t_end / loop.ctrl_dt))):
        xs.append(loop.plant.true_state())
        recs.append(loop.step())
    out = stack_records(recs)
    out["x"] = np.array(xs)
    return out


def test_sampled_loop_bookkeeping_and_convergence(paper):
    loop = _make(paper, paper.trigger("static", threshold=0.01), 1e-3)
    r = _run(loop, 1.0)
    assert r["t"].shape == (1000,) and r["t"][-1] == pytest.approx(0.999)
    for key in ("xhat", "dhat", "Dhat", "u", "x", "trigger_state"):
        assert np.all(np.isfinite(r[key])), key
    # consensus error x_i - x0 falls (measured 1.75 at t = 0 to 2.4e-3 at t = 0.999 s)
    ce = np.abs(r["x"] - r["x0"][:, None, :]).max(axis=(1, 2))
    assert ce[0] > 1.0 and ce[-1] < 1e-2 and ce[-100:].max() < ce[:100].min()
    # every transmission is counted once, by the network, and the trigger knows the last one
    counts = loop.network.counts
    assert counts.sum() >= 10  # measured [14, 0, 0, 6, 0]
    np.testing.assert_array_equal(counts, r["fire"].sum(axis=0))
    np.testing.assert_array_equal(loop.trigger.last, [ts[-1] for ts in loop.network.instants])
    for i in range(5):  # instants lie on the control grid, the first is the t = 0 broadcast
        ts = np.array(loop.network.instants[i])
        assert ts[0] == 0.0
        np.testing.assert_allclose(ts / 1e-3, np.round(ts / 1e-3), atol=1e-6)
    # the held estimate is the estimate at the agent's last broadcast
    k_last = np.flatnonzero(r["fire"][:, 0])[-1]
    np.testing.assert_array_equal(r["held"][-1, 0], r["xhat"][k_last, 0])
    # no inter-event time equal to ctrl_dt: no Zeno suspect (min measured 5 ms)
    assert not loop.zeno_suspects().any()


def test_continuous_rule_broadcasts_every_step(paper):
    loop = _make(paper, make_trigger("continuous", 5), 1e-3)
    r = _run(loop, 0.05)
    assert loop.network.counts.tolist() == [49] * 5
    np.testing.assert_array_equal(r["held"][1:], r["xhat"][1:])  # held = live estimate
    assert loop.zeno_suspects().all()  # every inter-event time equals ctrl_dt


@pytest.mark.slow
def test_sampled_loop_agrees_with_continuous_simulation_to_first_order(paper):
    ref = simulate(paper.continuous_loop(), paper.trigger("dynamic"), 1.0, dt_out=1e-2)
    errs = {}
    for dt in (1e-3, 5e-4):
        r = _run(_make(paper, paper.trigger("dynamic"), dt), 1.0)
        stride = int(round(1e-2 / dt))
        errs[dt] = max(np.abs(r["xhat"][::stride] - ref.xhat[:-1]).max(),
                       np.abs(r["x"][::stride] - ref.x[:-1]).max())
    # the sampled loop holds y and u over each period, a first-order method: measured
    # |xhat - xhat_ref| 2.78e-3 at ctrl_dt = 1e-3 and 1.39e-3 at 5e-4 (ratio 2.007).
    assert errs[1e-3] < 5e-3
    assert 1.8 < errs[1e-3] / errs[5e-4] < 2.2


def test_ctrl_dt_longer_than_max_dt_is_rejected(paper):
    trig = paper.trigger("dynamic")
    assert trig.max_dt() == pytest.approx(0.0608, abs=1e-4)
    # the wording states the bound, what a user needs to pick a period
    with pytest.raises(BadValue, match=r"ctrl_dt = 0.1 s is too long for the sampled dynamic "
                                          r"rule, which keeps eta > 0 \(without a dwell\) only "
                                          r"for steps <= 0.06077"):
        _make(paper, trig, 0.1)
    _make(paper, paper.trigger("dynamic"), 0.06)  # just below the bound is accepted
    _make(paper, paper.trigger("static"), 0.1)  # the static rule has no such bound
    for bad in (0.0, -1e-3, float("nan")):
        with pytest.raises(BadValue):
            _make(paper, paper.trigger("static"), bad)


def test_the_plant_declares_whether_its_actuators_saturate(paper):
    """Plant.saturates is declared on the type (False by default); the loop feeds the
    observers what a saturating plant says it realised, and the input itself otherwise."""
    from controllers.sim.loop import Plant
    from robots.plant import RobotPlant

    assert LinearPlant.saturates is False and RobotPlant.saturates is True
    assert issubclass(LinearPlant, Plant) and issubclass(RobotPlant, Plant)
    with pytest.raises(TypeError):
        Plant()  # abstract
    with pytest.raises(TypeError, match="must say what it realised"):
        type("Mute", (LinearPlant,), {"saturates": True})

    class HalfPlant(LinearPlant):
        saturates = True

        def applied_input(self):
            return 0.5 * self.u

    loop = _make(paper, paper.trigger("static", threshold=0.01), 1e-3, plant_type=HalfPlant)
    recs = [loop.step() for _ in range(3)]
    for r in recs:
        np.testing.assert_array_equal(r.u_applied, 0.5 * r.u)
    assert np.abs(recs[0].u).max() > 0
    free = _make(paper, paper.trigger("static", threshold=0.01), 1e-3).step()
    assert free.u_applied is free.u


def test_agent_count_mismatch_is_rejected(paper):
    with pytest.raises(BadShape):  # the trigger has 3 agents, the observer 5
        _make(paper, make_trigger("static", 3), 1e-3)


def test_sampled_loop_divergence_names_the_agent(paper):
    D = paper.D.copy()
    D[3] = 5e3  # d_3 overflows within a few 10 ms periods (measured: at t = 0.03 s)
    times = []
    for flag in ("1", "0"):  # the compiled observer step and numpy's (which warns)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("DETC_JIT", flag)
            loop = _make(paper, paper.trigger("static"), 1e-2, D=D)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                with pytest.raises(SimulationDiverged, match=r"agent 3") as ei:
                    _run(loop, 1.0)
        assert ei.value.agent == 3 and 0 < ei.value.time < 1.0
        times.append(ei.value.time)
    assert times[0] == times[1]  # the same instant either way


def test_leader_is_exact(paper):
    leader = Leader(paper.system.A, [1.5])
    for t in (0.0, 0.1, 0.7):
        assert leader(t)[0] == pytest.approx(1.5 * np.exp(-12.0 * t), rel=1e-13)


@pytest.mark.parametrize("mechanism", ["dynamic", "static"])
@pytest.mark.slow
def test_fast_paths_agree_with_their_plain_references_in_the_loop(paper, mechanism):
    """The sampled loop with the fast observer, law and trigger against the same loop on
    their plain references (tests/reference_impl.py: plain_loop): the same events, and
    trajectories equal to round-off (measured <= 3e-15 relative)."""
    def make():
        trig = (paper.trigger("static", threshold=0.01) if mechanism == "static"
                else paper.trigger("dynamic"))
        return _make(paper, trig, 1e-3)

    fast, plain = make(), plain_loop(make())
    a, b = _run(fast, 1.0), _run(plain, 1.0)
    np.testing.assert_array_equal(a["fire"], b["fire"])
    if mechanism == "static":
        assert a["fire"].sum() >= 10  # it does broadcast (measured 20)
    for key in ("xhat", "dhat", "Dhat", "u", "x", "trigger_state"):
        if b[key].size:  # (the static rule has no state)
            scale = np.abs(b[key]).max()
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12 * scale,
                                       err_msg=key)


def test_a_heartbeat_bounds_each_agents_silence(paper):
    """A rule that never fires broadcasts every ``heartbeat`` seconds with one; the rule's own
    events restart the count."""
    from controllers.network.channel import ChannelConfig

    def build(heartbeat, trigger):
        cl = paper.continuous_loop()
        plant = LinearPlant(paper.system, paper.D, cl.x_init, cl.d_init)
        obs = Observer(paper.system, paper.observer, cl.xhat_init, cl.dhat_init, cl.Dhat_init)
        return SampledLoop(plant, obs, trigger, cl.law(), Leader(paper.system.A, cl.x0_init),
                           0.01, channel=ChannelConfig(heartbeat=heartbeat))

    quiet = build(0.25, make_trigger("static", paper.n, threshold=1e12))
    _run(quiet, 1.0)
    for ts in quiet.network.instants:
        np.testing.assert_allclose(ts, [0.0, 0.25, 0.5, 0.75], atol=1e-9)
    clock = build(0.25, make_trigger("periodic", paper.n, period=0.1))
    _run(clock, 1.0)
    gaps = np.concatenate([np.diff(ts) for ts in clock.network.instants])
    np.testing.assert_allclose(gaps, 0.1, atol=1e-9)  # never silent long enough to matter
    with pytest.raises(ConfigError, match="heartbeat must be a longest silence > 0 s"):
        ChannelConfig(heartbeat=0.0)


def test_row_squares_are_summed_column_after_column_bit_for_bit():
    from controllers.sim.loop import _row_sq

    rng = np.random.default_rng(5)
    for cols in (1, 2, 3, 5):
        v = rng.normal(size=(7, cols))
        v[0] = -0.0
        want = []
        for row in v.tolist():
            acc = row[0] * row[0]
            for x in row[1:]:
                acc = acc + x * x
            want.append(acc)
        assert _row_sq(v).tolist() == want and _row_sq(v).shape == (7,)
