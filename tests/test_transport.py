"""The transport closed loop: short rollouts of the robots driven by the paper's agents."""

from __future__ import annotations

import json

import numpy as np
import pytest
from reference_impl import plain_loop

import scenarios
from controllers.errors import ConfigError
from robots.run import RunStopped, build, run_robots
from scenarios.robots import load_robot_scenario, parse


def _rollout(seconds=3.0, **kw):
    data = scenarios.load("transport")
    data["leader"] = {"offset": [0.3, -0.2]}  # the leader starts 0.36 m from the team
    sc = parse(data, seconds=seconds, **kw)
    plant, loop = build(sc)
    recs = [loop.step() for _ in range(int(round(seconds / sc.ctrl_dt)))]
    e = np.array([np.linalg.norm(plant_x - r.x0, axis=1) for r, plant_x in
                  zip(recs, _true_states(plant, loop, recs), strict=True)])
    return sc, plant, loop, recs, e


def _true_states(plant, loop, recs):
    # the state at each record's time is the measured position part of y (noise-free here)
    return [r.y[:, :2] for r in recs]


def test_closed_loop_is_finite_deterministic_and_error_falls():
    _, plant, loop, recs, e = _rollout()
    xhat = np.array([r.xhat for r in recs])
    assert np.all(np.isfinite(xhat)) and np.all(np.isfinite(e))
    assert plant.status() is None
    # from 0.36 m the error falls (consensus rate ~ a + k lambda_min(L + Gamma) ~ 0.6 1/s,
    # so exp(-0.6 * 3) ~ 0.17 without disturbance; the pushes and the mud keep some)
    assert e[0].min() > 0.3
    assert e[-10:].mean() < 0.5 * e[0].mean(), (e[0].mean(), e[-10:].mean())
    # transmissions are counted by the network; the trigger's last events are its last ones
    np.testing.assert_array_equal(loop.trigger.last, [ts[-1] for ts in loop.network.instants])
    # same seed, same everything
    _, _, _, recs2, _ = _rollout()
    np.testing.assert_array_equal(xhat, np.array([r.xhat for r in recs2]))
    np.testing.assert_array_equal(np.array([r.fire for r in recs]),
                                  np.array([r.fire for r in recs2]))


def test_observer_tracks_the_felt_disturbance():
    sc = load_robot_scenario("transport", seconds=3.0)
    plant, loop = build(sc)
    err = []
    for k in range(150):
        r = loop.step()
        if k >= 50:  # after the observer's transient (poles at -4 .. -9 1/s)
            err.append(np.linalg.norm(r.dhat[:, :2] - plant.ground_truth_disturbance(), axis=1))
    truth_scale = 0.05  # m/s: the pushes alone make the felt disturbance ~0.1 m/s
    assert np.sqrt(np.mean(np.square(err))) < 2 * truth_scale


@pytest.mark.slow
def test_run_writes_summary_log_and_figures(tmp_path):
    sc = load_robot_scenario("transport", seconds=1.0)
    s = run_robots(sc, tmp_path, video=False, progress=False)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data == json.loads(json.dumps(s.summary()))
    assert len(data["robots"]) == 4
    for key in ("transmissions", "min_inter_event_time", "rms_consensus_error",
                "rms_disturbance_estimation_error"):
        assert key in data["robots"][0]
    assert set(data["payload"]) >= {"delivered", "max_tilt_deg", "final_distance_to_goal_m"}
    assert data["scenario"] == "transport" and data["seed"] == sc.seed
    log = np.load(tmp_path / "log.npz")
    assert log["t"].shape == (50,) and log["xhat"].shape == (50, 4, 2)
    for name in ("consensus_error.png", "disturbance.png", "eta.png", "triggers.png",
                 "inter_event.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert {"dwell_delayed", "dwell_delayed_share"} <= set(data["robots"][0]) & set(data["team"])


def _margin_only_check(self, t, eps_sq, z_sq, dt, force=None):
    """Trigger.check_inplace as it was before the dwell's count: the margin alone decides."""
    fire = self.margin(t, self.state, eps_sq, z_sq, t - self.last) <= 0.0
    if force is not None:
        fire |= force
    if t <= 0:
        fire[:] = False
    if fire.any():
        self.last = np.where(fire, t, self.last)
        eps_sq = np.where(fire, 0.0, eps_sq)
    self.state = self.step_state(t, dt, self.state, eps_sq)
    return fire


def test_counting_the_dwells_delays_changes_no_logged_number(monkeypatch):
    """The default run (0.5 s dwell) logs the same arrays, bit for bit, with the count as with
    the margin alone; each delayed broadcast ends a gap of exactly one dwell."""
    from controllers.triggers import Trigger
    from robots.run import simulate_robots

    sc = load_robot_scenario("transport", seconds=3.0)
    counted = simulate_robots(sc)
    with monkeypatch.context() as m:
        m.setattr(Trigger, "check_inplace", _margin_only_check)
        plain = simulate_robots(sc)
    assert sorted(counted.log) == sorted(plain.log)
    for key, value in counted.log.items():
        assert value.shape == plain.log[key].shape and value.tobytes() == plain.log[key].tobytes()
    dwell = counted.result.trigger_parameters["dwell"]
    delayed = [r.dwell_delayed for r in counted.result.robots]
    assert sum(delayed) > 0  # the run's start: eta below zero, served at the dwell's ends
    for i, ev in enumerate(counted.instants):
        at_dwell = int(np.sum(np.abs(np.diff(ev) - dwell) < 1e-6))
        assert delayed[i] <= at_dwell
        r = counted.result.robots[i]
        assert r.dwell_delayed_share == pytest.approx(delayed[i] / r.transmissions)


@pytest.mark.slow
def test_diverging_run_stops_with_a_message_and_keeps_its_logs(tmp_path):
    data = scenarios.load("transport")
    data["push"]["amplitude"] = 400.0  # a shove no robot survives
    data["push"]["direction"] = 1.5707963
    sc = parse(data, seconds=4.0)
    with pytest.raises(RunStopped) as info:
        run_robots(sc, tmp_path, video=False, progress=False)
    msg = str(info.value)
    assert "t = " in msg and ("tipped" in msg or "ground" in msg or "non-finite" in msg)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stopped"] == msg
    assert summary["seconds_simulated"] < 4.0
    assert summary["payload"]["delivered"] is False
    assert np.load(tmp_path / "log.npz")["t"].size > 0


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.setdefault("team", {}).__setitem__(
            "slots", [[0, 0], [0.05, 0], [0, 0.5], [0.5, 0.5]]),
         "overlap"),
        (lambda d: d["patches"][0].__setitem__("friction", -0.2), "friction"),
        (lambda d: d.setdefault("run", {}).__setitem__("ctrl_dt", 0.003), "multiple"),
        (lambda d: d["trigger"].__setitem__("mechanism", "sometimes"), "valid triggers"),
        (lambda d: d["push"].__setitem__("amplitud", 3.0), "unknown key 'amplitud'"),
        (lambda d: d.__setitem__("robot", {}), "unknown key 'robot'"),
        (lambda d: d.setdefault("team", {}).__setitem__("pinned", []), "pinned"),
    ],
)
def test_bad_scenarios_fail_before_the_run(edit, match):
    data = scenarios.load("transport")
    edit(data)
    with pytest.raises(ConfigError, match=match):
        parse(data)


def _team_error(tmp_path, name, **kw):
    sc = load_robot_scenario("transport", **kw)
    s = run_robots(sc, tmp_path / name, video=False, figures=False, progress=False)
    return s


@pytest.mark.slow
def test_compensation_clearly_lowers_the_consensus_error(tmp_path):
    # Same terrain, same gusts, 6 s (bumps and the mud patch). `detc claims` measured the
    # ratio (no compensation / compensation) at 1.8 for this seed over 6 s and 1.7-2.0 for
    # seeds 0-3 over the full 20 s; 1.4 leaves room for platform rounding in the physics.
    on = _team_error(tmp_path, "on", seconds=6.0, seed=0)
    off = _team_error(tmp_path, "off", seconds=6.0, seed=0, compensate=False)
    assert on.compensation is True and off.compensation is False
    e_on, e_off = (s.team.rms_consensus_error for s in (on, off))
    assert e_off > 1.4 * e_on, (e_on, e_off)


@pytest.mark.slow
def test_the_model_hold_talks_far_less_at_no_larger_error(tmp_path):
    # 6 s of the default transport, seed 0, dynamic rule: the zero-order hold sent 412
    # messages at 0.0399 m RMS, the model hold 25 at 0.0387 m (seeds 1-3: 405-408 against
    # 24-33, at 0.97-1.04 times the error). At most half the messages, as the issue asks, and
    # an error within 5 % (the physics' rounding differs between platforms).
    def run(hold):
        data = scenarios.load("transport")
        # the holds compared on the rule itself: the preset's dwell (0.5 s) would cap the
        # zero-order rule at one message per robot per 0.5 s (44 in 6 s, at 0.13 m)
        data["trigger"]["dynamic"]["dwell"] = 0.0
        sc = parse(data, seconds=6.0, seed=0, hold=hold)
        return run_robots(sc, tmp_path / hold, video=False, figures=False, progress=False).team

    zoh, model = run("zoh"), run("model")
    assert model.transmissions_total <= 0.5 * zoh.transmissions_total, (model, zoh)
    assert model.rms_consensus_error <= 1.05 * zoh.rms_consensus_error, (model, zoh)


@pytest.mark.slow
def test_the_default_run_delivers_the_payload(tmp_path):
    s = _team_error(tmp_path, "full")  # 20 s, seed 0, compensated, dynamic trigger
    assert s.stopped is None
    assert s.payload.delivered is True
    assert s.payload.final_distance_to_goal_m < 0.3
    assert s.payload.max_tilt_deg < 10.0


def test_fast_control_paths_agree_with_the_plain_ones_on_the_robots():
    """One second of the MuJoCo closed loop with the fast observer, law and trigger step and
    with their plain references: the same broadcasts, and trajectories that differ by
    round-off grown through the contact dynamics (measured <= 2e-13 relative after 1 s)."""
    sc = load_robot_scenario("transport", robots=4, seconds=1.0)

    def run(plain):
        plant, loop = build(sc)
        if plain:
            loop = plain_loop(loop)
        recs = [loop.step() for _ in range(50)]
        return {k: np.array([getattr(r, k) for r in recs])
                for k in ("xhat", "dhat", "u", "y", "fire")}

    fast, plain = run(False), run(True)
    np.testing.assert_array_equal(fast["fire"], plain["fire"])
    for key in ("xhat", "dhat", "u", "y"):
        np.testing.assert_allclose(fast[key], plain[key], rtol=0,
                                   atol=1e-9 * np.abs(plain[key]).max(), err_msg=key)


@pytest.mark.slow
def test_station_dynamic_trigger_beats_a_clock_of_similar_budget(tmp_path):
    # Holding still under the gust (preset `station` with the model hold), 8 s, seeds 0-2:
    # the dynamic rule sent 0 / 24 / 0 messages at 0.006 / 0.014 / 0.010 m RMS; the 1 s clock
    # (same hold) sent 28 each at 0.018 / 0.059 / 0.087 m (too slow for the loop: the
    # formation starts to break). Fewer messages in all and a smaller error on every seed.
    # With the preset's closed hold the rule sends nothing at 0.0023 / 0.0118 / 0.0028 m.
    def run(seed, trigger, period=None, hold="model"):
        data = scenarios.load("station")
        if period is not None:
            data["trigger"].setdefault("periodic", {})["period"] = period
        sc = parse(data, seconds=8.0, seed=seed, hold=hold)
        s = run_robots(sc, tmp_path / f"{trigger}{period}-{seed}", trigger=trigger,
                          video=False, figures=False, progress=False)
        return s.team.transmissions_total, s.team.rms_consensus_error

    dyn = [run(seed, "dynamic") for seed in (0, 1, 2)]
    clock = [run(seed, "periodic", 1.0) for seed in (0, 1, 2)]
    assert all(n == 4 * 7 for n, _ in clock)  # t = 1 .. 7 s (t = 0 not counted)
    assert sum(n for n, _ in dyn) < 0.5 * sum(n for n, _ in clock), (dyn, clock)
    for (_, e_dyn), (_, e_clock) in zip(dyn, clock, strict=True):
        assert e_dyn < 0.6 * e_clock, (dyn, clock)
    closed = [run(seed, "dynamic", hold="closed") for seed in (0, 1, 2)]
    for (n, e_closed), (_, e_dyn) in zip(closed, dyn, strict=True):
        assert n == 0 and e_closed < e_dyn, (closed, dyn)
