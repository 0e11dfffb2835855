"""The page (viewer.page) against a fake viser server: charts, status and warnings; and the
``detc view`` command."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from viewer_fakes import FakeServer, advance, free_port

from controllers.errors import BadValue
from viewer.page import Viewer
from viewer.session import ChartHistory, SimSession
from viewer.ticks import ValueAxis, nice_ticks, tick_labels


def test_charts_get_a_rolling_window(fake_viewer):
    srv = fake_viewer.server
    uplots = [c for c in srv.calls if c[1] == "add_uplot"]
    assert len(uplots) == 3
    charts = fake_viewer.charts
    n0 = len(charts.err.props["data"][0])
    assert n0 >= 1  # never empty: viser's client would not draw it
    advance(fake_viewer, 20)
    fake_viewer.render_once(now=50.0)
    t = charts.err.props["data"][0]
    assert len(t) > n0 and len(charts.err.props["data"]) == fake_viewer.session.n + 1
    assert len(charts.tx.props["data"][1]) == len(t) == len(charts.eta.props["data"][2])
    assert np.all(np.diff(t) > 0)
    # charts are refreshed at chart_hz, not every frame
    ups = charts.updates
    advance(fake_viewer, 3)
    fake_viewer.render_once(now=50.01)
    assert charts.updates == ups
    # the window stays bounded
    hist = ChartHistory(2, window=1.0, sample_dt=0.1)
    for k in range(50):
        hist.append(0.1 * k, np.zeros(2), np.zeros(2), np.zeros(2))
    d = hist.data()
    assert d["t"][-1] - d["t"][0] <= 1.0 + 1e-9 and len(d["t"]) <= hist.capacity


def _check_ticks(lo: float, hi: float) -> tuple[np.ndarray, tuple[str, ...]]:
    """The ticks of [lo, hi] and their labels, checked: round steps that cover the range,
    labels that tell every tick apart, read back as the tick (to half a step) and carry no
    more digits than that takes."""
    ticks = nice_ticks(lo, hi)
    labels = tick_labels(ticks)
    step = ticks[1] - ticks[0]
    assert 3 <= len(ticks) <= 8, ticks
    assert np.allclose(np.diff(ticks), step, rtol=1e-6, atol=0)
    # covered up to the rounding of k * step itself (a few ulps of the value: 512.8 is drawn
    # as 10256000 * 5e-5 = 512.8000000000001)
    tol = 1e-9 * abs(step) + 4 * np.spacing(max(abs(lo), abs(hi)))
    assert ticks[0] <= lo + tol and ticks[-1] >= hi - tol
    assert len(set(labels)) == len(labels), labels
    assert np.all(np.abs(np.array([float(x) for x in labels]) - ticks) <= step / 2), labels
    # no more digits than telling them apart takes (plus sign, point and exponent)
    digits = math.floor(math.log10(np.max(np.abs(ticks)))) - math.floor(math.log10(step))
    assert max(map(len, labels)) <= max(digits, 0) + 1 + 7, labels
    return ticks, labels


@pytest.mark.parametrize(("lo", "hi", "expected"), [
    # the loop run's eta: uPlot's own labels read "0.001" at every tick
    (0.0008, 0.0012, ("0.0008", "0.0009", "0.0010", "0.0011", "0.0012")),
    (-0.0003, 0.0012, ("-0.0005", "0.0000", "0.0005", "0.0010", "0.0015")),  # a dwell
    (-5.0, -1.0, ("-5", "-4", "-3", "-2", "-1")),
    (0.0, 0.05, ("0.00", "0.01", "0.02", "0.03", "0.04", "0.05")),
    (12000.0, 13000.0, ("12000", "12200", "12400", "12600", "12800", "13000")),
    (1000.0001, 1000.0005, ("1000.0001", "1000.0002", "1000.0003", "1000.0004",
                            "1000.0005")),
    (2e-7, 9e-7, ("2.0e-7", "4.0e-7", "6.0e-7", "8.0e-7", "1.0e-6")),
    (-1e-9, 3e-9, ("-1e-9", "0", "1e-9", "2e-9", "3e-9")),
    (1e9, 5e9, ("1e9", "2e9", "3e9", "4e9", "5e9")),
    (0.001, 0.001, ("0.00090", "0.00095", "0.00100", "0.00105", "0.00110")),  # one value
    (0.0, 0.0, ("0.0", "0.2", "0.4", "0.6", "0.8", "1.0")),
])
def test_tick_labels_follow_the_range(lo, hi, expected):
    _, labels = _check_ticks(lo, hi)
    assert labels == expected


@settings(max_examples=300, deadline=None)
@given(centre=st.floats(-1e9, 1e9), exponent=st.floats(-12.0, 9.0),
       share=st.floats(1e-4, 1.0))
def test_tick_labels_tell_the_ticks_apart_for_any_range(centre, exponent, share):
    half = 10.0**exponent
    if half < 1e-6 * abs(centre):  # below double precision's resolution at that centre
        half = 1e-6 * abs(centre)
    _check_ticks(centre - half, centre - half + 2 * half * share)


def test_value_axis_keeps_its_ticks_while_the_data_fit():
    axis = ValueAxis()
    assert axis.fit([0.0008, 0.0012]) and axis.labels[0] == "0.0008"
    assert axis.scale()["range"] == pytest.approx((0.0008, 0.0012))
    opts = axis.axis()
    assert opts["splits"] == tuple(axis.ticks) and opts["values"] == axis.labels
    assert not axis.fit([0.00082, 0.00118, np.nan])  # inside and filling it: kept
    assert not axis.fit(np.full(4, np.nan))  # nothing finite: kept
    assert axis.fit([0.0008, 0.0014])  # leaves the axis
    assert axis.ticks[-1] >= 0.0014
    assert axis.fit([0.0010, 0.00101])  # shrinks well inside it
    assert axis.ticks[-1] - axis.ticks[0] < 0.0001


def test_the_eta_and_error_charts_label_a_narrow_range(fake_viewer):
    """A chart of eta between 0.0008 and 0.0012 gets ticks that read apart and a scale locked
    to them; new ticks only when its data leave them, and then as a new chart in the old
    one's place, never as new options of a chart already made."""
    srv, charts, n = fake_viewer.server, fake_viewer.charts, fake_viewer.session.n
    t = np.linspace(0.0, 5.0, 11)
    wave = 0.001 + 0.0002 * np.sin(t)[:, None] * np.ones(n)
    data = {"t": t, "err": 0.5 * wave, "counts": np.zeros((11, n)), "eta": wave,
            "version": "a"}
    first_eta, tx = charts.eta, charts.tx
    assert charts.update(data)
    assert first_eta.removed and not charts.eta.removed
    assert charts.eta.props["order"] == first_eta.props["order"]  # in its place
    assert np.array_equal(charts.eta.props["data"][1], wave[:, 0])
    for chart in (charts.eta, charts.err):
        labels = chart.props["axes"][1]["values"]
        lo, hi = chart.props["scales"]["y"]["range"]
        assert len(set(labels)) == len(labels) >= 3
        splits = chart.props["axes"][1]["splits"]
        assert len(splits) == len(labels) and (splits[0], splits[-1]) == (lo, hi)
    assert charts.eta.props["axes"][1]["values"][0] == "0.0008"
    assert charts.eta.props["scales"]["y"]["range"][0] <= wave.min()
    assert charts.eta.props["scales"]["y"]["range"][1] >= wave.max()
    kept = charts.eta
    charts.update({**data, "eta": wave * 0.99 + 0.00001, "version": "b"})  # still fits
    assert charts.eta is kept and np.array_equal(kept.props["data"][1],
                                                 wave[:, 0] * 0.99 + 0.00001)
    charts.update({**data, "eta": wave - 0.002, "version": "c"})  # leaves it
    assert kept.removed and charts.eta.props["scales"]["y"]["range"][0] <= -0.0012
    assert charts.tx is tx and "axes" not in tx.props  # the transmissions: uPlot's own axis
    made = srv.nodes["add_uplot"]
    assert len(made) == 3 + 3  # eta twice and err once made anew
    assert all(prop in ("data", "visible") for node in made for _, prop, _ in node.updates)


def test_a_viewer_refuses_a_frame_rate_above_30(live_session):
    with pytest.raises(BadValue):
        Viewer(live_session, server=FakeServer(), fps=60.0)


def test_behind_warning_in_the_page(fake_viewer):
    fake_viewer.runner.behind, fake_viewer.runner.rtf, fake_viewer.runner.paused = True, 0.6, False
    fake_viewer.controls.refresh(fake_viewer.runner.frame)
    text = fake_viewer.controls.warning.props["content"]
    assert "cannot keep up" in text and "0.60x" in text


def test_view_command_takes_hold_loss_and_delay(transport_data):
    from detc.cli import build_parser
    from detc.robot_commands import network_overrides

    args = build_parser().parse_args(["view", "--hold", "model", "--loss", "0.2",
                                      "--delay", "0.05"])
    assert args.hold == "model"
    net = network_overrides(args)
    assert net == {"loss": 0.2, "delay": 0.05}
    s = SimSession(transport_data, robots=3, hold=args.hold, network=net)
    assert s.hold == "model" and s.sc.channel.loss == 0.2 and s.sc.channel.delay == 0.05
    v = Viewer(s, server=FakeServer(), paused=True)
    assert v.controls.hold.props["value"] == "model"
    assert v.controls.loss.props["value"] == 0.2 and v.controls.delay.props["value"] == 0.05
    v.stop()


def test_view_command_is_registered():
    from detc.cli import build_parser

    args = build_parser().parse_args(["view"])
    assert args.host == "127.0.0.1" and args.port == 8080 and args.replay is None
    args = build_parser().parse_args(["view", "transport", "--replay", "out/log.npz",
                                      "--robots", "8", "--seed", "3", "--trigger", "static"])
    assert args.replay == "out/log.npz" and args.robots == 8 and args.trigger == "static"


@pytest.mark.slow
def test_view_command_serves_and_stops_on_ctrl_c(tmp_path):
    port = free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "detc.cli", "view", "--robots", "3",
                          "--port", str(port)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    try:
        reader = threading.Thread(target=lambda: lines.extend(iter(p.stdout.readline, "")),
                                  daemon=True)
        reader.start()
        deadline = time.monotonic() + 40
        while not any(f"http://127.0.0.1:{port}" in ln and "detc view" in ln for ln in lines):
            assert p.poll() is None, "".join(lines)
            assert time.monotonic() < deadline, "no URL printed: " + "".join(lines)
            time.sleep(0.1)
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=20) == 0, "".join(lines)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
