"""The viewer in a real browser: headless Debian chromium driven by playwright.

Needs /usr/bin/chromium (``apt-get install chromium``) and the playwright Python package;
never downloads a browser (no ``playwright install``). Skipped, saying why, when either is
missing. Everything has a timeout; the whole test takes well under a minute. Set
``DETC_SCREENSHOTS=folder`` to keep the two screenshots.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import socket
import time

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
TIME_RE = re.compile(r"t = ([0-9]+\.[0-9]+) s")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _sim_time(page) -> float:
    m = TIME_RE.search(page.inner_text("body", timeout=5000))
    assert m, "no 't = ... s' in the page"
    return float(m.group(1))


@pytest.fixture
def chromium():
    if CHROMIUM is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright Python package is not installed (pip install playwright)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, timeout=30000)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def viewer():
    import scenarios
    from viewer.page import Viewer
    from viewer.session import SimSession

    session = SimSession(scenarios.load("transport"), robots=3)
    v = Viewer(session, host="127.0.0.1", port=_free_port())
    v.start()
    try:
        yield v
    finally:
        v.stop()
    assert not v.runner.alive


@pytest.mark.slow
def test_page_shows_a_moving_scene_and_pauses(chromium, viewer):
    t_start = time.monotonic()
    page = chromium.new_page(viewport={"width": 1280, "height": 800})
    page.set_default_timeout(20000)
    page.goto(viewer.url, timeout=30000)
    page.wait_for_selector("canvas", timeout=30000)
    page.get_by_text("t = ", exact=False).first.wait_for(timeout=20000)
    time.sleep(3.0)  # first frames, shaders

    png1 = page.screenshot(timeout=20000)
    time.sleep(1.0)
    png2 = page.screenshot(timeout=20000)
    keep = os.environ.get("DETC_SCREENSHOTS")  # a folder to keep the screenshots in
    if keep:
        os.makedirs(keep, exist_ok=True)
        for k, png in enumerate((png1, png2)):
            with open(os.path.join(keep, f"viewer_{k}.png"), "wb") as fh:
                fh.write(png)
    shot1, shot2 = _pixels(png1), _pixels(png2)
    assert shot1.std() > 10, "the first screenshot is blank"
    assert shot2.std() > 10, "the second screenshot is blank"
    assert np.abs(shot1 - shot2).mean() > 0.05, "nothing moved in a second"
    # the 3D view itself changed, not only the text of the panel: compare the middle
    h, w = shot1.shape[:2]
    mid = (slice(h // 5, 4 * h // 5), slice(w // 3, 2 * w // 3))
    assert np.abs(shot1[mid] - shot2[mid]).max() > 30

    t_running = _sim_time(page)
    assert t_running > 0
    page.get_by_role("button", name="Pause").click(timeout=10000)
    page.get_by_role("button", name="Resume").wait_for(timeout=10000)
    time.sleep(0.8)  # the status text refreshes at 4 Hz
    t1 = _sim_time(page)
    sim1 = viewer.session.t
    time.sleep(1.2)
    t2 = _sim_time(page)
    assert viewer.runner.paused
    assert t1 == t2 and viewer.session.t == sim1, "time went on after Pause"
    assert t1 >= t_running

    page.get_by_role("button", name="Resume").click(timeout=10000)
    time.sleep(1.5)
    assert viewer.session.t > sim1 and not viewer.runner.paused
    page.close()
    assert time.monotonic() - t_start < 60


#: The charts as the page's uPlot instances hold them (viser's E2E testpoints): title, the
#: time axis' range [s] and the value axis' labels.
CHARTS_JS = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(e => ({
  title: e.chart.root.querySelector('.u-title')?.textContent || '',
  x: [e.chart.scales.x.min, e.chart.scales.x.max],
  labels: (e.chart.axes[1]._values || []).map(String)}))"""


@pytest.mark.slow
def test_the_charts_follow_the_run_across_new_value_axes(chromium, viewer):
    """The error and eta charts get new value axes as the run goes (the first seconds at
    least once); each time axis still ends at the run's time, and the labels read apart."""
    page = chromium.new_page(viewport={"width": 1280, "height": 800})
    page.set_default_timeout(20000)
    page.goto(viewer.url, timeout=30000)
    page.wait_for_selector("canvas", timeout=30000)
    deadline = time.monotonic() + 40
    while viewer.session.t < 8.0:  # errors rise, eta falls: new value axes
        assert time.monotonic() < deadline, "the simulation does not run"
        time.sleep(0.2)
    time.sleep(1.0)  # two chart refreshes
    t = viewer.session.t
    charts = page.evaluate(CHARTS_JS)
    page.close()
    assert len(charts) == 3, charts
    for chart in charts:
        assert t - 1.5 < chart["x"][1] <= t + 1e-6, (t, chart)
        labels = chart["labels"]
        assert len(labels) >= 2 and len(set(labels)) == len(labels), chart
