"""The dwell (minimum inter-event time) of the event rules, on both plants."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.errors import ConfigError
from controllers.sim.events import simulate
from controllers.sim.reference import simulate_reference
from controllers.theorems.conditions import check_all
from controllers.triggers import (
    DynamicTrigger,
    PeriodicTrigger,
    RelativeTrigger,
    StaticTrigger,
    make_trigger,
)


def _drive(trigger, eps_rows, dt):
    return np.array([trigger.check_inplace(k * dt, np.asarray(e, float), np.zeros(len(e)), dt)
                     for k, e in enumerate(eps_rows)])


def test_a_rule_that_always_asks_is_served_once_per_dwell():
    dt, dwell = 0.02, 0.1  # the dwell is 5 steps: it must end on a step, not one after
    eps = np.full((31, 2), 1.0)  # far above both thresholds at every step
    free = _drive(StaticTrigger(n=2, threshold=0.01), eps, dt)
    gated = _drive(StaticTrigger(n=2, threshold=0.01, dwell=dwell), eps, dt)
    assert free[1:].all() and not free[0].any()
    for i in range(2):
        assert np.flatnonzero(gated[:, i]).tolist() == [5, 10, 15, 20, 25, 30]


def test_a_rule_that_asked_in_the_dwell_fires_at_its_end_and_a_quiet_one_does_not():
    dt, dwell, c = 0.01, 0.2, 0.04
    trig = StaticTrigger(n=3, threshold=c, dwell=dwell)
    eps = np.zeros((60, 3))
    eps[:, 0] = np.where(np.arange(60) >= 3, 2 * c, 0.0)  # asks from t = 0.03 on: waits to 0.2
    eps[:, 1] = np.where(np.arange(60) == 30, 2 * c, 0.0)  # asks once at 0.30, outside the dwell
    eps[25:, 2] = 0.5 * c  # never asks
    fires = _drive(trig, eps, dt)
    assert np.flatnonzero(fires[:, 0]).tolist() == [20, 40]  # after the dwell, and again
    assert np.flatnonzero(fires[:, 1]).tolist() == [30]
    assert not fires[:, 2].any()


def test_the_broadcasts_the_dwell_delayed_are_counted_and_nothing_else_changes():
    """Trigger.dwell_delayed: the rule asked inside the dwell and was served at its end."""
    dt, dwell, c = 0.01, 0.2, 0.04
    eps = np.zeros((60, 4))
    eps[:, 0] = np.where(np.arange(60) >= 3, 2 * c, 0.0)  # asks from 0.03 on: fires at 0.2, 0.4
    eps[:, 1] = np.where(np.arange(60) == 30, 2 * c, 0.0)  # asks once at 0.30, after the dwell
    eps[5, 2] = 2 * c  # asks once at 0.05, inside the dwell, then is quiet: no broadcast
    eps[[5, 30], 3] = 2 * c  # asks inside the dwell (0.05) and later on its own (0.30)
    gated = StaticTrigger(n=4, threshold=c, dwell=dwell)
    fires = _drive(gated, eps, dt)
    assert np.flatnonzero(fires[:, 0]).tolist() == [20, 40]
    assert np.flatnonzero(fires[:, 3]).tolist() == [30]
    assert gated.fired.tolist() == [2, 1, 0, 1]
    assert gated.dwell_delayed.tolist() == [2, 0, 0, 0]  # robot 3 was not served at the end
    free = StaticTrigger(n=4, threshold=c)
    _drive(free, eps, dt)
    assert free.dwell_delayed.tolist() == [0, 0, 0, 0] and free.fired.sum() > gated.fired.sum()
    gated.reset()
    assert gated.dwell_delayed.tolist() == [0] * 4 and gated.fired.tolist() == [0] * 4


def test_a_heartbeat_inside_the_dwell_is_not_a_delayed_broadcast():
    dt, dwell, c = 0.01, 0.2, 0.04
    trig = StaticTrigger(n=1, threshold=c, dwell=dwell)
    for k in range(25):
        force = np.array([k == 10])  # a heartbeat at 0.10, while the rule asks from 0.05 on
        trig.check_inplace(k * dt, np.array([2 * c if k >= 5 else 0.0]), np.zeros(1), dt, force)
    assert trig.fired.tolist() == [1] and trig.dwell_delayed.tolist() == [0]
    for k in range(25, 31):  # the heartbeat's dwell ends at 0.30; the rule asked through it
        trig.check_inplace(k * dt, np.array([2 * c]), np.zeros(1), dt)
    assert trig.fired.tolist() == [2] and trig.dwell_delayed.tolist() == [1]


def test_gated_margin_is_continuous_and_the_rule_margin_is_untouched():
    trig = RelativeTrigger(n=1, sigma=0.5, offset=1e-3, dwell=0.3)
    eps, z = np.array([0.5]), np.array([0.1])
    rule = trig.rule_margin(0.0, trig.state, eps, z, np.array([0.0]))  # 0.05 + 1e-3 - 0.5
    assert rule[0] == pytest.approx(-0.449)
    for since in (0.0, 0.1, 0.29):
        g = trig.margin(0.0, trig.state, eps, z, np.array([since]))
        assert g[0] == pytest.approx(0.3 - since, abs=1e-8)  # silent, falling to 0 at the end
    assert trig.margin(0.0, trig.state, eps, z, np.array([0.3]))[0] == pytest.approx(0.0,
                                                                                     abs=1e-8)
    # after the dwell the gated margin has the rule's sign (the same zeros, so the same
    # events) and is the rule's value once that exceeds dwell - since
    late = trig.margin(0.0, trig.state, eps, z, np.array([0.31, 5.0]))
    assert late[0] < 0 and late[1] == rule[0]
    quiet = trig.margin(0.0, trig.state, np.array([0.0]), z, np.array([0.31]))
    assert quiet[0] == trig.rule_margin(0.0, trig.state, np.array([0.0]), z, 0.31)[0] > 0


def test_dynamic_rule_eta_follows_317_through_the_dwell():
    """The dwell gates the broadcast only: eta integrates (3.17) with the growing eps."""
    kw = dict(xi=2.0, r1=-1.0, r2=0.6, r3=-0.5, r4=1.0, alpha=0.0, eta0=0.1)
    free, gated = DynamicTrigger(n=1, **kw), DynamicTrigger(n=1, dwell=0.5, **kw)
    dt = 0.01
    for k in range(40):  # eps^2 = 1: the free rule fires at once, the gated one waits
        free.state = free.step_state(k * dt, dt, free.state, np.ones(1))
        assert not gated.check_inplace(k * dt, np.ones(1), np.zeros(1), dt).any()
    np.testing.assert_allclose(gated.state, free.state, rtol=1e-12)
    assert gated.state[0, 0] < 0  # below zero inside the dwell, as the module docstring says


@pytest.mark.slow
def test_continuous_simulator_keeps_the_dwell_and_agrees_with_the_reference(paper):
    loop = paper.continuous_loop()
    c, dwell = 0.01, 0.05
    # measured: without the dwell [14, 0, 0, 5, 0] events, the shortest gap 4.1e-3 s; with
    # it [6, 0, 0, 4, 0], gaps of at least 0.05 s
    free = simulate(loop, paper.trigger("static", threshold=c), 0.5, dt_out=1e-2)
    fast = simulate(loop, paper.trigger("static", threshold=c, dwell=dwell), 0.5, dt_out=1e-2)
    ref = simulate_reference(loop, paper.trigger("static", threshold=c, dwell=dwell), 0.5,
                             h=1e-4, dt_out=1e-2)
    assert free.min_inter_event_times().min() < dwell  # the free rule talks faster (4e-3 s)
    assert fast.counts.sum() < free.counts.sum()
    gaps = np.concatenate([np.diff(ev) for ev in fast.events if len(ev) > 1])
    assert gaps.min() >= dwell - 1e-8
    # the free rule's bursts become events exactly one dwell apart (late, at the gate)
    assert np.sum(np.abs(gaps - dwell) < 1e-8) >= 3
    assert fast.counts.tolist() == ref.counts.tolist()
    for ea, eb in zip(fast.events, ref.events, strict=True):
        np.testing.assert_allclose(ea, eb, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-7)


def test_dwell_errors_name_the_value_and_the_rules():
    with pytest.raises(ConfigError, match="trigger 'static': dwell must be a finite number "
                                          "of seconds >= 0, got -0.1"):
        StaticTrigger(n=2, threshold=0.1, dwell=-0.1)
    with pytest.raises(ConfigError, match="trigger 'periodic' takes no dwell .* dwell applies "
                                          "to: dynamic, static, relative"):
        PeriodicTrigger(n=2, period=0.1, dwell=0.2)
    with pytest.raises(ConfigError, match="trigger 'continuous' takes no dwell .* dwell "
                                          "applies to: dynamic, static, relative"):
        make_trigger("continuous", 2, dwell=0.2)
    with pytest.raises(ConfigError, match="trigger 'dynamic': dwell must be a finite number, "
                                          "got nan"):
        make_trigger("dynamic", 2, dwell=float("nan"))
    assert make_trigger("relative", 2, dwell=0.25).dwell == 0.25


@pytest.mark.slow
def test_check_says_the_dwell_is_not_certified(paper):
    sc = paper
    trig = sc.trigger("dynamic", dwell=0.4)
    checks = check_all(sc.system, sc.graph, sc.observer, sc.coupling, 1.0, 1.0, trig)
    line = [c for c in checks if c.name.startswith("dwell")]
    assert len(line) == 1 and not line[0].certified
    assert "outside Theorems 3-4" in line[0].detail and "0.4 s" in line[0].detail
    plain = check_all(sc.system, sc.graph, sc.observer, sc.coupling, 1.0, 1.0,
                      sc.trigger("dynamic"))
    assert not [c for c in plain if c.name.startswith("dwell")]


@pytest.mark.slow
def test_robot_scenario_reads_the_dwell_and_each_robot_keeps_it(tmp_path):
    import scenarios
    from robots.run import run_robots
    from scenarios.robots import parse

    data = scenarios.load("transport")
    data["trigger"]["dynamic"]["dwell"] = 0.7  # not the preset's 0.5: the file's value is read
    sc = parse(data, seconds=6.0, seed=0)
    s = run_robots(sc, tmp_path / "run", video=False, figures=False, progress=False)
    log = np.load(tmp_path / "run" / "log.npz")
    # the log lists each robot's instants, its t = 0 broadcast (not counted) first
    assert s.team.transmissions_total == np.sum(log["event_times"] > 0) > 0
    for i in range(4):  # the preset has 4 robots
        t = np.sort(log["event_times"][log["event_robot"] == i])
        assert t[0] == 0.0 and np.diff(t).min() >= 0.7 - 1e-9, (i, t)
    assert s.row()["min_inter_event_time"] >= 0.7 - 1e-9  # what the summary reports
    for key, value, match in (
            ("periodic", 0.2, "unknown key 'dwell' in \\[trigger.periodic\\]; valid keys: "
                              "period"),
            ("dynamic", -1.0, "trigger 'dynamic': dwell must be a finite number of seconds"),
            ("static", "0.5", "trigger 'static': dwell must be a finite number, got '0.5'")):
        bad = scenarios.load("transport")
        bad["trigger"].setdefault(key, {})["dwell"] = value
        with pytest.raises(ConfigError, match=match):
            parse(bad)
