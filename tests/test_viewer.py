"""The browser viewer without a browser: scene sync against a fake viser server, the GUI's
effect on the simulation, pacing, replay, and the ``detc view`` command."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

import scenarios
from robots.plant import FLASH_SECONDS
from viewer.geometry import FLASH_GEOMS, body_batches, terrain_grid, terrain_meshes
from viewer.page import Viewer
from viewer.runner import SimRunner
from viewer.scene import FLASH_RGB, MAX_ARROW, robot_colors
from viewer.session import ChartHistory, ReplaySession, SimSession
from viewer.source import Frame, LiveSource, ReplaySource, Source


# -- a fake viser server: the subset of the API the viewer calls, recording every call -------
class FakeNode:
    """A scene node or GUI handle: attribute writes are recorded with the atomic block."""

    def __init__(self, server, kind, name, **props):
        d = self.__dict__
        d["_server"], d["kind"], d["name"] = server, kind, name
        d["props"] = dict(props)
        d["updates"] = []  # (block id or None, prop, value)
        d["removed"] = False
        d["_callbacks"] = []

    def __getattr__(self, key):
        props = self.__dict__["props"]
        if key in props:
            return props[key]
        raise AttributeError(key)

    def __setattr__(self, key, value):
        if self.removed:
            raise RuntimeError(f"{self.name} was removed")
        self.props[key] = value
        self.updates.append((self._server.block, key, value))

    def remove(self):
        self.__dict__["removed"] = True

    # GUI handle behaviour
    def on_update(self, cb):
        self._callbacks.append(cb)
        return cb

    on_click = on_update

    def user_sets(self, value=None):
        """What a browser does: set the value (buttons: none) and run the callbacks."""
        if value is not None:
            self.props["value"] = value
        for cb in list(self._callbacks):
            cb(SimpleNamespace(client=object(), client_id=1, target=self))

    # containers
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def add_tab(self, label, icon=None):
        return FakeNode(self._server, "tab", label)

    def dock_left(self):
        pass

    def dock_right(self):
        pass

    def set_width(self, width):
        pass


class _Api:
    def __init__(self, server, kind):
        self._server, self._kind = server, kind

    def __getattr__(self, method):
        def call(*args, **kwargs):
            self._server.calls.append((self._kind, method, args, kwargs))
            if method.startswith("add_"):
                name = args[0] if args and isinstance(args[0], str) else method
                node = FakeNode(self._server, method[4:], name, **kwargs)
                if method == "add_uplot":
                    node.props["data"] = args[0]
                    node.props.setdefault("visible", True)
                if "initial_value" in kwargs:
                    node.props["value"] = kwargs["initial_value"]
                if method == "add_button":
                    node.props["label"] = args[0]
                self._server.nodes.setdefault(name, []).append(node)
                return node
            return None

        return call


class _Gui(_Api):
    @property
    def main_panel(self):
        return FakeNode(self._server, "panel", "main")


class FakeServer:
    def __init__(self, clients: int = 1):
        self.calls, self.nodes = [], {}
        self.block = None
        self.blocks = 0
        self.clients = {i: object() for i in range(clients)}
        self.scene = _Api(self, "scene")
        self.gui = _Gui(self, "gui")
        self.initial_camera = SimpleNamespace(position=None, look_at=None)
        self.stopped = False

    @contextlib.contextmanager
    def atomic(self):
        assert self.block is None, "nested atomic block"
        self.blocks += 1
        self.block = self.blocks
        try:
            yield
        finally:
            self.block = None

    def get_clients(self):
        return dict(self.clients)

    def stop(self):
        self.stopped = True

    def node(self, name):
        live = [n for n in self.nodes.get(name, []) if not n.removed]
        assert len(live) == 1, f"{name}: {len(live)} live nodes"
        return live[0]

    def gui_node(self, label):
        return self.node(label)


# -- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def data():
    return scenarios.load("transport")


@pytest.fixture
def session(data):
    return SimSession(data, robots=3)


@pytest.fixture
def viewer(session):
    v = Viewer(session, server=FakeServer(), paused=True)
    yield v
    v.stop()


def _advance(v: Viewer, steps: int) -> None:
    for _ in range(steps):
        v.session.step()
    v.runner.publish()


# -- geometry ----------------------------------------------------------------------------
def test_body_batches_cover_every_visible_robot_geom(session):
    m, n = session.model, session.n
    batches = body_batches(m, n)
    per_robot_bodies = {b for bt in batches for b, r in zip(bt.bodies, bt.robots, strict=True)
                        if r >= 0}
    visible = [g for g in range(m.ngeom) if m.geom_bodyid[g] in per_robot_bodies
               and m.geom_group[g] < 3]
    assert visible, "no robot geometry found"
    # every instance count is a multiple of N (one per robot, or two for the two wheels)
    for bt in batches:
        robots = [r for r in bt.robots if r >= 0]
        if robots:
            assert len(robots) % n == 0 and sorted(set(robots)) == list(range(n)), bt.key
    payload = [bt for bt in batches if bt.robots == [-1]]
    assert len(payload) == 1 and payload[0].opacity < 1.0
    # fewer nodes than geoms: the left and right tyres share one batch
    assert len(batches) < len(visible) / n
    assert any(len(bt.bodies) == 2 * n for bt in batches)


def test_flash_batches_are_the_geoms_set_flash_lights(session):
    from robots.plant import FLASH_RGBA

    plant = session.plant
    base = plant.model.geom_rgba.copy()
    plant.set_flash(np.ones(session.n, bool))
    lit = {g for g in range(plant.model.ngeom)
           if not np.allclose(plant.model.geom_rgba[g], base[g])}
    plant.set_flash(np.zeros(session.n, bool))
    names = {plant.model.geom(g).name.split("_", 1)[1] for g in lit}
    assert names == set(FLASH_GEOMS)
    assert np.allclose(np.array(FLASH_RGB) / 255, FLASH_RGBA[:3], atol=0.01)
    flash = [bt for bt in body_batches(plant.model, session.n) if bt.flash]
    assert {bt.key.split("_")[0] for bt in flash} == {"chassis", "deck"}


def test_terrain_mesh_follows_mujocos_triangles(session):
    terr = session.terrain
    v, f = terrain_grid(terr)
    tri = v[f]  # (F, 3, 3)
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.ones(3), size=len(f))
    pts = np.einsum("fk,fkd->fd", w, tri.astype(float))
    assert np.allclose(terr.height_at(pts[:, :2]), pts[:, 2], atol=1e-5)
    # faces point up (counter-clockwise seen from above)
    nz = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    assert np.all(nz > 0)
    parts = terrain_meshes(terr)
    assert np.array_equal(parts["surface"][1], f)
    side_v = parts["sides"][0]
    assert np.isclose(side_v[:, 2].min(), float(np.min(terr.heights)) - 0.15)


# -- scene sync --------------------------------------------------------------------------
def test_scene_has_terrain_patches_robots_and_markers(viewer):
    srv, s = viewer.server, viewer.session
    names = set(srv.nodes)
    for part in ("surface", "sides"):
        assert f"/world/terrain/{part}" in names
    patches = [nm for nm in names if nm.startswith("/world/terrain/patch")]
    assert len(patches) == len(s.sc.plant_config.scene.terrain.patches) == 2
    # the patches keep their material colours (mud brown, ice pale blue), not MuJoCo grey
    colors = {tuple(srv.node(p).props["color"]) for p in patches}
    assert (128, 128, 128) not in colors and len(colors) == 2
    batched = [nm for nm in names if nm.startswith("/world/robots/")]
    assert len(batched) == len(s.batches)
    for nm in ("/world/markers/slots", "/world/markers/robots", "/world/markers/leader",
               "/world/markers/arrows"):
        assert nm in names
    assert srv.initial_camera.position is not None


def test_the_scene_has_the_videos_look(viewer):
    """Soil colour, sun and camera come from the model the video renders, not from copies."""
    import math

    from robots.video import CAMERAS

    srv, m = viewer.server, viewer.session.model
    tex = m.mat_texid[m.material("ground").id].max()
    a, size = m.tex_adr[tex], m.tex_height[tex] * m.tex_width[tex] * 3
    mean = m.tex_data[a:a + size].reshape(-1, 3).mean(axis=0)
    assert np.abs(np.array(srv.node("/world/terrain/surface").props["color"]) - mean).max() <= 0.5
    sun_node = srv.node("/lights/sun").props
    d = -np.asarray(sun_node["position"]) / np.linalg.norm(sun_node["position"])
    assert np.allclose(d, m.light_dir[m.light("sun").id] / np.linalg.norm(
        m.light_dir[m.light("sun").id]))
    assert math.degrees(math.asin(-d[2])) < 15  # a low sun: the bumps shade
    labels = sorted(args[1] for kind, meth, args, _kw in srv.calls if meth == "add_label")
    patches = viewer.session.sc.plant_config.scene.terrain.patches
    assert labels == sorted(f"{ {'ice': 'slush/ice'}.get(p.kind, p.kind)}  mu = {p.friction:g}"
                            for p in patches)
    assert labels[0].startswith("mud  mu = ") and labels[1].startswith("slush/ice  mu = ")
    # the initial camera stands where the video's follow camera does: low, three-quarter
    cam, view = srv.initial_camera, CAMERAS["follow"]
    back = np.asarray(cam.look_at) - np.asarray(cam.position)
    dist = np.linalg.norm(back)
    assert math.isclose(math.degrees(math.asin(back[2] / dist)), view["elevation"], abs_tol=1e-6)
    assert math.isclose(math.degrees(math.atan2(back[1], back[0])), view["azimuth"],
                        abs_tol=1e-6)
    assert dist > view["base_distance"] and math.isclose(cam.fov, math.radians(45))


def test_one_atomic_block_per_frame_with_every_pose(viewer):
    srv, s = viewer.server, viewer.session
    blocks0 = srv.blocks
    sent = 0
    for k in range(5):
        _advance(viewer, 3)
        sent += viewer.render_once(now=100.0 + k)
    assert sent == 5 and srv.blocks - blocks0 == 5
    # all pose updates happened inside atomic blocks, the last one matches MuJoCo
    for bt in s.batches:
        node = srv.node(f"/world/robots/{bt.key}")
        ups = [(b, p) for b, p, _ in node.updates if p in ("batched_positions",
                                                           "batched_wxyzs")]
        assert ups and all(b is not None for b, _ in ups)
        assert node.props["batched_positions"].shape == (len(bt.bodies), 3)
        assert np.allclose(node.props["batched_positions"], s.data.xpos[bt.bodies], atol=1e-5)
        assert np.allclose(node.props["batched_wxyzs"], s.data.xquat[bt.bodies], atol=1e-5)
    # an unchanged frame is not sent again
    assert not viewer.render_once(now=200.0)
    assert srv.blocks - blocks0 == 5


def test_nothing_is_sent_while_no_browser_is_connected(session):
    srv = FakeServer(clients=0)
    v = Viewer(session, server=srv, paused=True)
    blocks0 = srv.blocks
    _advance(v, 2)
    assert not v.render_once(now=1.0) and srv.blocks == blocks0
    srv.clients[0] = object()
    assert v.render_once(now=2.0) and srv.blocks == blocks0 + 1


def _frame(v: Viewer, **over) -> Frame:
    f = v.runner.frame
    kw = {k: getattr(f, k) for k in f.__dataclass_fields__}
    kw.update(over)
    kw["seq"] = f.seq + 1000 + len(over)
    return Frame(**kw)


def test_flash_follows_fire(viewer):
    srv, n = viewer.server, viewer.session.n
    mask = np.zeros(n, bool)
    mask[1] = True
    viewer.runner._frame = _frame(viewer, flash=mask)
    viewer.render_once(now=10.0)
    dots = srv.node("/world/markers/robots")
    assert np.array_equal(dots.props["batched_colors"][1], FLASH_RGB)
    assert np.array_equal(dots.props["batched_colors"][0], robot_colors(n)[0])
    assert dots.props["batched_scales"][1] > dots.props["batched_scales"][0]
    for bt in viewer.session.batches:
        if bt.flash:
            cols = srv.node(f"/world/robots/{bt.key}").props["batched_colors"]
            lit = np.all(cols == np.array(FLASH_RGB, np.uint8), axis=1)
            assert np.array_equal(lit, np.asarray(bt.robots) == 1)
    viewer.runner._frame = _frame(viewer, flash=np.zeros(n, bool), t=5.0)
    viewer.render_once(now=11.0)
    assert np.array_equal(dots.props["batched_colors"], robot_colors(n))


def test_session_flash_lasts_flash_seconds(session):
    last_fire = np.full(session.n, -np.inf)  # start time of the step of the last broadcast
    fired = 0
    for _ in range(300):
        session.step()
        f = session.frame()
        last_fire[f.fire] = f.t - session.ctrl_dt
        fired += int(f.fire.sum())
        assert np.array_equal(f.flash, last_fire + FLASH_SECONDS > f.t + 1e-9), f.t
    assert fired > 0, "no robot broadcast in 6 s"


def test_arrows_follow_the_true_and_estimated_disturbances(viewer):
    srv, n = viewer.server, viewer.session.n
    d_true = np.tile([0.2, -0.1], (n, 1))
    dhat = np.tile([0.0, 0.3], (n, 1))
    dhat[0] = (5.0, 0.0)  # too long: clipped to MAX_ARROW
    viewer.runner._frame = _frame(viewer, d_true=d_true, dhat=dhat)
    viewer.render_once(now=10.0)
    pts = np.asarray(srv.node("/world/markers/arrows").props["points"])
    assert pts.shape == (2 * n, 2, 3)
    vec = pts[:, 1] - pts[:, 0]
    assert np.allclose(vec[:n, :2], d_true * viewer.scene.arrow_scale, atol=1e-5)
    assert np.allclose(vec[n + 1:, :2], dhat[1:] * viewer.scene.arrow_scale, atol=1e-5)
    assert np.isclose(np.linalg.norm(vec[n]), MAX_ARROW, atol=1e-4)
    assert np.allclose(vec[:, 2], 0)
    assert np.allclose(pts[:n, 0, :2], viewer.runner.frame.positions, atol=1e-5)
    # the arrow scale slider changes the length
    viewer.controls.arrow_scale.user_sets(3.0)
    viewer.runner._frame = _frame(viewer, d_true=d_true, dhat=dhat, t=9.0)
    viewer.render_once(now=11.0)
    vec = np.diff(np.asarray(srv.node("/world/markers/arrows").props["points"]), axis=1)[:, 0]
    assert np.allclose(vec[:n, :2], d_true * 3.0, atol=1e-5)


def test_markers_follow_leader_and_slots(viewer):
    srv, s = viewer.server, viewer.session
    x0 = np.array([-1.0, 0.5])
    viewer.runner._frame = _frame(viewer, x0=x0)
    viewer.render_once(now=10.0)
    slots = srv.node("/world/markers/slots").props["batched_positions"]
    assert np.allclose(slots[:, :2], x0 + s.slots + s.goal, atol=1e-5)
    lead = srv.node("/world/markers/leader").props["position"]
    assert np.allclose(lead[:2], x0 + s.goal)


def test_the_view_follows_the_payload(viewer):
    srv = viewer.server
    world = srv.node("/world")
    viewer.runner._frame = _frame(viewer, payload_pos=np.array([1.5, -0.5, 0.3]))
    viewer.render_once(now=10.0)
    assert np.allclose(world.props["position"], (-1.5, 0.5, 0.0))
    assert all(b is not None for b, p, _ in world.updates if p == "position")
    viewer.controls.follow.user_sets(False)
    viewer.runner._frame = _frame(viewer, payload_pos=np.array([2.0, 0.0, 0.3]), t=7.0)
    viewer.render_once(now=11.0)
    assert np.allclose(world.props["position"], (0.0, 0.0, 0.0))
    # every scene node hangs under /world
    assert all(nm == "/world" or nm.startswith("/world/") or nm.startswith("/lights")
               for nm in srv.nodes if nm.startswith("/"))


def test_charts_get_a_rolling_window(viewer):
    srv = viewer.server
    uplots = [c for c in srv.calls if c[1] == "add_uplot"]
    assert len(uplots) == 3
    charts = viewer.charts
    n0 = len(charts.err.props["data"][0])
    assert n0 >= 1  # never empty: viser's client would not draw it
    _advance(viewer, 20)
    viewer.render_once(now=50.0)
    t = charts.err.props["data"][0]
    assert len(t) > n0 and len(charts.err.props["data"]) == viewer.session.n + 1
    assert len(charts.tx.props["data"][1]) == len(t) == len(charts.eta.props["data"][2])
    assert np.all(np.diff(t) > 0)
    # charts are refreshed at chart_hz, not every frame
    ups = charts.updates
    _advance(viewer, 3)
    viewer.render_once(now=50.01)
    assert charts.updates == ups
    # the window stays bounded
    hist = ChartHistory(2, window=1.0, sample_dt=0.1)
    for k in range(50):
        hist.append(0.1 * k, np.zeros(2), np.zeros(2), np.zeros(2))
    d = hist.data()
    assert d["t"][-1] - d["t"][0] <= 1.0 + 1e-9 and len(d["t"]) <= hist.capacity


# -- controls change the simulation ------------------------------------------------------
def _wait_until(cond, what: str, timeout: float = 30.0) -> None:
    """Poll ``cond`` until it holds (a liveness deadline, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"{what} (waited {timeout:g} s)"
        time.sleep(0.01)


def _passes(runner: SimRunner, k: int = 2) -> None:
    """Return after the simulation thread has gone through ``k`` more passes of its loop
    (each runs the submitted commands first)."""
    for _ in range(k):
        done = threading.Event()
        runner.submit(done.set)
        assert done.wait(30), "the simulation thread does not run commands"


def test_pause_stops_time(session):
    v = Viewer(session, server=FakeServer(), speed=math.inf)
    try:
        v.start()
        _wait_until(lambda: session.t >= 0.2, "the simulation did not run")
        pause = v.controls.pause
        pause.user_sets()
        _passes(v.runner)
        assert v.runner.paused and pause.props["label"] == "Resume"
        t1, steps1 = session.t, v.runner.steps
        _passes(v.runner, 5)
        assert session.t == t1 and v.runner.steps == steps1
        pause.user_sets()
        _wait_until(lambda: session.t > t1, "no step after Resume")
        assert pause.props["label"] == "Pause"
    finally:
        v.stop()
    assert not v.runner.alive and v.server.stopped


def _run_pending(v):
    v.runner.run_pending()


def test_amplitude_and_frequency_sliders_change_the_push(data):
    d = {**data, "push": {**data["push"], "amplitude": 0.0}}
    s = SimSession(d, robots=3)
    v = Viewer(s, server=FakeServer(), paused=True)
    dist = s.plant.disturbances
    s.step()
    assert np.allclose(s.data.xfrc_applied[dist.chassis_body, :3], 0)
    v.controls.amplitude.user_sets(60.0)
    v.controls.frequency.user_sets(3.0)
    _run_pending(v)
    assert np.allclose(dist.amplitude, 60.0) and np.allclose(dist.frequency, 3.0)
    for _ in range(10):
        s.step()
    f = s.data.xfrc_applied[dist.chassis_body, :3]
    assert np.max(np.abs(f)) > 1.0
    assert np.allclose(f, dist.force_at(s.plant.time - s.ctrl_dt))  # held from the step start
    # back to 0: the force is really gone (MuJoCo keeps xfrc_applied otherwise)
    v.controls.amplitude.user_sets(0.0)
    _run_pending(v)
    s.step()
    assert np.allclose(s.data.xfrc_applied[dist.chassis_body, :3], 0)
    # settings survive a reset
    v.controls.amplitude.user_sets(40.0)
    v.controls.reset.user_sets()
    _run_pending(v)
    assert s.t == 0 and np.allclose(s.plant.disturbances.amplitude, 40.0)
    assert np.allclose(s.plant.disturbances.frequency, 3.0)


def test_set_push_keeps_the_force_continuous(session):
    dist = session.plant.disturbances
    t = 3.7
    before = dist.force_at(t)
    dist.set_push(frequency=2.5, t=t)
    assert np.allclose(dist.force_at(t), before)
    assert not np.allclose(dist.force_at(t + 0.3), before)
    with pytest.raises(ValueError, match="amplitude"):
        dist.set_push(amplitude=-1.0)


def test_compensation_checkbox(viewer):
    s = viewer.session
    assert s.loop.law.compensate
    viewer.controls.compensate.user_sets(False)
    _run_pending(viewer)
    assert s.loop.law.compensate is False and s.compensate is False


def test_trigger_dropdown_rebuilds_the_loop(viewer):
    s = viewer.session
    _advance(viewer, 5)
    gen = s.generation
    viewer.controls.trigger.user_sets("static")
    _run_pending(viewer)
    assert s.trigger_name == "static" and s.loop.trigger.name == "static"
    assert s.t == 0 and s.generation == gen + 1
    s.step()
    assert np.all(np.isnan(s.chart_data()["eta"]))  # no eta for the static rule
    viewer.charts.update(s.chart_data())
    assert viewer.charts.eta.props["visible"] is False
    # the scene re-reads the plant but keeps its nodes (same geometry)
    nodes_before = {k: len(vs) for k, vs in viewer.server.nodes.items()}
    viewer.runner.publish()
    viewer.render_once(now=99.0)
    assert {k: len(vs) for k, vs in viewer.server.nodes.items()} == nodes_before
    viewer.controls.trigger.user_sets("nonsense")
    _run_pending(viewer)
    assert "nonsense" in viewer.runner.error


def test_reset_with_seed(viewer):
    s = viewer.session
    _advance(viewer, 5)
    viewer.controls.seed.user_sets(7)
    viewer.controls.reset.user_sets()
    _run_pending(viewer)
    assert s.t == 0 and s.seed == 7 and s.sc.seed == 7
    assert int(np.sum(s.counts)) == 0


def test_hold_dropdown_restarts_the_run_with_that_hold(viewer):
    from controllers.hold import ClosedLoopHold, ZeroOrderHold

    s = viewer.session
    # the transport preset's default is the closed hold; switch to the zero-order one
    assert s.hold == "closed" and isinstance(s.loop.network.hold, ClosedLoopHold)
    _advance(viewer, 5)
    gen = s.generation
    viewer.controls.hold.user_sets("zoh")
    _run_pending(viewer)
    assert s.hold == "zoh" and s.sc.hold == "zoh" and s.t == 0 and s.generation == gen + 1
    assert isinstance(s.loop.network.hold, ZeroOrderHold)
    viewer.controls.seed.user_sets(3)  # a reset keeps the hold, a trigger change too
    viewer.controls.reset.user_sets()
    viewer.controls.trigger.user_sets("static")
    _run_pending(viewer)
    assert s.hold == "zoh" and s.seed == 3 and s.loop.trigger.name == "static"
    viewer.controls.hold.user_sets("sample-and-pray")
    _run_pending(viewer)
    assert "sample-and-pray" in viewer.runner.error and s.hold == "zoh"


def test_loss_and_latency_apply_on_reset_seeded(viewer):
    s, c = viewer.session, viewer.controls
    assert s.loss == 0 and s.latency == 0
    c.loss.user_sets(0.4)
    c.latency.user_sets(0.06)
    _run_pending(viewer)
    assert s.sc.channel.loss == 0 and s.sc.channel.latency == 0  # not before Reset
    received = []
    for _ in range(2):
        c.reset.user_sets()
        _run_pending(viewer)
        assert s.t == 0 and s.sc.channel.loss == 0.4 and s.sc.channel.latency == 0.06
        for _ in range(40):
            s.step()
        received.append(s.loop.network.received)
    sent = s.counts
    assert np.array_equal(received[0], received[1])  # the same seed: the same losses
    # with loss, fewer copies are delivered than the broadcasts sent to the neighbours
    hearers = np.count_nonzero(s.loop.network.graph.adjacency, axis=0)  # [receiver, sender]
    assert 0 < received[1].sum() < np.sum(sent * hearers)
    viewer.runner.publish()
    viewer.render_once(now=50.0)
    assert "loss 0.4" in c.status.props["content"] and "hold closed" in c.status.props["content"]
    c.loss.user_sets(1.5)  # a browser can send anything: refused, nothing changes
    c.reset.user_sets()
    _run_pending(viewer)
    assert "loss" in viewer.runner.error and s.loss == 0.4 and s.t > 0


def test_view_command_takes_hold_loss_and_delay(data):
    from detc.cli import build_parser
    from detc.robot_commands import network_overrides

    args = build_parser().parse_args(["view", "--hold", "model", "--loss", "0.2",
                                      "--delay", "0.05"])
    assert args.hold == "model"
    net = network_overrides(args)
    assert net == {"loss": 0.2, "latency": 0.05}
    s = SimSession(data, robots=3, hold=args.hold, network=net)
    assert s.hold == "model" and s.sc.channel.loss == 0.2 and s.sc.channel.latency == 0.05
    v = Viewer(s, server=FakeServer(), paused=True)
    assert v.controls.hold.props["value"] == "model"
    assert v.controls.loss.props["value"] == 0.2 and v.controls.latency.props["value"] == 0.05
    v.stop()


def test_a_stopped_run_is_shown_and_can_be_reset(viewer, monkeypatch):
    s = viewer.session
    monkeypatch.setattr(s.plant, "status", lambda: "robot 1 tipped over")
    assert s.step() is False and "tipped over" in s.stopped
    assert not s.step() and not s.can_step()
    viewer.runner.publish()
    viewer.render_once(now=10.0)
    assert "tipped over" in viewer.controls.warning.props["content"]
    assert "Reset" in viewer.controls.warning.props["content"]
    viewer.controls.reset.user_sets()
    _run_pending(viewer)
    assert s.stopped is None and s.step()


def test_an_exception_in_the_step_stops_the_run_not_the_viewer(viewer, monkeypatch, capsys):
    s = viewer.session

    def boom():
        raise ValueError("u is not finite for robots [2]")

    monkeypatch.setattr(s.loop, "step", boom)
    assert s.step() is False
    assert "u is not finite" in s.stopped
    assert "ValueError" in capsys.readouterr().err


# -- pacing (a fake clock: no sleeping, nothing measured on the wall clock) ---------------
class FakeClock:
    """Seconds that pass only when something spends them: ``wait`` and the steps' cost."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def wait(self, seconds: float) -> None:
        self.now += seconds


class _ClockSession:
    """Minimal source for the pacer: t advances by ctrl_dt per step, which costs ``cost``
    seconds of the fake clock."""

    mode = "live"

    def __init__(self, clock: FakeClock, ctrl_dt=0.01, cost=0.0):
        self.clock, self.t, self.ctrl_dt, self.cost, self.n = clock, 0.0, ctrl_dt, cost, 1

    def can_step(self):
        return True

    def step(self):
        self.clock.now += self.cost
        self.t = round(self.t + self.ctrl_dt, 9)
        return True

    def frame(self):
        return None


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
    s = _ClockSession(clock)
    r = SimRunner(s, speed=speed, clock=clock, wait=clock.wait)
    _pace(clock, r, 1.0)
    # sim time is the clock times the speed, to within one control step
    assert abs(s.t - speed * clock.now) <= s.ctrl_dt + 1e-9, (s.t, clock.now)
    assert r.steps == round(s.t / s.ctrl_dt)
    assert not r.behind and r.rtf == pytest.approx(speed, rel=0.05)


def test_pacing_waits_between_steps_instead_of_spinning():
    clock = FakeClock()
    s = _ClockSession(clock, ctrl_dt=0.01)
    r = SimRunner(s, speed=1.0, clock=clock, wait=clock.wait)
    ticks = _pace(clock, r, 1.0)
    # one step and about one wait per control period, not a busy loop
    assert r.steps <= 101 and ticks <= 3 * r.steps + 3


def test_pacing_at_max_speed_never_waits():
    clock = FakeClock()
    s = _ClockSession(clock, ctrl_dt=0.01, cost=0.001)
    r = SimRunner(s, speed=math.inf, clock=clock, wait=clock.wait)
    for _ in range(500):
        r.tick()
    assert r.steps == 500 and clock.now == pytest.approx(0.5)  # only the steps' cost
    assert not r.behind


def test_a_slow_machine_is_reported_not_hidden():
    clock = FakeClock()
    s = _ClockSession(clock, ctrl_dt=0.01, cost=0.02)  # steps take twice their sim time
    r = SimRunner(s, speed=1.0, clock=clock, wait=clock.wait)
    _pace(clock, r, 1.6)
    assert r.behind and r.rtf == pytest.approx(0.5, rel=0.01)
    assert s.t == pytest.approx(0.8)  # one step per 0.02 s: no catching up in bursts


def test_pause_and_resume_move_the_anchor():
    clock = FakeClock()
    s = _ClockSession(clock)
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


def test_behind_warning_in_the_page(viewer):
    viewer.runner.behind, viewer.runner.rtf, viewer.runner.paused = True, 0.6, False
    viewer.controls.refresh(viewer.runner.frame)
    text = viewer.controls.warning.props["content"]
    assert "cannot keep up" in text and "0.60x" in text


# -- replay ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from robots.run import RunStopped, run_transport
    from robots.scenario import load_transport

    out = tmp_path_factory.mktemp("run")
    sc = load_transport(robots=3, seconds=1.0)
    with contextlib.suppress(RunStopped):
        run_transport(sc, out, video=False, progress=False, log=lambda *_: None)
    return out


def test_replay_plays_a_log(run_dir):
    s = ReplaySession(run_dir)  # the run folder or its log.npz
    v = Viewer(s, server=FakeServer(), paused=True)
    srv = v.server
    assert s.n == 3 and s.duration > 0.5 and s.note is None
    assert s.batches and "/world/robots/puck" not in srv.nodes
    for _ in range(10):
        s.step()
    v.runner.publish()
    assert v.render_once(now=10.0)
    frame = v.runner.frame
    for node, rows, _bt in v.scene._batch_rows:
        assert np.allclose(node.props["batched_positions"], frame.body_pos[rows], atol=1e-6)
    assert np.array_equal(v.runner.frame.counts, s.log["fire"][:11].sum(axis=0))
    assert len(v.charts.err.props["data"][0]) >= 2
    # the time slider seeks (user events only; our own updates are ignored)
    v.controls.time.user_sets(0.5)
    _run_pending(v)
    assert abs(s.t - 0.5) <= s.ctrl_dt
    v.controls.time.props["value"] = 0.9
    v.controls._on_seek(SimpleNamespace(client=None))
    _run_pending(v)
    assert abs(s.t - 0.5) <= s.ctrl_dt
    while s.step():
        pass
    assert not s.can_step() and s.t == s.duration


def test_replay_draws_the_recorded_poses(data, run_dir):
    """The replayed bodies are where the recorded run put them: a live run of the same
    scenario, stepped alongside, has the logged qpos, and its bodies' poses (kinematics of
    that qpos) equal the replay's to round-off."""
    import mujoco

    live = SimSession(data, robots=3)
    s = ReplaySession(run_dir / "log.npz")
    assert np.array_equal(live.body_ids, s.body_ids)
    m, d = live.model, mujoco.MjData(live.model)
    for k in range(6):
        if k:
            live.step()
            assert np.array_equal(s.log["qpos"][k - 1], live.data.qpos)
        s.seek(live.t)
        assert s.k == k
        d.qpos[:] = live.data.qpos
        mujoco.mj_kinematics(m, d)
        f = s.frame()
        np.testing.assert_allclose(f.body_pos, d.xpos[live.body_ids], rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.body_quat, d.xquat[live.body_ids], rtol=0, atol=1e-12)
        # the live frame's poses lag by the last physics substep only (mj_step's kinematics)
        assert np.max(np.abs(live.frame().body_pos - f.body_pos)) < 2e-3


def test_replay_of_a_log_without_qpos_falls_back_to_markers(run_dir, tmp_path):
    with np.load(run_dir / "log.npz") as z:
        old = {k: z[k] for k in z.files if k not in ("qpos", "qvel")}
    np.savez(tmp_path / "log.npz", **old)
    (tmp_path / "summary.json").write_text((run_dir / "summary.json").read_text())
    s = ReplaySession(tmp_path / "log.npz")
    assert "no qpos" in s.note and not s.batches
    v = Viewer(s, server=FakeServer(), paused=True)
    srv = v.server
    assert "/world/robots/puck" in srv.nodes and "/world/robots/payload" in srv.nodes
    for _ in range(10):
        s.step()
    v.runner.publish()
    assert v.render_once(now=10.0)
    puck = srv.node("/world/robots/puck").props["batched_positions"]
    assert np.allclose(puck[:, :2], s.log["positions"][10], atol=1e-5)
    assert "no qpos" in v.controls.warning.props["content"]


def test_replay_refuses_a_qpos_of_another_model(run_dir, tmp_path):
    from controllers.errors import ConfigError

    with np.load(run_dir / "log.npz") as z:
        log = {k: z[k] for k in z.files}
    log["qpos"] = log["qpos"][:, :-1]
    np.savez(tmp_path / "log.npz", **log)
    (tmp_path / "summary.json").write_text((run_dir / "summary.json").read_text())
    with pytest.raises(ConfigError, match="nq ="):
        ReplaySession(tmp_path / "log.npz")


def test_both_sessions_give_the_viewer_exactly_its_interface(session, run_dir):
    replay = ReplaySession(run_dir / "log.npz")
    assert isinstance(session, LiveSource) and session.mode == "live"
    assert isinstance(replay, ReplaySource) and replay.mode == "replay"
    assert not isinstance(replay, LiveSource) and not isinstance(session, ReplaySource)
    assert not isinstance(_ClockSession(FakeClock()), Source)  # a partial source is not one


def test_replay_errors_are_clear(tmp_path):
    from controllers.errors import ConfigError

    with pytest.raises(ConfigError, match="no replay log"):
        ReplaySession(tmp_path / "nope.npz")
    np.savez(tmp_path / "log.npz", t=np.zeros(3))
    with pytest.raises(ConfigError, match="lacks"):
        ReplaySession(tmp_path / "log.npz")


# -- a real viser server, clients coming and going; the command --------------------------
def _free_port() -> int:
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return int(sk.getsockname()[1])


def test_browsers_come_and_go_without_stalling_the_simulation(data):
    from benchmarks.viewer import DrainClient

    s = SimSession(data, robots=3)
    port = _free_port()
    v = Viewer(s, host="127.0.0.1", port=port, speed=math.inf)
    try:
        v.start()
        clients = [DrainClient(f"ws://127.0.0.1:{port}") for _ in range(3)]
        for c in clients:
            c.start()
        _wait_until(lambda: len(v.server.get_clients()) == 3, "three clients")
        f0 = v.scene.frames
        for c in clients[:2]:
            c.stop()
        t0, steps0 = s.t, v.runner.steps
        # the simulation, the scene and the remaining client all go on (counted, not timed)
        _wait_until(lambda: v.runner.steps > steps0 + 10 and s.t > t0, "the simulation stalled")
        _wait_until(lambda: v.scene.frames > f0 + 10, "the scene stalled")
        _wait_until(lambda: clients[2].messages > 10, "the last client got nothing")
        clients[2].stop()
        _wait_until(lambda: not v.server.get_clients(), "the clients did not leave")
        steps1 = v.runner.steps
        _wait_until(lambda: v.runner.steps > steps1, "nobody watching: it stopped")
    finally:
        v.stop()
    assert not v.runner.alive


def test_view_command_is_registered():
    from detc.cli import build_parser

    args = build_parser().parse_args(["view"])
    assert args.host == "127.0.0.1" and args.port == 8080 and args.replay is None
    args = build_parser().parse_args(["view", "transport", "--replay", "out/log.npz",
                                      "--robots", "8", "--seed", "3", "--trigger", "static"])
    assert args.replay == "out/log.npz" and args.robots == 8 and args.trigger == "static"


def test_view_command_serves_and_stops_on_ctrl_c(tmp_path):
    port = _free_port()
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
