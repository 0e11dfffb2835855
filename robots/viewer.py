"""Live browser viewer of the transport demo (viser): scene, charts and controls.

``detc view`` (robots.viewer_cli) builds a :class:`Viewer` around a
:class:`robots.viewer_sim.SimSession` (live) or :class:`robots.viewer_sim.ReplaySession`
(``--replay log.npz``) and serves it on http://127.0.0.1:8080 by default.

Threads
    * the simulation thread (:class:`robots.viewer_sim.SimRunner`) steps the run in real time
      (or at the chosen speed) and alone touches the plant;
    * the render thread (:meth:`Viewer._render_loop`) asks it for a :class:`Frame` at
      ``fps`` <= 30 Hz and pushes the scene update of that frame inside one
      ``server.atomic()`` block; charts and status text are refreshed at ``chart_hz``
      (a few Hz), not every frame;
    * viser's own threads serve the browsers; GUI callbacks only queue commands for the
      simulation thread. Browser tabs may come and go at any time: nothing waits for them,
      and while no tab is connected the render thread sends nothing.

Scene (z up, metres)
    terrain mesh of the heightfield (1 m checker, side walls) with the mud and ice patches;
    robots and payload from the MuJoCo geometry as batched meshes (one instance per body, see
    robots.viewer_geometry); above the payload, for each robot i in its chart colour, a ring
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
import math
import threading
import time

import numpy as np

from .plant import FLASH_RGBA as _FLASH_RGBA
from .viewer_geometry import (
    box_mesh,
    cone_mesh,
    cylinder_mesh,
    geom_mesh_world,
    geom_rgba,
    ring_mesh,
    sphere_mesh,
    terrain_meshes,
)
from .viewer_sim import Frame, SimRunner

try:  # one message for several props of a node, see set_props
    from viser._messages import SceneNodeUpdateMessage as _UpdateMessage
except ImportError:  # pragma: no cover - other viser versions: public setters
    _UpdateMessage = None

#: Robot colours (charts, slot rings, position dots), cycled for large teams.
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")
#: Colour of a robot that broadcasts: the video's (robots.plant.FLASH_RGBA).
FLASH_RGB = tuple(int(round(255 * c)) for c in _FLASH_RGBA[:3])
TRUE_RGB = (220, 40, 40)
EST_RGB = (30, 110, 230)
LEADER_RGB = (140, 60, 200)
GOAL_RGB = (40, 170, 70)
GROUND_LIGHT = (122, 143, 92)
GROUND_DARK = (110, 133, 84)
GROUND_SIDES = (104, 88, 66)
#: Height of the markers (slot rings, robot dots, arrows) above the payload centre [m].
MARKER_LIFT = 0.09
#: Longest arrow drawn [m] (a diverging run would otherwise fill the screen).
MAX_ARROW = 1.5
#: Initial camera position relative to the point it looks at (the payload, or with the camera
#: not following, the world origin) [m].
CAMERA_OFFSET = np.array([-0.7, -3.4, 2.1])
SPEEDS = {"0.25x": 0.25, "0.5x": 0.5, "1x (real time)": 1.0, "2x": 2.0, "4x": 4.0,
          "max": math.inf}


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
        source: SimSession or ReplaySession (static geometry: model, data, terrain, slots,
            goal, n, batches, body_ids).
        arrow_scale: arrow length per disturbance [m per m/s].
    """

    def __init__(self, server, source, arrow_scale: float = 1.5):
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
        self._setup_world()

    # -- building ------------------------------------------------------------------------
    def _setup_world(self) -> None:
        sc = self.server.scene
        sc.set_up_direction("+z")
        # no environment map: its prefiltering takes ~25 s in software WebGL; own lights
        sc.configure_environment_map(None)
        sc.configure_default_lights(False, cast_shadow=False)
        sc.add_light_hemisphere("/lights/sky", sky_color=(205, 222, 255),
                                ground_color=(120, 105, 80), intensity=1.6)
        sun = np.array([-0.45, 0.6, -0.45])
        sc.add_light_directional("/lights/sun", color=(255, 246, 230), intensity=1.8,
                                 position=tuple((-sun / np.linalg.norm(sun) * 8).tolist()))
        # every node hangs under /world; following the payload moves this one frame (one
        # message per frame for all browsers, and the user's orbit and zoom stay theirs)
        self._world = sc.add_frame("/world", show_axes=False)
        cam = self.server.initial_camera
        m = self.source.model
        half = float(np.max(m.geom_size[m.geom("payload_plank").id][:2]))
        grow = max(1.0, half / 0.6) ** 0.5  # back off a little for big teams' big planks
        cam.position = tuple((CAMERA_OFFSET * grow).tolist())
        cam.look_at = (0.0, 0.0, 0.0)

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
        tsig = (np.asarray(terr.heights).tobytes(), tuple(terr.config.patches))
        if tsig != self._terrain_sig:
            self._drop("/world/terrain")
            for part, (v, f), rgb in zip(
                    ("light", "dark", "sides"), terrain_meshes(terr).values(),
                    (GROUND_LIGHT, GROUND_DARK, GROUND_SIDES), strict=True):
                self._add(f"/world/terrain/{part}", sc.add_mesh_simple(
                    f"/world/terrain/{part}", v, f, color=rgb, flat_shading=part == "sides",
                    cast_shadow=False, receive_shadow=False))
            m, d = src.model, src.data
            for g in range(m.ngeom):
                name = m.geom(g).name
                if m.geom_bodyid[g] != 0 or not name.startswith("patch"):
                    continue
                mesh = geom_mesh_world(m, d, g)
                if mesh is None:
                    continue
                rgb = tuple(int(c) for c in np.round(geom_rgba(m, g)[:3] * 255))
                self._add(f"/world/terrain/{name}", sc.add_mesh_simple(
                    f"/world/terrain/{name}", mesh[0], mesh[1], color=rgb, cast_shadow=False,
                    receive_shadow=False))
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
        g = m.geom("payload_plank").id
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
            offset = (-float(frame.payload_pos[0]), -float(frame.payload_pos[1]), 0.0) \
                if self.follow else (0.0, 0.0, 0.0)
            if offset != self._world_offset:
                self._world.position = offset
                self._world_offset = offset
        self.frames += 1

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


class Charts:
    """Three uPlot charts over a rolling window: consensus error |x_i - x0| [m],
    transmissions per robot, and eta_i of the dynamic trigger (hidden for the other rules,
    which have no eta).

    Args:
        gui: viser's GuiApi (``server.gui``).
        n: robots N.
        data: the first samples (as :meth:`update` takes them). A chart must not start
            empty: viser's client (1.1) never draws a uPlot created without data.
    """

    def __init__(self, gui, n: int, data: dict):
        self.n = n
        self.updates = 0
        self._version = data.get("version")
        series = ({"label": "t [s]"},) + tuple(
            {"label": f"r{i}", "stroke": PALETTE[i % len(PALETTE)], "width": 1.5}
            for i in range(n))
        common = {"scales": {"x": {"time": False}}, "aspect": 1.7,
                  "legend": {"show": n <= 10}}
        first = self._columns(data)
        self.err = gui.add_uplot(first["err"], series, title="consensus error |x_i - x0| [m]",
                                 **common)
        self.tx = gui.add_uplot(first["counts"], series, title="transmissions per robot",
                                **common)
        eta_opts = dict(common, scales={"x": {"time": False}, "y": {"distr": 3, "log": 10}})
        self.eta = gui.add_uplot(first["eta"], series,
                                 title="eta_i of the dynamic trigger (log scale)",
                                 visible=first["has_eta"], **eta_opts)

    def _columns(self, data: dict) -> dict:
        t = np.asarray(data["t"], float)
        if len(t) == 0:  # never send an empty chart (see the class docstring)
            t = np.zeros(1)
            data = {k: np.zeros((1, self.n)) for k in ("err", "counts", "eta")}
        out = {}
        for key in ("err", "counts", "eta"):
            y = np.asarray(data[key], float)
            out[key] = (t,) + tuple(y[:, i] for i in range(self.n))
        eta = np.asarray(data["eta"], float)
        out["has_eta"] = bool(np.any(np.isfinite(eta)))
        return out

    def update(self, data: dict) -> bool:
        """Send new chart data (``t`` (K,), ``err``/``counts``/``eta`` (K, N)); False when
        nothing changed since the last call."""
        if data.get("version") == self._version:
            return False
        self._version = data.get("version")
        cols = self._columns(data)
        self.err.data = cols["err"]
        self.tx.data = cols["counts"]
        if cols["has_eta"]:
            self.eta.data = cols["eta"]
        if self.eta.visible != cols["has_eta"]:
            self.eta.visible = cols["has_eta"]
        self.updates += 1
        return True


class Controls:
    """The GUI panel: status, run controls, disturbance, display (and replay) controls."""

    def __init__(self, viewer: Viewer):
        self.v = viewer
        gui = viewer.server.gui
        src = viewer.session
        live = src.mode == "live"
        gui.configure_theme(control_width="large", show_share_button=False, dark_mode=False,
                            brand_color=(60, 110, 180))
        gui.main_panel.dock_right()  # the 3D view between the two docked panels
        gui.add_markdown(f"**detc view** · {src.name} · {src.n} robots"
                         + ("" if live else f" · {src.path.name}"))
        self.status = gui.add_markdown("starting…")
        self.warning = gui.add_markdown("")
        self._status_text = None
        self._warning_text = None
        with gui.add_folder("Run"):
            self.pause = gui.add_button("Pause", icon=None)
            self.pause.on_click(lambda _e: self._toggle_pause())
            speeds = dict(SPEEDS)
            label = next((k for k, x in speeds.items() if x == viewer.runner.speed), None)
            if label is None:  # a --speed that is not in the list
                label = f"{viewer.runner.speed:g}x"
                speeds = dict(sorted({**speeds, label: viewer.runner.speed}.items(),
                                     key=lambda kv: kv[1]))
            self._speeds = speeds
            self.speed = gui.add_dropdown("Speed", tuple(speeds), initial_value=label)
            self.speed.on_update(lambda _e: viewer.runner.set_speed(
                self._speeds[self.speed.value]))
            if live:
                self.seed = gui.add_number("Seed", initial_value=int(src.seed), step=1)
                self.reset = gui.add_button("Reset")
                self.reset.on_click(lambda _e: viewer.runner.submit(
                    src.reset, seed=int(self.seed.value)))
                from controllers.triggers import TRIGGER_NAMES

                self.trigger = gui.add_dropdown("Trigger", TRIGGER_NAMES,
                                                initial_value=src.trigger_name,
                                                hint="changing it restarts the run")
                self.trigger.on_update(lambda _e: viewer.runner.submit(
                    src.reset, seed=int(self.seed.value), trigger=self.trigger.value))
            else:
                self.time = gui.add_slider("Time [s]", min=0.0, max=max(src.duration, 1e-3),
                                           step=src.ctrl_dt, initial_value=0.0)
                self.time.on_update(self._on_seek)
        if live:
            with gui.add_folder("Disturbance"):
                a_max = max(100.0, 4 * src.amplitude)
                self.amplitude = gui.add_slider("Push amplitude [N]", min=0.0, max=a_max,
                                                step=1.0, initial_value=float(round(src.amplitude)))
                self.amplitude.on_update(lambda _e: viewer.runner.submit(
                    src.set_push, amplitude=float(self.amplitude.value)))
                self.frequency = gui.add_slider("Push frequency [rad/s]", min=0.0,
                                                max=max(6.0, 2 * src.frequency), step=0.1,
                                                initial_value=float(round(src.frequency, 1)))
                self.frequency.on_update(lambda _e: viewer.runner.submit(
                    src.set_push, frequency=float(self.frequency.value)))
                self.compensate = gui.add_checkbox("Compensation (-E1 dhat)",
                                                   initial_value=bool(src.compensate))
                self.compensate.on_update(lambda _e: viewer.runner.submit(
                    src.set_compensation, bool(self.compensate.value)))
        with gui.add_folder("Display"):
            self.follow = gui.add_checkbox("Camera follows the payload", initial_value=True,
                                           hint="off: the view stays on the world origin")
            self.follow.on_update(lambda _e: setattr(viewer.scene, "follow",
                                                     bool(self.follow.value)))
            self.arrows = gui.add_checkbox("Disturbance arrows", initial_value=True,
                                           hint="red: true, blue: estimated")
            self.arrows.on_update(lambda _e: setattr(viewer.scene, "show_arrows",
                                                     bool(self.arrows.value)))
            self.arrow_scale = gui.add_slider("Arrow scale [m per m/s]", min=0.2, max=5.0,
                                              step=0.1,
                                              initial_value=float(viewer.scene.arrow_scale))
            self.arrow_scale.on_update(lambda _e: setattr(viewer.scene, "arrow_scale",
                                                          float(self.arrow_scale.value)))
        self.panel = gui.add_panel()
        with self.panel.add_tab(f"Charts (last {src.chart_window:g} s)"):
            self.charts = Charts(gui, src.n, src.chart_data())
        self.panel.dock_left()
        self.panel.set_width(400)

    def _toggle_pause(self) -> None:
        r, src = self.v.runner, self.v.session
        paused = not r.paused
        if not paused and src.mode == "replay" and not src.can_step():
            r.submit(src.seek, 0.0)  # resuming a finished replay plays it again
        r.set_paused(paused)
        self.pause.label = "Resume" if paused else "Pause"

    def _on_seek(self, event) -> None:
        if getattr(event, "client", None) is None:  # our own update from playback
            return
        self.v.runner.submit(self.v.session.seek, float(self.time.value))

    def refresh(self, frame: Frame | None) -> None:
        """Update the status and warning texts (and the replay time slider)."""
        r, v = self.v.runner, self.v
        if frame is None:
            return
        total = int(np.sum(frame.counts))
        per = " ".join(str(int(c)) for c in frame.counts)
        speed = "max" if not math.isfinite(r.speed) else f"{r.speed:g}x"
        finished = v.session.mode == "replay" and not v.session.can_step()
        state = ("paused" if r.paused else "stopped" if frame.status
                 else "finished" if finished else "running")
        trig = getattr(v.session, "trigger_name", "")
        fps = f" · viewer {v.fps:.0f} fps" if state == "running" else ""
        text = (f"**t = {frame.t:.2f} s** · {state} · real-time factor **{r.rtf:.2f}** "
                f"(target {speed})  \n"
                f"transmissions **{total}** ({per}) · trigger {trig}{fps}")
        warn = []
        if frame.status:
            warn.append(f"⛔ **The run stopped**: {frame.status}. Press *Reset* to start again.")
        if r.error:
            warn.append(f"⚠️ {r.error}")
        if r.behind and not r.paused:
            warn.append(f"⚠️ **This machine cannot keep up**: {r.rtf:.2f}x instead of "
                        f"{speed}; the simulation runs slower than requested.")
        if finished:
            warn.append("End of the replay: *Pause* then *Resume* plays it again.")
        wtext = "  \n".join(warn)
        if text != self._status_text:
            self.status.content = text
            self._status_text = text
        if wtext != self._warning_text:
            self.warning.content = wtext
            self._warning_text = wtext
        if v.session.mode == "replay":
            self.time.value = round(frame.t, 6)


class Viewer:
    """The live (or replay) viewer: server, simulation thread, render thread.

    Args:
        session: SimSession or ReplaySession.
        server: an existing viser server (tests pass a fake); None starts one on host:port.
        host, port: where to serve (default 127.0.0.1:8080).
        fps: scene updates per second, <= 30.
        chart_hz: chart and status updates per second.
        speed: initial playback speed (sim s per wall s; math.inf = as fast as possible).
        paused: start paused.
        idle_when_unwatched: send no scene updates while no browser is connected.
    """

    def __init__(self, session, server=None, host: str = "127.0.0.1", port: int = 8080,
                 fps: float = 30.0, chart_hz: float = 4.0, speed: float = 1.0,
                 paused: bool = False, idle_when_unwatched: bool = True):
        if not (0 < fps <= 30):
            raise ValueError(f"fps must be in (0, 30], got {fps}")
        if server is None:
            import viser

            server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server = server
        self.host, self.port = host, port
        self.session = session
        self.fps_target, self.chart_hz = float(fps), float(chart_hz)
        self.idle_when_unwatched = idle_when_unwatched
        self.fps = 0.0
        self.runner = SimRunner(session, speed=speed, paused=paused)
        self.runner.publish()
        self.scene = SceneSync(server, session)
        self.scene.rebuild(session.generation)
        self.controls = Controls(self)
        self.charts = self.controls.charts
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_seq = None
        self._next_chart = 0.0
        self._fps_t0, self._fps_n = time.perf_counter(), 0

    @property
    def url(self) -> str:
        """The page's address (viser moves to a free port when the one asked is taken)."""
        get_port = getattr(self.server, "get_port", None)
        return f"http://{self.host}:{get_port() if get_port else self.port}"

    def watched(self) -> bool:
        """True when at least one browser is connected (always True if not idling)."""
        if not self.idle_when_unwatched:
            return True
        return len(self.server.get_clients()) > 0

    def render_once(self, now: float | None = None) -> bool:
        """One render tick: push the latest frame if it is new, the charts and status when
        due. Returns True when a scene update was sent."""
        now = time.perf_counter() if now is None else now
        frame = self.runner.frame
        sent = False
        if frame is None or not self.watched():
            return False
        if frame.seq != self._last_seq or frame.generation != self.scene.generation:
            self.scene.update(frame)
            self._last_seq = frame.seq
            self._fps_n += 1
            sent = True
        if now - self._fps_t0 >= 1.0:
            self.fps = self._fps_n / (now - self._fps_t0)
            self._fps_t0, self._fps_n = now, 0
        if now >= self._next_chart:
            self._next_chart = now + 1.0 / self.chart_hz
            self.charts.update(self.session.chart_data())
            self.controls.refresh(frame)
        return sent

    def _render_loop(self) -> None:
        period = 1.0 / self.fps_target
        nxt = time.perf_counter()
        while not self._stop.is_set():
            self.runner.request_frame()
            try:
                self.render_once()
            except Exception:  # noqa: BLE001 - keep serving; the error is printed
                import traceback

                traceback.print_exc()
            nxt += period
            now = time.perf_counter()
            if nxt < now - period:  # fell behind: do not try to catch up in a burst
                nxt = now
            self._stop.wait(max(0.0, nxt - now))

    def start(self) -> None:
        """Start the simulation and render threads (returns at once)."""
        self.runner.start()
        if self._thread is None:
            self._thread = threading.Thread(target=self._render_loop, name="detc-render",
                                            daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop both threads and the server (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.runner.stop()
        with contextlib.suppress(Exception):
            self.server.stop()

    def run(self, duration: float | None = None) -> None:
        """Serve until Ctrl-C (or for ``duration`` seconds), then stop cleanly."""
        self.start()
        print(f"detc view: {self.session.name} at {self.url}  (Ctrl-C to stop)", flush=True)
        t_end = None if duration is None else time.monotonic() + duration
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            print("stopping…", flush=True)
        finally:
            self.stop()
