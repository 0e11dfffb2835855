"""The named camera views of the videos and the live view (``--camera``, ``[video] camera``).

Numbers only: robots.video.TrackingCamera takes them as arguments, the scenario reader checks a
name against them.
"""

#: The tracking views of ``--camera`` / ``[video] camera`` (TrackingCamera arguments).
#: ``follow``: low three-quarter view from behind and right of the team, looking along the
#: route (+x) at what lies ahead (wheels, decks and payload all in view); ``side``: nearly
#: level with the team, square to the route; ``top``: plan view.
CAMERAS = {
    "follow": {"azimuth": 60.0, "elevation": -14.0, "base_distance": 1.6, "spread_gain": 2.0},
    "side": {"azimuth": 90.0, "elevation": -10.0, "base_distance": 1.6, "spread_gain": 2.0},
    "top": {"azimuth": 90.0, "elevation": -89.0, "base_distance": 3.6, "spread_gain": 2.6},
}

#: The view of a video that names none, and so robots.video.TrackingCamera's defaults.
DEFAULT_CAMERA = "follow"
