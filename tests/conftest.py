"""Fixtures shared by the test files, and the suite's skip policy.

The paper's example (``paper``). Viewer (tests/test_viewer_*.py): the transport scenario's
table, a live session of 3 robots, a :class:`viewer.page.Viewer` of it on a fake viser server
(tests/viewer_fakes.py), and a recorded 1 s run to replay. Each fixture imports what it needs
when it runs, so a test of controllers/ loads neither MuJoCo nor viser.

Skips: with ``CI`` set (``.ci/run``), a test that skips fails the run, unless it carries
``@pytest.mark.may_skip(reason)``: CI installs everything the suite needs, so a skip there
is a broken install (numba, playwright, chromium, the design extra), not a choice.
"""

from __future__ import annotations

import os
import signal
from typing import TYPE_CHECKING

import pytest

import scenarios
from scenarios.linear import LinearScenario, load_linear_scenario

if TYPE_CHECKING:
    from viewer.session import SimSession

_SKIPPED: list[str] = []

# A suite started in the background (a shell's `cmd &` ignores SIGINT in what it starts, and a
# job keeps an ignored SIGINT ignored: controllers/interrupt.py) still tests Ctrl-C: the
# tests' process, and so the processes it starts, get Python's default handler back.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        _SKIPPED.append(report.nodeid)


def pytest_collection_modifyitems(config, items):
    config._may_skip = {item.nodeid for item in items if item.get_closest_marker("may_skip")}


def pytest_sessionfinish(session, exitstatus):
    if not os.environ.get("CI"):
        return
    allowed = getattr(session.config, "_may_skip", set())
    undeclared = [n for n in _SKIPPED if n not in allowed]
    if undeclared:
        print(f"\nCI: {len(undeclared)} test(s) skipped without @pytest.mark.may_skip: "
              + ", ".join(undeclared))
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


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
    from viewer.session import SimSession

    return SimSession(transport_data, robots=3)


@pytest.fixture
def fake_viewer(live_session):
    """A paused :class:`Viewer` of ``live_session`` on a :class:`FakeServer`; stopped after."""
    from viewer_fakes import FakeServer

    from viewer.page import Viewer

    v = Viewer(live_session, server=FakeServer(), paused=True)
    yield v
    v.stop()


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory):
    """The folder of a 1 s robot run of 3 robots (log.npz, summary.json; no video). A run
    that stops early is an error here (a replay of a stopped run is tested on its own)."""
    from robots.run import run_robots
    from scenarios.robots import load_robot_scenario

    out = tmp_path_factory.mktemp("run")
    sc = load_robot_scenario(robots=3, seconds=1.0)
    run_robots(sc, out, video=False, progress=False)
    return out
