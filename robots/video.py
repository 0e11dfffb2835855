"""Headless rendering to mp4: OpenGL backend choice, offscreen renderer, tracking camera.

Backend choice (:func:`choose_gl_backend`)
    ``MUJOCO_GL`` set by the user is always respected. Otherwise EGL, then OSMesa, are each
    probed in a short-lived subprocess (a failed EGL start can leave PyOpenGL unusable in
    the probing process, so it must not happen in ours); the first that renders is written
    to ``os.environ["MUJOCO_GL"]`` so later calls and child processes skip the probe.
    If neither works, ``RuntimeError`` says what to install.

Why this works after ``import mujoco``
    mujoco.Renderer binds its GL backend when mujoco is first imported, from MUJOCO_GL
    as it was then. This module does not use mujoco.Renderer: it creates the context from
    the chosen backend's own class (``mujoco.egl.GLContext`` / ``mujoco.osmesa.GLContext``)
    when a renderer is made, so the order of imports does not matter, as long as PyOpenGL
    has not already been loaded for another platform (then set ``MUJOCO_GL=egl`` before
    starting Python). Setting ``MUJOCO_GL=egl`` in the environment also skips the probe.

Speed (software rendering, Mesa llvmpipe on 2 cores)
    Shadows, reflections and multisampling are off and curved geoms are coarse (see
    models.scene). Tyres, hubs and every robot geom cost vertex work, so the frame rate
    falls with team size; ``detc bench transport`` measures
    it with and without the decor (robots.decor, robots.charts).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import mujoco
import numpy as np

from controllers.errors import BadValue, UnknownName
from models.cameras import CAMERAS, DEFAULT_CAMERA

BACKENDS = ("egl", "osmesa")
INSTALL_HINT = (
    "no headless OpenGL backend works. Install one: `apt-get install -y libegl1 "
    "libgl1-mesa-dri` (EGL, preferred) or `apt-get install -y libosmesa6` (OSMesa), "
    "or set MUJOCO_GL to a backend that works here (egl, osmesa, glfw with a display)"
)
_PROBE = (
    "import mujoco\n"
    "c = mujoco.GLContext(16, 16)\n"
    "c.make_current()\n"
    "m = mujoco.MjModel.from_xml_string('<mujoco/>')\n"
    "r = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)\n"
    "r.free()\n"
    "c.free()\n"
)


def _probe(backend: str, timeout: float = 60.0) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        res = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            timeout=timeout,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return res.returncode == 0


def choose_gl_backend() -> str:
    """The OpenGL backend to render with: $MUJOCO_GL if set, else the first of egl, osmesa
    that works (probed in a subprocess, then saved in $MUJOCO_GL).

    Raises:
        RuntimeError: no backend works; the message says what to install.
    """
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env:
        return env
    for backend in BACKENDS:
        if _probe(backend):
            os.environ["MUJOCO_GL"] = backend
            return backend
    raise RuntimeError(f"Cannot render headless: {INSTALL_HINT}")


def _context_class(backend: str):
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend in ("glfw", "glx", "1", "on", "true", "enable", "enabled"):
            from mujoco.glfw import GLContext
        else:
            raise BadValue(
                f"MUJOCO_GL={backend!r} is not a backend this module can use; "
                f"valid: egl, osmesa, glfw"
            )
    except ImportError as exc:
        raise RuntimeError(
            f"OpenGL backend {backend!r} failed to load ({exc}). If PyOpenGL was already "
            f"imported for another platform, set MUJOCO_GL={backend} before starting "
            f"Python; otherwise {INSTALL_HINT}"
        ) from exc
    return GLContext


class OffscreenRenderer:
    """Renders RGB frames of a model without a display.

    Args:
        model: the MjModel. Its offscreen buffer (``visual.global.offwidth/offheight``) must
            be at least width x height (models.scene sets it from SceneConfig).
        width, height: frame size [px].
        backend: GL backend; None -> :func:`choose_gl_backend`.
        extra_geoms: room in the scene for decor geoms beyond the model's own.
    """

    def __init__(self, model, width: int = 640, height: int = 480, backend: str | None = None,
                 extra_geoms: int = 64):
        offw, offh = model.vis.global_.offwidth, model.vis.global_.offheight
        if width > offw or height > offh:
            raise BadValue(
                f"frame {width}x{height} px exceeds the model's offscreen buffer "
                f"{offw}x{offh}; raise SceneConfig.render_width/render_height"
            )
        self.model = model
        self.width, self.height = int(width), int(height)
        self.backend = choose_gl_backend() if backend is None else backend
        self._gl = _context_class(self.backend)(self.width, self.height)
        self._gl.make_current()
        font = mujoco.mjtFontScale.mjFONTSCALE_100 if self.width < 960 else (
            mujoco.mjtFontScale.mjFONTSCALE_150)
        self._con = mujoco.MjrContext(model, font)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + int(extra_geoms))
        self.option = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        mujoco.mjv_defaultFreeCamera(model, self.camera)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        flags = self.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def render(self, data, overlay: str | None = None, decor=None,
               strip=None) -> np.ndarray:
        """Render data from :attr:`camera`. Returns (height, width, 3) uint8 (a new array).

        overlay: optional text drawn in the top-left corner (newlines allowed).
        decor: optional callable(scene) that adds geoms to the MjvScene after
            mjv_updateScene (see robots.decor).
        strip: optional (h, width, 3) uint8 image put over the bottom h rows of the frame
            (first row at the top, e.g. robots.charts.ChartStrip.draw()).
        """
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model,
            data,
            self.option,
            self._pert,
            self.camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self.scene,
        )
        if decor is not None:
            decor(self.scene)
        h = 0 if strip is None else strip.shape[0]
        if strip is not None and (strip.shape != (h, self.width, 3) or h >= self.height):
            raise BadValue(f"strip must be (h < {self.height}, {self.width}, 3), "
                             f"got {strip.shape}")
        # the scene fills the frame above the strip (no pixels shaded under it)
        view = mujoco.MjrRect(0, h, self.width, self.height - h) if h else self._rect
        mujoco.mjr_render(view, self.scene, self._con)
        if overlay:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._rect,
                overlay,
                "",
                self._con,
            )
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._con)
        frame = self._buf[::-1].copy()
        if h:
            frame[self.height - h:] = strip
        return frame

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._gl is not None:
            self._gl.make_current()
            self._con.free()
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()




class TrackingCamera:
    """A free camera that follows the centroid of some bodies, smoothed.

    The look-at point follows the centroid with a first-order lag of time constant ``tau``;
    the distance follows ``base_distance + spread_gain * spread`` (spread = largest body
    distance from the centroid) with the same lag, so the whole team stays in view.

    Args:
        body_ids: (K,) ids of the bodies to follow (e.g. the robots' chassis).
        azimuth, elevation: view direction [deg] (MuJoCo free-camera convention).
        base_distance: distance for a single body [m].
        spread_gain: extra distance per metre of team spread [-].
        tau: smoothing time constant [s]; 0 = no smoothing.

    The view's defaults are those of :data:`DEFAULT_CAMERA` in :data:`CAMERAS`.
    """

    def __init__(
        self,
        body_ids,
        azimuth: float = CAMERAS[DEFAULT_CAMERA]["azimuth"],
        elevation: float = CAMERAS[DEFAULT_CAMERA]["elevation"],
        base_distance: float = CAMERAS[DEFAULT_CAMERA]["base_distance"],
        spread_gain: float = CAMERAS[DEFAULT_CAMERA]["spread_gain"],
        tau: float = 0.5,
    ):
        self.body_ids = np.asarray(body_ids, dtype=int)
        if self.body_ids.size == 0:
            raise BadValue("TrackingCamera needs at least one body id to follow")
        self.azimuth, self.elevation = float(azimuth), float(elevation)
        self.base_distance, self.spread_gain = float(base_distance), float(spread_gain)
        if tau < 0:
            raise BadValue(f"tau must be >= 0 s, got {tau!r}")
        self.tau = float(tau)
        self._lookat = None
        self._dist = None
        self._t = None

    def target(self, data) -> tuple[np.ndarray, float]:
        """Where the camera heads at the state in ``data``, unsmoothed: the followed bodies'
        centroid (3,) [m] and ``base_distance + spread_gain * spread`` [m], ``spread`` the
        largest horizontal distance of a body from the centroid."""
        pos = data.xpos[self.body_ids]
        c = pos.mean(axis=0)
        spread = float(np.linalg.norm(pos[:, :2] - c[:2], axis=1).max())
        return c, self.base_distance + self.spread_gain * spread

    def update(self, camera, data) -> None:
        """Move ``camera`` (an MjvCamera) towards the bodies' current centroid."""
        c, dist = self.target(data)
        if self._lookat is None or self.tau == 0:
            self._lookat, self._dist = c, dist
        else:
            a = 1.0 - math.exp(-max(data.time - self._t, 0.0) / self.tau)
            self._lookat = self._lookat + a * (c - self._lookat)
            self._dist = self._dist + a * (dist - self._dist)
        self._t = data.time
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self._lookat
        camera.distance = self._dist
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation


class VideoWriter:
    """Writes an mp4 (H.264, yuv420p) of a simulation, one :meth:`add_frame` per frame.

    Use as a context manager (or call :meth:`close`)::

        with VideoWriter("run.mp4", plant.model, fps=30,
                         track_body_ids=plant.chassis_ids) as video:
            for k in range(steps):
                ...
                if k % every == 0:
                    video.add_frame(plant.data, overlay=f"t = {plant.time:.1f} s")

    Args:
        path: output file (.mp4).
        model: the MjModel.
        fps: frames per second of the video (> 0); the caller decides which sim times to
            render (e.g. every 1/fps s of sim time for real-time playback).
        width, height: frame size [px].
        track_body_ids: bodies the camera follows (:class:`TrackingCamera`); None -> a
            fixed free camera framing the model.
        camera: a view of :data:`CAMERAS` for the tracking camera (None:
            :data:`DEFAULT_CAMERA`); camera_kwargs override single arguments (azimuth,
            elevation...).
        extra_geoms: room for decor geoms (:class:`OffscreenRenderer`).
        preset: x264 speed preset (``ultrafast``: the encoder shares 2 cores with the
            renderer; it took ~40 % of the run's wall time at ``veryfast``, for a 3x smaller file).
        backend: GL backend; None -> :func:`choose_gl_backend`.
    """

    def __init__(
        self,
        path,
        model,
        *,
        fps: float = 30.0,
        width: int = 640,
        height: int = 480,
        track_body_ids=None,
        camera: str | None = None,
        camera_kwargs: dict | None = None,
        preset: str = "ultrafast",
        backend: str | None = None,
        extra_geoms: int = 64,
    ):
        import imageio.v2 as imageio

        if not (fps > 0):
            raise BadValue(f"fps must be > 0, got {fps!r}")
        if width % 2 or height % 2:
            raise BadValue(f"width and height must be even for yuv420p, got {width}x{height}")
        self.path = str(path)
        self.fps = float(fps)
        if camera is not None and camera not in CAMERAS:
            raise UnknownName(f"unknown camera {camera!r}; valid: {', '.join(CAMERAS)}")
        self.renderer = OffscreenRenderer(model, width, height, backend, extra_geoms)
        view = {**CAMERAS[DEFAULT_CAMERA if camera is None else camera], **(camera_kwargs or {})}
        self.tracker = (
            None if track_body_ids is None else TrackingCamera(track_body_ids, **view)
        )
        self._writer = imageio.get_writer(
            self.path,
            fps=self.fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-preset", preset, "-crf", "23"],
        )
        self.n_frames = 0

    @property
    def camera(self):
        """The MjvCamera (adjust it freely when not tracking)."""
        return self.renderer.camera

    def add_frame(self, data, overlay: str | None = None, **render_kwargs) -> np.ndarray:
        """Render data, append it to the video and return the frame (H, W, 3) uint8.

        render_kwargs: decor, strip of :meth:`OffscreenRenderer.render`."""
        if self._writer is None:
            raise RuntimeError(f"VideoWriter for {self.path} is closed")
        if self.tracker is not None:
            self.tracker.update(self.renderer.camera, data)
        frame = self.renderer.render(data, overlay, **render_kwargs)
        self._writer.append_data(frame)
        self.n_frames += 1
        return frame

    def close(self) -> None:
        """Finish the file and free the renderer (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
