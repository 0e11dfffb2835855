"""Scalar scores of a linear-plant trajectory, shared by the paper job and the sweeps."""

from __future__ import annotations

import numpy as np

from controllers.sim.continuous import Trajectory


def _finite_or_none(v: float):
    return None if not np.isfinite(v) else float(v)


def rms(a: np.ndarray, axis=None) -> np.ndarray:
    """Root mean square over ``axis`` (all by default)."""
    return np.sqrt(np.mean(np.square(a), axis=axis))


def deviation(traj: Trajectory, reference: Trajectory) -> float:
    """RMS over time and agents of ``|x_i - x_i^ref|``: what saving messages costs.

    ``reference`` is the run with continuous communication from the same initial state.
    """
    return float(rms(np.linalg.norm(traj.x - reference.x, axis=-1)))


def trajectory_metrics(traj: Trajectory, reference: Trajectory | None = None) -> dict:
    """Per-agent counts and the error scores of the issue's summary.json.

    ``final_*`` errors are the max over agents of the Euclidean norm at the final time
    (the absolute value for the paper's scalar agents); ``rms_consensus_error`` is over
    agents and the whole run.
    """
    counts = traj.counts
    mins = traj.min_inter_event_times()
    duration = float(traj.t[-1] - traj.t[0]) if len(traj.t) > 1 else 0.0
    out = {
        "continuous_communication": traj.mechanism == "continuous",
        "per_agent": [
            {
                "follower": i + 1,
                "transmissions": None if traj.mechanism == "continuous" else int(counts[i]),
                "min_inter_event_time": _finite_or_none(mins[i]),
            }
            for i in range(len(counts))
        ],
        "total_transmissions": None if traj.mechanism == "continuous" else int(counts.sum()),
        "transmissions_per_agent_per_second": (
            None if traj.mechanism == "continuous" or duration == 0
            else float(counts.sum() / len(counts) / duration)
        ),
        "final_consensus_error": float(np.linalg.norm(traj.consensus_error[-1], axis=-1).max()),
        "final_state_estimation_error": float(
            np.linalg.norm(traj.state_error[-1], axis=-1).max()),
        "final_disturbance_estimation_error": float(
            np.linalg.norm(traj.disturbance_error[-1], axis=-1).max()),
        "rms_consensus_error": float(rms(np.linalg.norm(traj.consensus_error, axis=-1))),
        "integration": {k: v for k, v in traj.stats.items() if k != "wall_s"},
        "wall_time_s": float(traj.stats.get("wall_s", np.nan)),
    }
    if reference is not None:
        out["deviation_from_continuous"] = deviation(traj, reference)
    return out
