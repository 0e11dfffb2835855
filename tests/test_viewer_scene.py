"""The viewer's 3D scene (viewer.scene, viewer.geometry, viewer.look) against a fake viser
server: geometry batches, the terrain mesh, the video's look, one atomic block per frame,
flashes, markers, arrows and the followed payload."""

from __future__ import annotations

import math

import numpy as np
from viewer_fakes import FakeServer, advance

from viewer.geometry import FLASH_GEOMS, body_batches, terrain_grid, terrain_meshes
from viewer.page import Viewer
from viewer.scene import FLASH_RGB, MAX_ARROW, robot_colors
from viewer.source import Frame


def test_body_batches_cover_every_visible_robot_geom(live_session):
    m, n = live_session.model, live_session.n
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


def test_flash_batches_are_the_geoms_set_flash_lights(live_session):
    from models.display import FLASH_RGBA

    plant = live_session.plant
    base = plant.model.geom_rgba.copy()
    plant.set_flash(np.ones(live_session.n, bool))
    lit = {g for g in range(plant.model.ngeom)
           if not np.allclose(plant.model.geom_rgba[g], base[g])}
    plant.set_flash(np.zeros(live_session.n, bool))
    names = {plant.model.geom(g).name.split("_", 1)[1] for g in lit}
    assert names == set(FLASH_GEOMS)
    assert np.allclose(np.array(FLASH_RGB) / 255, FLASH_RGBA[:3], atol=0.01)
    flash = [bt for bt in body_batches(plant.model, live_session.n) if bt.flash]
    assert {bt.key.split("_")[0] for bt in flash} == {"chassis", "deck"}


def test_terrain_mesh_follows_mujocos_triangles(live_session):
    terr = live_session.terrain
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


def test_scene_has_terrain_patches_robots_and_markers(fake_viewer):
    srv, s = fake_viewer.server, fake_viewer.session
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


def test_the_scene_has_the_videos_look(fake_viewer):
    """Soil colour, sun and camera come from the model the video renders, not from copies."""

    from models.cameras import CAMERAS

    srv, m = fake_viewer.server, fake_viewer.session.model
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
    patches = fake_viewer.session.sc.plant_config.scene.terrain.patches
    assert labels == sorted(f"{p.kind}  mu = {p.friction:g}" for p in patches)
    assert labels == ["mud  mu = 0.4", "slush  mu = 0.2"]
    # the initial camera stands where the video's follow camera does: low, three-quarter
    cam, view = srv.initial_camera, CAMERAS["follow"]
    back = np.asarray(cam.look_at) - np.asarray(cam.position)
    dist = np.linalg.norm(back)
    assert math.isclose(math.degrees(math.asin(back[2] / dist)), view["elevation"], abs_tol=1e-6)
    assert math.isclose(math.degrees(math.atan2(back[1], back[0])), view["azimuth"],
                        abs_tol=1e-6)
    assert dist > view["base_distance"] and math.isclose(cam.fov, math.radians(45))


def test_one_atomic_block_per_frame_with_every_pose(fake_viewer):
    srv, s = fake_viewer.server, fake_viewer.session
    blocks0 = srv.blocks
    sent = 0
    for k in range(5):
        advance(fake_viewer, 3)
        sent += fake_viewer.render_once(now=100.0 + k)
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
    assert not fake_viewer.render_once(now=200.0)
    assert srv.blocks - blocks0 == 5


def test_nothing_is_sent_while_no_browser_is_connected(live_session):
    srv = FakeServer(clients=0)
    v = Viewer(live_session, server=srv, paused=True)
    blocks0 = srv.blocks
    advance(v, 2)
    assert not v.render_once(now=1.0) and srv.blocks == blocks0
    srv.clients[0] = object()
    assert v.render_once(now=2.0) and srv.blocks == blocks0 + 1


def _frame(v: Viewer, **over) -> Frame:
    f = v.runner.frame
    kw = {k: getattr(f, k) for k in f.__dataclass_fields__}
    kw.update(over)
    kw["seq"] = f.seq + 1000 + len(over)
    return Frame(**kw)


def test_flash_follows_fire(fake_viewer):
    srv, n = fake_viewer.server, fake_viewer.session.n
    mask = np.zeros(n, bool)
    mask[1] = True
    fake_viewer.runner._frame = _frame(fake_viewer, flash=mask)
    fake_viewer.render_once(now=10.0)
    dots = srv.node("/world/markers/robots")
    assert np.array_equal(dots.props["batched_colors"][1], FLASH_RGB)
    assert np.array_equal(dots.props["batched_colors"][0], robot_colors(n)[0])
    assert dots.props["batched_scales"][1] > dots.props["batched_scales"][0]
    for bt in fake_viewer.session.batches:
        if bt.flash:
            cols = srv.node(f"/world/robots/{bt.key}").props["batched_colors"]
            lit = np.all(cols == np.array(FLASH_RGB, np.uint8), axis=1)
            assert np.array_equal(lit, np.asarray(bt.robots) == 1)
    fake_viewer.runner._frame = _frame(fake_viewer, flash=np.zeros(n, bool), t=5.0)
    fake_viewer.render_once(now=11.0)
    assert np.array_equal(dots.props["batched_colors"], robot_colors(n))


def test_arrows_follow_the_true_and_estimated_disturbances(fake_viewer):
    srv, n = fake_viewer.server, fake_viewer.session.n
    d_true = np.tile([0.2, -0.1], (n, 1))
    dhat = np.tile([0.0, 0.3], (n, 1))
    dhat[0] = (5.0, 0.0)  # too long: clipped to MAX_ARROW
    fake_viewer.runner._frame = _frame(fake_viewer, d_true=d_true, dhat=dhat)
    fake_viewer.render_once(now=10.0)
    pts = np.asarray(srv.node("/world/markers/arrows").props["points"])
    assert pts.shape == (2 * n, 2, 3)
    vec = pts[:, 1] - pts[:, 0]
    assert np.allclose(vec[:n, :2], d_true * fake_viewer.scene.arrow_scale, atol=1e-5)
    assert np.allclose(vec[n + 1:, :2], dhat[1:] * fake_viewer.scene.arrow_scale, atol=1e-5)
    assert np.isclose(np.linalg.norm(vec[n]), MAX_ARROW, atol=1e-4)
    assert np.allclose(vec[:, 2], 0)
    assert np.allclose(pts[:n, 0, :2], fake_viewer.runner.frame.positions, atol=1e-5)
    # the arrow scale slider changes the length
    fake_viewer.controls.arrow_scale.user_sets(3.0)
    fake_viewer.runner._frame = _frame(fake_viewer, d_true=d_true, dhat=dhat, t=9.0)
    fake_viewer.render_once(now=11.0)
    vec = np.diff(np.asarray(srv.node("/world/markers/arrows").props["points"]), axis=1)[:, 0]
    assert np.allclose(vec[:n, :2], d_true * 3.0, atol=1e-5)


def test_markers_follow_leader_and_slots(fake_viewer):
    srv, s = fake_viewer.server, fake_viewer.session
    x0 = np.array([-1.0, 0.5])
    fake_viewer.runner._frame = _frame(fake_viewer, x0=x0)
    fake_viewer.render_once(now=10.0)
    slots = srv.node("/world/markers/slots").props["batched_positions"]
    assert np.allclose(slots[:, :2], x0 + s.slots + s.goal, atol=1e-5)
    lead = srv.node("/world/markers/leader").props["position"]
    assert np.allclose(lead[:2], x0 + s.goal)


def test_the_view_follows_the_payload(fake_viewer):
    srv = fake_viewer.server
    world = srv.node("/world")
    fake_viewer.runner._frame = _frame(fake_viewer, payload_pos=np.array([1.5, -0.5, 0.3]))
    fake_viewer.render_once(now=10.0)
    assert np.allclose(world.props["position"], (-1.5, 0.5, 0.0))
    assert all(b is not None for b, p, _ in world.updates if p == "position")
    fake_viewer.controls.follow.user_sets(False)
    fake_viewer.runner._frame = _frame(fake_viewer, payload_pos=np.array([2.0, 0.0, 0.3]), t=7.0)
    fake_viewer.render_once(now=11.0)
    assert np.allclose(world.props["position"], (0.0, 0.0, 0.0))
    # every scene node hangs under /world
    assert all(nm == "/world" or nm.startswith("/world/") or nm.startswith("/lights")
               for nm in srv.nodes if nm.startswith("/"))
