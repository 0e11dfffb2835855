"""Fixtures shared by the test files.

The paper's example (``paper``). Viewer (tests/test_viewer_*.py): the transport scenario's
table, a live session of 3 robots,
a :class:`viewer.page.Viewer` of it on a fake viser server (tests/viewer_fakes.py), and a
recorded 1 s run to replay.
"""

from __future__ import annotations

import contextlib

import pytest
from viewer_fakes import FakeServer

import scenarios
from scenarios.linear import LinearScenario, load_linear_scenario
from viewer.page import Viewer
from viewer.session import SimSession


@pytest.fixture(scope="module")
def paper() -> LinearScenario:
    """The paper's Section 4 example, as its preset gives it (read once per test file)."""
    return load_linear_scenario("paper")


@pytest.fixture(scope="module")
def transport_data() -> dict:
    """The transport scenario's table (``scenarios.load("transport")``)."""
    return scenarios.load("transport")


@pytest.fixture
def live_session(transport_data) -> SimSession:
    """A live session of the transport scenario with 3 robots, at t = 0."""
    return SimSession(transport_data, robots=3)


@pytest.fixture
def fake_viewer(live_session):
    """A paused :class:`Viewer` of ``live_session`` on a :class:`FakeServer`; stopped after."""
    v = Viewer(live_session, server=FakeServer(), paused=True)
    yield v
    v.stop()


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory):
    """The folder of a 1 s transport run of 3 robots (log.npz, summary.json; no video)."""
    from robots.run import RunStopped, run_robots
    from scenarios.robots import load_robot_scenario

    out = tmp_path_factory.mktemp("run")
    sc = load_robot_scenario(robots=3, seconds=1.0)
    with contextlib.suppress(RunStopped):
        run_robots(sc, out, video=False, progress=False)
    return out
