"""The page (viewer.page) against a fake viser server: charts, status and warnings; and the
``detc view`` command."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
from viewer_fakes import FakeServer, advance, free_port

from viewer.page import Viewer
from viewer.session import ChartHistory, SimSession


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
    assert net == {"loss": 0.2, "latency": 0.05}
    s = SimSession(transport_data, robots=3, hold=args.hold, network=net)
    assert s.hold == "model" and s.sc.channel.loss == 0.2 and s.sc.channel.latency == 0.05
    v = Viewer(s, server=FakeServer(), paused=True)
    assert v.controls.hold.props["value"] == "model"
    assert v.controls.loss.props["value"] == 0.2 and v.controls.latency.props["value"] == 0.05
    v.stop()


def test_view_command_is_registered():
    from detc.cli import build_parser

    args = build_parser().parse_args(["view"])
    assert args.host == "127.0.0.1" and args.port == 8080 and args.replay is None
    args = build_parser().parse_args(["view", "transport", "--replay", "out/log.npz",
                                      "--robots", "8", "--seed", "3", "--trigger", "static"])
    assert args.replay == "out/log.npz" and args.robots == 8 and args.trigger == "static"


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
