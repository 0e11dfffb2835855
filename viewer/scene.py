"""The 3D scene of the viewer (viser): :class:`SceneSync` builds the nodes of a source and
pushes each :class:`viewer.source.Frame` to them.

Scene (z up, metres)
    the video's look (viewer.look): the heightfield as a smooth mesh in the soil texture's
    colour, lit by the model's low sun (its direction and colour) and a dim ambient light, so
    the bumps show as shading; the mud and ice patches in their material colours, labelled
    as in the video (kind and friction); the sky's gradient as the background; the initial
    camera where the video's ``follow`` camera stands (low, three-quarter, behind the team,
    backed off for the page's narrower view); then
    robots and payload from the MuJoCo geometry as batched meshes (one instance per body, see
    viewer.geometry); above the payload, for each robot i in its chart colour, a ring
    at its formation slot ``x0 + c_i + g`` and a dot at its position p_i that turns yellow
    and grows when it broadcasts; a violet pin at the virtual leader ``x0 + g``; arrows from
    p_i for the true disturbance (red, ``ground_truth_disturbance``) and the estimate (blue,
    ``dhat[:2]``), ``arrow_scale`` metres per m/s, at most MAX_ARROW long; a green ring at
    the goal. Everything hangs under one ``/world`` frame, shifted every frame so that the
    payload stays at the origin, where the camera looks ("Camera follows the payload"): one
    message for all browsers, and each user's orbit and zoom stay theirs.
"""

from __future__ import annotations

import contextlib

import numpy as np

from models.display import FLASH_RGBA as _FLASH_RGBA
from models.display import patch_labels
from models.scene import PAYLOAD_PLANK

from .geometry import (
    box_mesh,
    cone_mesh,
    cylinder_mesh,
    geom_mesh_world,
    geom_rgba,
    ring_mesh,
    sphere_mesh,
    terrain_meshes,
)
from .look import (
    AMBIENT_INTENSITY,
    SUN_INTENSITY,
    follow_camera,
    sky_gradient,
    sun,
    texture_mean_rgb,
)
from .source import Frame, Source

try:  # one message for several props of a node, see set_props
    from viser._messages import SceneNodeUpdateMessage as _UpdateMessage
except ImportError:  # pragma: no cover - other viser versions: public setters
    _UpdateMessage = None

#: Robot colours (charts, slot rings, position dots), cycled for large teams.
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")
#: Colour of a robot that broadcasts: the video's (models.display.FLASH_RGBA).
FLASH_RGB = tuple(int(round(255 * c)) for c in _FLASH_RGBA[:3])
TRUE_RGB = (220, 40, 40)
EST_RGB = (30, 110, 230)
LEADER_RGB = (140, 60, 200)
#: The radio's links (on a radio): both ways, one way, recently dropped; a ray's hit.
LINK_RGB = (50, 200, 80)
ONE_WAY_RGB = (40, 200, 230)
DROPPED_RGB = (140, 140, 140)
HIT_RGB = (230, 30, 30)
#: How long a dropped link stays drawn grey [s].
LINK_DROPPED_SECONDS = 0.6
GOAL_RGB = (40, 170, 70)
GROUND_SIDES = (104, 88, 66)
#: Height of the markers (slot rings, robot dots, arrows) above the payload centre [m].
MARKER_LIFT = 0.09
#: Longest arrow drawn [m] (a diverging run would otherwise fill the screen).
MAX_ARROW = 1.5

def set_props(handle, **props) -> None:
    """Assign props of a viser scene node, all in one update message when possible.

    viser's public setters send one message per prop (and cast, compare and copy each
    value); a pose update of a batched mesh is two. With a real viser handle this sends one
    ``SceneNodeUpdateMessage`` carrying every prop and records the values in the handle's
    state (so late-joining browsers get them); anything else (a test double, a future viser
    without these internals) gets the props assigned one by one through the public API.
    The values must be fresh arrays of the prop's dtype that the caller does not reuse.
    """
    impl = getattr(handle, "_impl", None)
    api = getattr(impl, "api", None)
    if _UpdateMessage is not None and api is not None and hasattr(api, "_queue_scene_message"):
        if getattr(impl, "removed", False):
            return
        for k, v in props.items():
            setattr(impl.props, k, v)
        api._queue_scene_message(_UpdateMessage(impl.name, dict(props)))
        return
    for k, v in props.items():
        setattr(handle, k, v)


def hex_rgb(color: str) -> tuple[int, int, int]:
    """'#rrggbb' -> (r, g, b) ints."""
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def robot_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 chart colours of the robots."""
    return np.array([hex_rgb(PALETTE[i % len(PALETTE)]) for i in range(n)], np.uint8)


class SceneSync:
    """Builds the scene of a source and pushes each :class:`Frame` to it.

    Args:
        server: a viser.ViserServer (or an object with the same subset of API).
        source: a viewer.source.Source (static geometry: model, data, terrain, slots,
            goal, n, batches, body_ids).
        arrow_scale: arrow length per disturbance [m per m/s].
    """

    def __init__(self, server, source: Source, arrow_scale: float = 1.5):
        self.server = server
        self.source = source
        self.arrow_scale = float(arrow_scale)
        self.show_arrows = True
        self.follow = True
        self._world_offset = None
        self.generation = None
        self.frames = 0
        self._nodes: dict[str, object] = {}
        self._terrain_sig = None
        self._robot_sig = None
        self._last_flash = None
        self._arrows_visible = True
        self._link_up = None  # the radio's pairs up at the last frame (link_segments)
        self._link_down_t = None
        self._setup_world()

    # -- building ------------------------------------------------------------------------
    def _setup_world(self) -> None:
        sc = self.server.scene
        sc.set_up_direction("+z")
        # no environment map: its prefiltering takes ~25 s in software WebGL; the video's
        # lights instead (a dim uniform light for MuJoCo's headlight, the model's low sun)
        sc.configure_environment_map(None)
        sc.configure_default_lights(False, cast_shadow=False)
        src = self.source
        direction, rgb = sun(src.model)
        sc.add_light_ambient("/lights/ambient", intensity=AMBIENT_INTENSITY)
        sc.add_light_directional("/lights/sun", color=rgb, intensity=SUN_INTENSITY,
                                 position=tuple((-direction * 8).tolist()))
        sc.set_background_image(sky_gradient(src.model), format="png")
        # every node hangs under /world; following the payload moves this one frame (one
        # message per frame for all browsers, and the user's orbit and zoom stay theirs)
        self._world = sc.add_frame("/world", show_axes=False)
        cam = self.server.initial_camera
        position, look, fov = follow_camera(src.model, src.data, src.n)
        cam.position = tuple(position.tolist())
        cam.look_at = tuple(look.tolist())
        cam.fov = fov

    def _add(self, key: str, node) -> None:
        old = self._nodes.pop(key, None)
        if old is not None and old is not node:
            with contextlib.suppress(Exception):
                old.remove()
        self._nodes[key] = node

    def _drop(self, prefix: str) -> None:
        for key in [k for k in self._nodes if k.startswith(prefix)]:
            with contextlib.suppress(Exception):
                self._nodes.pop(key).remove()

    def rebuild(self, generation) -> None:
        """(Re)create the nodes whose geometry changed with the source's new plant."""
        src, sc = self.source, self.server.scene
        terr = src.terrain
        tsig = (np.asarray(terr.heights).tobytes(), tuple(terr.config.patches),
                tuple(getattr(terr.config, "obstacles", ())))
        if tsig != self._terrain_sig:
            self._drop("/world/terrain")
            m, d = src.model, src.data
            soil = tuple(int(c) for c in texture_mean_rgb(m))
            for part, (v, f) in terrain_meshes(terr).items():
                self._add(f"/world/terrain/{part}", sc.add_mesh_simple(
                    f"/world/terrain/{part}", v, f,
                    color=soil if part == "surface" else GROUND_SIDES,
                    flat_shading=part == "sides", cast_shadow=False, receive_shadow=False))
            for g in range(m.ngeom):
                name = m.geom(g).name
                if m.geom_bodyid[g] != 0 or not name.startswith(("patch", "obstacle")):
                    continue  # the patches' overlays and the rocks: static geoms
                mesh = geom_mesh_world(m, d, g)
                if mesh is None:
                    continue
                rgb = tuple(int(c) for c in np.round(geom_rgba(m, g)[:3] * 255))
                self._add(f"/world/terrain/{name}", sc.add_mesh_simple(
                    f"/world/terrain/{name}", mesh[0], mesh[1], color=rgb, cast_shadow=False,
                    receive_shadow=False))
            for k, (text, (x, y)) in enumerate(patch_labels(terr.config.patches)):
                z = float(terr.height_at(np.array([[x, y]]))[0]) + 0.05
                self._add(f"/world/terrain/label{k}", sc.add_label(
                    f"/world/terrain/label{k}", text, position=(x, y, z),
                    anchor="center-center", font_screen_scale=0.8))
            goal = np.asarray(src.goal, float)
            gz = float(terr.height_at(goal[None])[0]) + 0.012
            v, f = ring_mesh(0.55, 0.65, 48)
            self._add("/world/terrain/goal", sc.add_mesh_simple(
                "/world/terrain/goal", v, f, color=GOAL_RGB, position=(goal[0], goal[1], gz),
                cast_shadow=False, receive_shadow=False))
            self._terrain_sig = tsig
        rsig = (src.n, tuple((b.key, tuple(b.bodies)) for b in src.batches))
        if rsig != self._robot_sig:
            self._drop("/world/robots")
            self._drop("/world/markers")
            self._build_bodies()
            self._build_markers()
            self._robot_sig = rsig
            self._last_flash = None
        self.generation = generation

    def _build_bodies(self) -> None:
        src, sc, n = self.source, self.server.scene, self.source.n
        ident = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        far = np.zeros((n, 3))
        if src.batches:  # live: the MuJoCo geometry
            self._batch_rows = []
            for bt in src.batches:
                rows = np.searchsorted(src.body_ids, bt.bodies)
                k = len(rows)
                node = sc.add_batched_meshes_simple(
                    f"/world/robots/{bt.key}", bt.vertices, bt.faces,
                    batched_wxyzs=np.tile([1.0, 0, 0, 0], (k, 1)),
                    batched_positions=np.zeros((k, 3)),
                    batched_colors=np.tile(bt.rgb, (k, 1)),
                    opacity=None if bt.opacity >= 1 else bt.opacity,
                    lod="off", cast_shadow=False, receive_shadow=False)
                self._add(f"/world/robots/{bt.key}", node)
                self._batch_rows.append((node, rows, bt))
        else:  # replay: markers
            self._batch_rows = []
            v, f = cylinder_mesh(0.19, 0.05, 24)
            self._add("/world/robots/puck", sc.add_batched_meshes_simple(
                "/world/robots/puck", v, f, batched_wxyzs=ident, batched_positions=far,
                batched_colors=np.tile((40, 46, 56), (n, 1)), lod="off", cast_shadow=False,
                receive_shadow=False))
            v, f = box_mesh(self._plank_half())
            self._add("/world/robots/payload", sc.add_mesh_simple(
                "/world/robots/payload", v, f, color=(199, 143, 84), opacity=0.8,
                cast_shadow=False, receive_shadow=False))

    def _plank_half(self) -> tuple[float, float, float]:
        m = self.source.model
        g = m.geom(PAYLOAD_PLANK).id
        return tuple(float(s) for s in m.geom_size[g])

    def _build_markers(self) -> None:
        sc, n = self.server.scene, self.source.n
        colors = robot_colors(n)
        ident = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        v, f = ring_mesh(0.07, 0.1, 32)
        self._add("/world/markers/slots", sc.add_batched_meshes_simple(
            "/world/markers/slots", v, f, batched_wxyzs=ident, batched_positions=np.zeros((n, 3)),
            batched_colors=colors, side="double", lod="off", cast_shadow=False,
            receive_shadow=False))
        v, f = sphere_mesh(0.045, 8, 14)
        self._add("/world/markers/robots", sc.add_batched_meshes_simple(
            "/world/markers/robots", v, f, batched_wxyzs=ident,
            batched_positions=np.zeros((n, 3)), batched_scales=np.ones(n),
            batched_colors=colors, lod="off", cast_shadow=False, receive_shadow=False))
        v, f = cone_mesh(0.09, 0.28, 20)
        v = v * np.array([1, 1, -1], np.float32) + np.array([0, 0, 0.28], np.float32)
        f = f[:, ::-1].copy()  # mirrored: keep the faces counter-clockwise
        self._add("/world/markers/leader", sc.add_mesh_simple(
            "/world/markers/leader", v, f, color=LEADER_RGB, cast_shadow=False,
            receive_shadow=False))
        pts = np.zeros((2 * n, 2, 3))
        pts[:, 1, 0] = 1e-3
        cols = np.array([TRUE_RGB] * n + [EST_RGB] * n, np.uint8)
        self._add("/world/markers/arrows", sc.add_arrows(
            "/world/markers/arrows", pts, cols, shaft_radius=0.012, head_radius=0.03,
            head_length=0.06))

    # -- per frame -----------------------------------------------------------------------
    def update(self, frame: Frame) -> None:
        """Push one frame: every pose, colour and arrow, in one atomic block."""
        if self.generation != getattr(frame, "generation", self.generation):
            self.rebuild(frame.generation)
        n = self.source.n
        nodes = self._nodes
        with self.server.atomic():
            if frame.body_pos is not None and self._batch_rows:
                pos = frame.body_pos.astype(np.float32)
                quat = frame.body_quat.astype(np.float32)
                for node, rows, _bt in self._batch_rows:
                    set_props(node, batched_positions=pos[rows], batched_wxyzs=quat[rows])
            if frame.body_pos is None:
                puck = nodes["/world/robots/puck"]
                z = frame.heights + 0.1
                set_props(puck, batched_positions=np.column_stack(
                    [frame.positions, z]).astype(np.float32))
                pay = nodes["/world/robots/payload"]
                pay.position = tuple(frame.payload_pos.tolist())
                pay.wxyz = tuple(frame.payload_quat.tolist())
            flash = np.asarray(frame.flash, bool)
            if self._last_flash is None or not np.array_equal(flash, self._last_flash):
                self._set_flash(flash)
                self._last_flash = flash.copy()
            zm = float(frame.payload_pos[2]) + MARKER_LIFT
            goal = np.asarray(self.source.goal, float)
            slots = np.asarray(self.source.slots, float) + frame.x0 + goal
            set_props(nodes["/world/markers/slots"], batched_positions=np.column_stack(
                [slots, np.full(n, zm - 0.02)]).astype(np.float32))
            set_props(nodes["/world/markers/robots"], batched_positions=np.column_stack(
                [frame.positions, np.full(n, zm)]).astype(np.float32))
            lead = frame.x0 + goal
            nodes["/world/markers/leader"].position = (float(lead[0]), float(lead[1]), zm)
            arrows = nodes["/world/markers/arrows"]
            if self.show_arrows:
                set_props(arrows, points=self.arrow_points(frame, zm + 0.03))
            if self._arrows_visible != self.show_arrows:
                arrows.visible = self._arrows_visible = self.show_arrows
            if getattr(frame, "links", None) is not None:
                self._update_links(frame)
            offset = (-float(frame.payload_pos[0]), -float(frame.payload_pos[1]), 0.0) \
                if self.follow else (0.0, 0.0, 0.0)
            if offset != self._world_offset:
                self._world.position = offset
                self._world_offset = offset
        self.frames += 1

    def link_segments(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """(S, 2, 3) segments and (S, 2, 3) uint8 colours of the radio's links: one per pair
        of robots (green both ways, cyan one way, grey for :data:`LINK_DROPPED_SECONDS` after
        a drop, else a point), then a short red mark at each ray hit (at most one per pair)."""
        n = self.source.n
        h, a = np.asarray(frame.links, bool), np.asarray(frame.antennas, float)
        iu = np.triu_indices(n, 1)
        both = h[iu] & h.T[iu]
        one = (h[iu] | h.T[iu]) & ~both
        if self._link_up is None or len(self._link_up) != len(both):
            self._link_up = np.zeros(len(both), bool)
            self._link_down_t = np.full(len(both), -np.inf)
        up = both | one
        self._link_down_t[self._link_up & ~up] = frame.t
        self._link_up = up
        grey = ~up & (frame.t - self._link_down_t <= LINK_DROPPED_SECONDS)
        seg = np.zeros((2 * len(both), 2, 3))
        col = np.zeros((2 * len(both), 2, 3), np.uint8)
        seg[: len(both), 0] = a[iu[0]]
        seg[: len(both), 1] = np.where((up | grey)[:, None], a[iu[1]], a[iu[0]])
        col[: len(both)] = np.where(both[:, None, None], LINK_RGB,
                                    np.where(one[:, None, None], ONE_WAY_RGB, DROPPED_RGB))
        hits = np.asarray(frame.link_hits, float).reshape(-1, 3)[: len(both)]
        k = len(both)
        seg[k: k + len(hits), 0] = hits
        seg[k: k + len(hits), 1] = hits + [0.0, 0.0, 0.15]
        seg[k + len(hits):] = a[0]  # unused: collapsed to a point
        col[k:] = HIT_RGB
        return seg.astype(np.float32), col

    def _update_links(self, frame: Frame) -> None:
        seg, col = self.link_segments(frame)
        node = self._nodes.get("/world/markers/links")
        if node is None:
            self._add("/world/markers/links", self.server.scene.add_line_segments(
                "/world/markers/links", seg, col, thickness=3.0, thickness_units="screen"))
        else:
            set_props(node, points=seg, colors=col)

    def arrow_points(self, frame: Frame, z: float) -> np.ndarray:
        """(2N, 2, 3) start and end of the true (first N) and estimated disturbance arrows."""
        n = self.source.n
        start = np.column_stack([frame.positions, np.full(n, z)])
        pts = np.zeros((2 * n, 2, 3))
        for k, d in enumerate((frame.d_true, frame.dhat)):
            vec = np.asarray(d, float) * self.arrow_scale
            length = np.linalg.norm(vec, axis=1)
            long = length > MAX_ARROW
            vec[long] *= (MAX_ARROW / length[long])[:, None]
            vec[length < 1e-3] = (1e-3, 0.0)
            pts[k * n:(k + 1) * n, 0] = start
            pts[k * n:(k + 1) * n, 1] = start + np.column_stack([vec, np.zeros(n)])
        return pts.astype(np.float32)

    def _set_flash(self, flash: np.ndarray) -> None:
        n = self.source.n
        base = robot_colors(n)
        dots = self._nodes["/world/markers/robots"]
        dots.batched_colors = np.where(flash[:, None], np.array(FLASH_RGB, np.uint8), base)
        dots.batched_scales = np.where(flash, 2.2, 1.0).astype(np.float32)
        for node, _rows, bt in self._batch_rows:
            if bt.flash:
                lit = flash[np.asarray(bt.robots)]
                node.batched_colors = np.where(lit[:, None], np.array(FLASH_RGB, np.uint8),
                                               bt.rgb[None, :]).astype(np.uint8)
        if "/world/robots/puck" in self._nodes:
            self._nodes["/world/robots/puck"].batched_colors = np.where(
                flash[:, None], np.array(FLASH_RGB, np.uint8), np.array((40, 46, 56), np.uint8))
