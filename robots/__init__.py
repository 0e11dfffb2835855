"""MuJoCo at run time: the robots' drive, sensors and disturbances, the plant adapter the
control loop talks to, and headless video.

Public API::

    from robots import RobotPlant, PlantConfig, DriveConfig, PushConfig, SensorNoise
    from robots.video import VideoWriter, choose_gl_backend

robots.video is not imported here: it picks the OpenGL backend, which only rendering needs.
"""

from models.plant_config import DriveConfig, PlantConfig, PushConfig, SensorNoise, steps_per

from .disturbances import force_at
from .drive import DriveParams, wheel_speeds
from .plant import RobotPlant

__all__ = [
    "DriveConfig",
    "DriveParams",
    "PlantConfig",
    "PushConfig",
    "RobotPlant",
    "SensorNoise",
    "force_at",
    "steps_per",
    "wheel_speeds",
]
