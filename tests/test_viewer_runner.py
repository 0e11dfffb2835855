"""The simulation thread (viewer.runner): pacing against a fake clock (no sleeping, nothing
measured on the wall clock), pause, and browsers coming and going on a real viser server."""

from __future__ import annotations

import math

import pytest
from viewer_fakes import ClockSession, FakeClock, FakeServer, free_port, passes, wait_until

from controllers.errors import BadValue
from viewer.page import Viewer
from viewer.runner import SimRunner
from viewer.session import SimSession


def test_pause_stops_time(live_session):
    v = Viewer(live_session, server=FakeServer(), speed=math.inf)
    try:
        v.start()
        wait_until(lambda: live_session.t >= 0.2, "the simulation did not run")
        pause = v.controls.pause
        pause.user_sets()
        passes(v.runner)
        assert v.runner.paused and pause.props["label"] == "Resume"
        t1, steps1 = live_session.t, v.runner.steps
        passes(v.runner, 5)
        assert live_session.t == t1 and v.runner.steps == steps1
        pause.user_sets()
        wait_until(lambda: live_session.t > t1, "no step after Resume")
        assert pause.props["label"] == "Pause"
    finally:
        v.stop()
    assert not v.runner.alive and v.server.stopped


def _pace(clock: FakeClock, runner: SimRunner, until: float, max_ticks: int = 100_000) -> int:
    """Tick the runner until the clock reaches ``until`` [s]; returns the ticks it took."""
    for k in range(max_ticks):
        if clock.now >= until:
            return k
        runner.tick()
    raise AssertionError(f"the clock stuck at {clock.now} s: the runner does not wait")


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_pacing_follows_the_clock(speed):
    clock = FakeClock()
    s = ClockSession(clock)
    r = SimRunner(s, speed=speed, clock=clock, wait=clock.wait)
    _pace(clock, r, 1.0)
    # sim time is the clock times the speed, to within one control step
    assert abs(s.t - speed * clock.now) <= s.ctrl_dt + 1e-9, (s.t, clock.now)
    assert r.steps == round(s.t / s.ctrl_dt)
    assert not r.behind and r.rtf == pytest.approx(speed, rel=0.05)


def test_pacing_waits_between_steps_instead_of_spinning():
    clock = FakeClock()
    s = ClockSession(clock, ctrl_dt=0.01)
    r = SimRunner(s, speed=1.0, clock=clock, wait=clock.wait)
    ticks = _pace(clock, r, 1.0)
    # one step and about one wait per control period, not a busy loop
    assert r.steps <= 101 and ticks <= 3 * r.steps + 3


def test_pacing_at_max_speed_never_waits():
    clock = FakeClock()
    s = ClockSession(clock, ctrl_dt=0.01, cost=0.001)
    r = SimRunner(s, speed=math.inf, clock=clock, wait=clock.wait)
    for _ in range(500):
        r.tick()
    assert r.steps == 500 and clock.now == pytest.approx(0.5)  # only the steps' cost
    assert not r.behind


def test_a_slow_machine_is_reported_not_hidden():
    clock = FakeClock()
    s = ClockSession(clock, ctrl_dt=0.01, cost=0.02)  # steps take twice their sim time
    r = SimRunner(s, speed=1.0, clock=clock, wait=clock.wait)
    _pace(clock, r, 1.6)
    assert r.behind and r.rtf == pytest.approx(0.5, rel=0.01)
    assert s.t == pytest.approx(0.8)  # one step per 0.02 s: no catching up in bursts


def test_a_speed_must_be_positive():
    r = SimRunner(ClockSession(FakeClock()), speed=1.0)
    with pytest.raises(BadValue):
        r.set_speed(0.0)
    assert r.speed == 1.0


def test_pause_and_resume_move_the_anchor():
    clock = FakeClock()
    s = ClockSession(clock)
    r = SimRunner(s, speed=1.0, clock=clock, wait=clock.wait)
    _pace(clock, r, 0.5)
    r.set_paused(True)
    _pace(clock, r, 2.5)
    t_paused = s.t
    assert r.paused and abs(t_paused - 0.5) <= s.ctrl_dt + 1e-9 and r.rtf == 0.0
    r.set_paused(False)
    _pace(clock, r, 3.0)
    # resuming does not catch up the two paused seconds
    assert abs(s.t - (t_paused + 0.5)) <= 2 * s.ctrl_dt + 1e-9, s.t


def test_browsers_come_and_go_without_stalling_the_simulation(transport_data):
    from benchmarks.viewer import DrainClient

    s = SimSession(transport_data, robots=3)
    port = free_port()
    v = Viewer(s, host="127.0.0.1", port=port, speed=math.inf)
    try:
        v.start()
        clients = [DrainClient(f"ws://127.0.0.1:{port}") for _ in range(3)]
        for c in clients:
            c.start()
        wait_until(lambda: len(v.server.get_clients()) == 3, "three clients")
        f0 = v.scene.frames
        for c in clients[:2]:
            c.stop()
        t0, steps0 = s.t, v.runner.steps
        # the simulation, the scene and the remaining client all go on (counted, not timed)
        wait_until(lambda: v.runner.steps > steps0 + 10 and s.t > t0, "the simulation stalled")
        wait_until(lambda: v.scene.frames > f0 + 10, "the scene stalled")
        wait_until(lambda: clients[2].messages > 10, "the last client got nothing")
        clients[2].stop()
        wait_until(lambda: not v.server.get_clients(), "the clients did not leave")
        steps1 = v.runner.steps
        wait_until(lambda: v.runner.steps > steps1, "nobody watching: it stopped")
    finally:
        v.stop()
    assert not v.runner.alive
