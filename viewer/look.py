"""The video's look, read from the compiled MuJoCo model, for the live view.

The video (robots.video) renders what models.scene put in the model: the soil texture of the
``ground`` material, a low ``sun`` light and a dim headlight, the patches' materials, and the
``follow`` camera of :data:`models.cameras.CAMERAS`. The functions here read the same values
from the model, so the browser shows the same scene without a second copy of any colour.

Ground colour
    The soil texture is a flat colour with random darker grains, about 1.6 cm a texel. The
    heightfield's grid is 0.2 m, so per-vertex samples of the texture would be noise, not
    grain; at the distance a camera sees it, the grain reads as the texture's mean colour,
    which is what the terrain mesh gets. Its brightness then follows the slope under the
    sun, as in the video.
"""

from __future__ import annotations

import math

import numpy as np

from models import robot_prefix
from models.cameras import CAMERAS, DEFAULT_CAMERA
from models.scene import PAYLOAD_PLANK
from robots.video import TrackingCamera

#: Browser light intensities standing in for MuJoCo's sun (diffuse 1) and headlight
#: (ambient 0.3, diffuse 0.08). three.js lights in linear colour and shows sRGB, MuJoCo
#: shows its sums as they are, so equal numbers would not look equal: these were matched by
#: eye against frames of the video (flat ground as bright, slopes towards the sun lighter).
SUN_INTENSITY = 1.9
AMBIENT_INTENSITY = 0.06
#: Width / height of the video's frame, and of the page's 3D view between its two docked
#: panels (about 0.6 at 1280 x 800, 1.0 at 1920 x 1080): the camera backs off by their
#: ratio so that the team fills the view's width as it fills the video's.
VIDEO_ASPECT = 4 / 3
PAGE_ASPECT = 0.75


def texture_mean_rgb(model, material: str = "ground") -> np.ndarray:
    """(3,) uint8: the mean colour of a material's texture times the material's colour (the
    material's own colour when it has no texture)."""
    mat = model.material(material).id
    rgba = np.asarray(model.mat_rgba[mat], float)
    tex = int(np.max(model.mat_texid[mat]))
    rgb = np.ones(3)
    if tex >= 0:
        h, w, c = (int(model.tex_height[tex]), int(model.tex_width[tex]),
                   int(model.tex_nchannel[tex]))
        a = int(model.tex_adr[tex])
        pix = np.asarray(model.tex_data[a:a + h * w * c], float).reshape(-1, c)
        rgb = pix[:, :3].mean(axis=0) / 255.0
    return np.round(np.clip(rgb * rgba[:3], 0, 1) * 255).astype(np.uint8)


def sun(model, name: str = "sun") -> tuple[np.ndarray, tuple[int, int, int]]:
    """The model's directional light: (3,) unit direction it shines along, and its diffuse
    colour as 0-255 ints."""
    light = model.light(name).id
    d = np.asarray(model.light_dir[light], float)
    rgb = np.round(np.clip(model.light_diffuse[light], 0, 1) * 255).astype(int)
    return d / np.linalg.norm(d), tuple(int(c) for c in rgb)


def chassis_ids(model, n: int) -> np.ndarray:
    """(n,) body ids of the robots' chassis (``robot{i}_chassis``), which the video's
    camera follows."""
    return np.array([model.body(robot_prefix(i) + "chassis").id for i in range(n)], int)


def sky_gradient(model, name: str = "sky", rows: int = 64) -> np.ndarray:
    """(rows, 2, 3) uint8 background image: the sky texture's darkest colour at the top
    fading to its lightest at the bottom (the horizon of a low camera), as the video's
    gradient skybox looks from the follow camera."""
    tex = model.texture(name).id
    h, w, c = (int(model.tex_height[tex]), int(model.tex_width[tex]),
               int(model.tex_nchannel[tex]))
    a = int(model.tex_adr[tex])
    pix = np.asarray(model.tex_data[a:a + h * w * c], float).reshape(-1, c)[:, :3]
    lum = pix @ np.array([0.2126, 0.7152, 0.0722])
    top, horizon = pix[np.argmin(lum)], pix[np.argmax(lum)]
    s = np.linspace(0.0, 1.0, rows)[:, None]
    img = np.round(top + s * (horizon - top)).astype(np.uint8)
    return np.repeat(img[:, None, :], 2, axis=1)


def follow_camera(model, data, n: int, view: str = DEFAULT_CAMERA, aspect: float = PAGE_ASPECT
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """Where the video's tracking camera ``view`` would stand at the state in ``data``.

    The video's camera without smoothing (:meth:`robots.video.TrackingCamera.target`): it
    looks at the chassis' centroid from ``azimuth``/``elevation`` [deg] at ``base_distance +
    spread_gain * spread`` [m], that distance times ``VIDEO_ASPECT / aspect`` when the
    view is narrower than the video (``aspect``: its width / height).

    Returns:
        position (3,) and look-at point (3,) [m], both relative to the payload's x, y (the
        viewer's scene origin while following it), and the vertical field of view [rad].
    """
    cam = CAMERAS[view]
    c, dist = TrackingCamera(chassis_ids(model, n), **cam).target(data)
    dist *= max(1.0, VIDEO_ASPECT / float(aspect))
    az, el = math.radians(cam["azimuth"]), math.radians(cam["elevation"])
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                        math.sin(el)])
    payload = data.xpos[model.body(PAYLOAD_PLANK).id]
    look = c - np.array([payload[0], payload[1], 0.0])
    return look - dist * forward, look, math.radians(float(model.vis.global_.fovy))
