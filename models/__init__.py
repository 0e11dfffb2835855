"""MJCF world of the carrier team: terrain, robot, payload and the scene builder.

Public API::

    from models import SceneConfig, TerrainConfig, Patch, default_slots
    from models import build_spec, build_model, to_xml, make_terrain

See models/config.py for the configuration and its validation, models/terrain.py for the
heightfield and friction map, models/scene.py for the assembly and element names.
"""

from .config import (
    PAYLOAD_XML,
    ROBOT_XML,
    PayloadGeometry,
    RobotGeometry,
    SceneConfig,
    default_slots,
    payload_geometry,
    robot_geometry,
)
from .scene import build_model, build_spec, make_terrain, robot_prefix, spawn_poses, to_xml
from .terrain import Obstacle, Patch, Terrain, TerrainConfig

__all__ = [
    "PAYLOAD_XML",
    "ROBOT_XML",
    "Obstacle",
    "Patch",
    "PayloadGeometry",
    "RobotGeometry",
    "SceneConfig",
    "Terrain",
    "TerrainConfig",
    "build_model",
    "build_spec",
    "default_slots",
    "make_terrain",
    "payload_geometry",
    "robot_geometry",
    "robot_prefix",
    "spawn_poses",
    "to_xml",
]
