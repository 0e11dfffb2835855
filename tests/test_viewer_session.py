"""The live session (viewer.session.SimSession): what the page's controls do to the
simulation, a stopped or failing run, and the interface both sources give the viewer."""

from __future__ import annotations

import numpy as np
import pytest
from viewer_fakes import ClockSession, FakeClock, FakeServer, advance, run_pending

from controllers.errors import ConfigError
from models.display import FLASH_SECONDS
from viewer.page import Viewer
from viewer.session import ReplaySession, SimSession
from viewer.source import LiveSource, ReplaySource, Source


@pytest.mark.slow  # 300 control periods of 0.02 s: a 6 s rollout
def test_session_flash_lasts_flash_seconds(live_session):
    last_fire = np.full(live_session.n, -np.inf)  # start time of the step of the last broadcast
    fired = 0
    for _ in range(300):
        live_session.step()
        f = live_session.frame()
        last_fire[f.fire] = f.t - live_session.ctrl_dt
        fired += int(f.fire.sum())
        assert np.array_equal(f.flash, last_fire + FLASH_SECONDS > f.t + 1e-9), f.t
    assert fired > 0, "no robot broadcast in 6 s"


def test_amplitude_and_frequency_sliders_change_the_push(transport_data):
    d = {**transport_data, "push": {**transport_data["push"], "amplitude": 0.0}}
    s = SimSession(d, robots=3)
    v = Viewer(s, server=FakeServer(), paused=True)
    dist = s.plant.disturbances
    s.step()
    assert np.allclose(s.data.xfrc_applied[dist.chassis_body, :3], 0)
    v.controls.amplitude.user_sets(60.0)
    v.controls.frequency.user_sets(3.0)
    run_pending(v)
    assert np.allclose(dist.amplitude, 60.0) and np.allclose(dist.frequency, 3.0)
    for _ in range(10):
        s.step()
    f = s.data.xfrc_applied[dist.chassis_body, :3]
    assert np.max(np.abs(f)) > 1.0
    assert np.allclose(f, dist.force_at(s.plant.time - s.ctrl_dt))  # held from the step start
    # back to 0: the force is really gone (MuJoCo keeps xfrc_applied otherwise)
    v.controls.amplitude.user_sets(0.0)
    run_pending(v)
    s.step()
    assert np.allclose(s.data.xfrc_applied[dist.chassis_body, :3], 0)
    # settings survive a reset
    v.controls.amplitude.user_sets(40.0)
    v.controls.reset.user_sets()
    run_pending(v)
    assert s.t == 0 and np.allclose(s.plant.disturbances.amplitude, 40.0)
    assert np.allclose(s.plant.disturbances.frequency, 3.0)


def test_set_push_keeps_the_force_continuous(live_session):
    dist = live_session.plant.disturbances
    t = 3.7
    before = dist.force_at(t)
    dist.set_push(frequency=2.5, t=t)
    assert np.allclose(dist.force_at(t), before)
    assert not np.allclose(dist.force_at(t + 0.3), before)
    with pytest.raises(ValueError, match="amplitude"):
        dist.set_push(amplitude=-1.0)


def test_compensation_checkbox(fake_viewer):
    s = fake_viewer.session
    assert s.loop.law.compensate
    fake_viewer.controls.compensate.user_sets(False)
    run_pending(fake_viewer)
    assert s.loop.law.compensate is False and s.compensate is False


def test_trigger_dropdown_rebuilds_the_loop(fake_viewer):
    s = fake_viewer.session
    advance(fake_viewer, 5)
    gen = s.generation
    fake_viewer.controls.trigger.user_sets("static")
    run_pending(fake_viewer)
    assert s.trigger_name == "static" and s.loop.trigger.name == "static"
    assert s.t == 0 and s.generation == gen + 1
    s.step()
    assert np.all(np.isnan(s.chart_data()["eta"]))  # no eta for the static rule
    fake_viewer.charts.update(s.chart_data())
    assert fake_viewer.charts.eta.props["visible"] is False
    # the scene re-reads the plant but keeps its nodes (same geometry)
    nodes_before = {k: len(vs) for k, vs in fake_viewer.server.nodes.items()}
    fake_viewer.runner.publish()
    fake_viewer.render_once(now=99.0)
    assert {k: len(vs) for k, vs in fake_viewer.server.nodes.items()} == nodes_before


def test_a_bad_trigger_is_refused_by_the_reader_and_changes_nothing(fake_viewer):
    """The scenario reader, the one place that validates a trigger, refuses an unknown one
    chosen in the page: the error names the valid rules, the run goes on unchanged."""
    from controllers.triggers import RULE_NAMES

    s = fake_viewer.session
    advance(fake_viewer, 5)
    before = (s.t, s.generation, s.loop, s.trigger_name)
    with pytest.raises(ConfigError) as refusal:
        s.reset(trigger="nonsense")
    assert all(name in str(refusal.value) for name in RULE_NAMES)
    assert (s.t, s.generation, s.loop, s.trigger_name) == before
    fake_viewer.controls.trigger.user_sets("nonsense")  # a browser can send anything
    run_pending(fake_viewer)
    assert "nonsense" in fake_viewer.runner.error
    assert (s.t, s.generation, s.loop, s.trigger_name) == before


def test_reset_with_seed(fake_viewer):
    s = fake_viewer.session
    advance(fake_viewer, 5)
    fake_viewer.controls.seed.user_sets(7)
    fake_viewer.controls.reset.user_sets()
    run_pending(fake_viewer)
    assert s.t == 0 and s.seed == 7 and s.sc.seed == 7
    assert int(np.sum(s.counts)) == 0


def test_hold_dropdown_restarts_the_run_with_that_hold(fake_viewer):
    from controllers.network.holds import ClosedLoopHold, ZeroOrderHold

    s = fake_viewer.session
    # the transport preset's default is the closed hold; switch to the zero-order one
    assert s.hold == "closed" and isinstance(s.loop.network.hold, ClosedLoopHold)
    advance(fake_viewer, 5)
    gen = s.generation
    fake_viewer.controls.hold.user_sets("zoh")
    run_pending(fake_viewer)
    assert s.hold == "zoh" and s.sc.hold == "zoh" and s.t == 0 and s.generation == gen + 1
    assert isinstance(s.loop.network.hold, ZeroOrderHold)
    fake_viewer.controls.seed.user_sets(3)  # a reset keeps the hold, a trigger change too
    fake_viewer.controls.reset.user_sets()
    fake_viewer.controls.trigger.user_sets("static")
    run_pending(fake_viewer)
    assert s.hold == "zoh" and s.seed == 3 and s.loop.trigger.name == "static"
    fake_viewer.controls.hold.user_sets("sample-and-pray")
    run_pending(fake_viewer)
    assert "sample-and-pray" in fake_viewer.runner.error and s.hold == "zoh"


def test_loss_and_latency_apply_on_reset_seeded(fake_viewer):
    s, c = fake_viewer.session, fake_viewer.controls
    assert s.loss == 0 and s.delay == 0
    c.loss.user_sets(0.4)
    c.delay.user_sets(0.06)
    run_pending(fake_viewer)
    assert s.sc.channel.loss == 0 and s.sc.channel.delay == 0  # not before Reset
    received = []
    for _ in range(2):
        c.reset.user_sets()
        run_pending(fake_viewer)
        assert s.t == 0 and s.sc.channel.loss == 0.4 and s.sc.channel.delay == 0.06
        for _ in range(40):
            s.step()
        received.append(s.loop.network.received)
    sent = s.counts
    assert np.array_equal(received[0], received[1])  # the same seed: the same losses
    # with loss, fewer copies are delivered than the broadcasts sent to the neighbours
    hearers = np.count_nonzero(s.loop.network.graph.adjacency, axis=0)  # [receiver, sender]
    assert 0 < received[1].sum() < np.sum(sent * hearers)
    fake_viewer.runner.publish()
    fake_viewer.render_once(now=50.0)
    assert "loss 0.4" in c.status.props["content"] and "hold closed" in c.status.props["content"]
    c.loss.user_sets(1.5)  # a browser can send anything: refused, nothing changes
    c.reset.user_sets()
    run_pending(fake_viewer)
    assert "loss" in fake_viewer.runner.error and s.loss == 0.4 and s.t > 0


def test_a_stopped_run_is_shown_and_can_be_reset(fake_viewer, monkeypatch):
    s = fake_viewer.session
    monkeypatch.setattr(s.plant, "status", lambda: "robot 1 tipped over")
    assert s.step() is False and "tipped over" in s.stopped
    assert not s.step() and not s.can_step()
    fake_viewer.runner.publish()
    fake_viewer.render_once(now=10.0)
    assert "tipped over" in fake_viewer.controls.warning.props["content"]
    assert "Reset" in fake_viewer.controls.warning.props["content"]
    fake_viewer.controls.reset.user_sets()
    run_pending(fake_viewer)
    assert s.stopped is None and s.step()


def test_an_exception_in_the_step_stops_the_run_not_the_viewer(fake_viewer, monkeypatch, capsys):
    s = fake_viewer.session

    def boom():
        raise ValueError("u is not finite for robots [2]")

    monkeypatch.setattr(s.loop, "step", boom)
    assert s.step() is False
    assert "u is not finite" in s.stopped
    assert "ValueError" in capsys.readouterr().err


def test_both_sessions_give_the_viewer_exactly_its_interface(live_session, recorded_run):
    replay = ReplaySession(recorded_run / "log.npz")
    assert isinstance(live_session, LiveSource) and live_session.mode == "live"
    assert isinstance(replay, ReplaySource) and replay.mode == "replay"
    assert not isinstance(replay, LiveSource) and not isinstance(live_session, ReplaySource)
    assert not isinstance(ClockSession(FakeClock()), Source)  # a partial source is not one
