"""The leader-follower consensus law (3.15) with disturbance cancellation (`consensus.py`).
Its compiled twin is `controllers/kernels/law.py`."""
