"""The adaptive observer (3.4)-(3.5) of each follower's state and disturbance
(`adaptive.py`) and its gains by pole placement in closed form (`design.py`)."""
