"""How a robot run is shown, the same in the video (robots/run_video.py) and the live view
(viewer/scene.py): the colour of a robot that broadcasts, how long it stays lit, and the
labels of the ground patches."""

from __future__ import annotations

import numpy as np

#: RGBA of a deck whose robot broadcast this step (see robots.plant.RobotPlant.set_flash).
FLASH_RGBA = np.array([1.0, 0.85, 0.1, 1.0])
#: How long a robot is shown lit after it broadcasts, in the video and the viewer [s].
FLASH_SECONDS = 0.15


def patch_labels(patches) -> list[tuple[str, tuple[float, float]]]:
    """(text, (x, y)) labels of the ground patches (:class:`models.Patch`): kind and
    friction, at the centre."""
    return [(f"{p.kind}  mu = {p.friction:g}", tuple(p.center)) for p in patches]
