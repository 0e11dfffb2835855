"""The agent model: the follower system (3.2)-(3.3) and its shape checks (`system.py`), the
coupling gains `k_i(t)` (`gains.py`) and the leader (3.1) (`leader.py`)."""
