"""The transport job: robots + agents + network, run headless, with logs, figures and video.

``run_transport`` builds the MuJoCo plant from a robot scenario, wraps the paper's agents
(observer, trigger, network, law) around it with :class:`controllers.loop.SampledLoop`, and
steps it for ``seconds``. It writes, to the output folder:

* ``summary.json``: per robot ``transmissions``, ``min_inter_event_time``,
  ``rms_consensus_error``, ``rms_disturbance_estimation_error`` (against the ground truth the
  plant measures, ``p' - (A x + u)``); ``payload``: ``delivered``, ``max_tilt_deg``,
  ``final_distance_to_goal_m``; the scenario, the seed, and ``stopped`` when the run ended early;
* ``log.npz``: the time series, with ``qpos``/``qvel`` (the full MuJoCo state at the end of
  each control period); ``consensus_error.png``, ``disturbance.png``, ``eta.png``,
  ``triggers.png``;
* ``video.mp4`` and ``preview.png`` unless ``video=False`` (see robots.run_video).

A run that diverges (non-finite state, a robot on its back, the payload on the ground) stops
with a message that says what happened and when; the logs and the summary so far are still
written, and :class:`RunStopped` is raised after writing them.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from controllers.consensus import ConsensusLaw
from controllers.errors import SimulationDiverged
from controllers.loop import Leader, SampledLoop, stack_records
from controllers.observer import Observer
from scenarios import json_safe

from .scenario import TransportScenario

FLASH_SECONDS = 0.15
DELIVERED_TOLERANCE_M = 0.3


def trigger_parameters(trigger) -> dict:
    """The parameters a trigger object actually runs with (JSON-ready)."""
    from controllers.triggers import trigger_params

    out = {}
    for k in trigger_params(trigger.name):
        v = getattr(trigger, k)
        out[k] = v.tolist() if isinstance(v, np.ndarray) else v
    return out


class RunStopped(RuntimeError):
    """The run ended early; ``summary`` holds what was written."""

    def __init__(self, message: str, summary: dict):
        super().__init__(message)
        self.summary = summary


def build(sc: TransportScenario, trigger: str | None = None):
    """The plant and the loop of a scenario (no run)."""
    from .plant import RobotPlant

    plant = RobotPlant(sc.plant_config)
    y0 = plant.measure()
    n = sc.n
    obs = Observer(sc.system, sc.observer, y0[:, :2], np.zeros((n, 4)), sc.Dhat0)
    # the leader starts where the payload is (plus an optional offset, to watch convergence)
    leader = Leader(sc.system.A, np.asarray(sc.plant_config.scene.start, float)
                    - np.asarray(sc.plant_config.scene.goal, float) + sc.leader_offset)
    law = ConsensusLaw(sc.system, sc.graph, sc.coupling, sc.compensate, sc.compensation_limit)
    loop = SampledLoop(plant, obs, sc.trigger(trigger), law, leader, sc.ctrl_dt,
                       observer_substeps=sc.observer_substeps)
    return plant, loop


class Log:
    """Per-step records of a transport run, stacked on demand."""

    def __init__(self):
        self.rows: list[dict] = []

    def append(self, rec: dict, plant, x_true: np.ndarray, positions: np.ndarray) -> None:
        """One control period: ``rec`` from ``loop.step()``, ``x_true``/``positions`` taken
        before that step (at ``rec["t"]``); ``d_true`` is the average over the period that
        starts there; wheel and payload quantities are read at its end."""
        row = {k: rec[k] for k in ("t", "xhat", "dhat", "held", "u", "x0", "fire",
                                   "trigger_state", "y")}
        row["x_true"] = x_true
        row["d_true"] = plant.ground_truth_disturbance()
        row["slip_ratio"] = plant.slip_ratio()
        row["wheel_friction"] = plant.wheel_friction()
        row["payload_xy"] = plant.payload_xy()
        row["payload_tilt_deg"] = plant.payload_tilt_deg()
        row["positions"] = positions
        row["saturated"] = plant.saturated.copy()
        row["qpos"] = plant.data.qpos.copy()  # the full MuJoCo state at the period's end
        row["qvel"] = plant.data.qvel.copy()
        self.rows.append(row)

    def arrays(self) -> dict[str, np.ndarray]:
        return stack_records(self.rows)


def summarize(sc: TransportScenario, arr: dict, loop: SampledLoop, plant, stopped,
              wall: float, trigger_name: str) -> dict:
    """The run's summary (see the module docstring)."""
    n = sc.n
    robots = []
    if arr:
        e = np.linalg.norm(arr["x_true"] - arr["x0"][:, None, :], axis=-1)  # (K, N)
        dhat_xy = arr["dhat"][:, :, :2]
        # the estimate at step k is used over [t_k, t_k+1]; d_true is that interval's average
        de = np.linalg.norm(dhat_xy - arr["d_true"], axis=-1)
        rms_e = np.sqrt(np.mean(e**2, axis=0))
        rms_de = np.sqrt(np.mean(de**2, axis=0))
        final_e = e[-1]
    else:
        rms_e = rms_de = final_e = np.full(n, np.nan)
    mins = loop.network.min_inter_event_times()
    zeno = loop.zeno_suspects()
    duration = loop.t
    for i in range(n):
        robots.append({
            "robot": i,
            "transmissions": int(loop.network.counts[i]),
            "transmissions_per_second": float(loop.network.counts[i] / duration) if duration
            else None,
            "min_inter_event_time": None if not np.isfinite(mins[i]) else float(mins[i]),
            "zeno_suspect": bool(zeno[i]),
            "rms_consensus_error": float(rms_e[i]),
            "final_consensus_error": float(final_e[i]),
            "rms_disturbance_estimation_error": float(rms_de[i]),
        })
    dist = float(plant.payload_goal_distance())
    tilt = float(np.max(arr["payload_tilt_deg"])) if arr else float(plant.payload_tilt_deg())
    return {
        "scenario": sc.name,
        "source": sc.raw.get("_source"),
        "seed": sc.seed,
        "trigger": trigger_name,
        "trigger_parameters": trigger_parameters(loop.trigger),
        "compensation": sc.compensate,
        "robots_n": n,
        "seconds_requested": sc.seconds,
        "seconds_simulated": float(duration),
        "ctrl_dt": sc.ctrl_dt,
        "sim_dt": sc.plant_config.scene.sim_dt,
        "stopped": stopped,
        "robots": robots,
        "payload": {
            "delivered": bool(stopped is None and dist <= DELIVERED_TOLERANCE_M),
            "max_tilt_deg": tilt,
            "final_distance_to_goal_m": dist,
            "delivery_tolerance_m": DELIVERED_TOLERANCE_M,
        },
        "team": {
            "transmissions_total": int(loop.network.counts.sum()),
            "transmissions_per_robot_per_second": float(loop.network.counts.sum() / n / duration)
            if duration else None,
            "rms_consensus_error": float(np.sqrt(np.mean(np.square(rms_e)))),
            "rms_disturbance_estimation_error": float(np.sqrt(np.mean(np.square(rms_de)))),
            "max_slip_ratio": float(np.max(np.abs(arr["slip_ratio"]))) if arr else None,
        },
        "wall_time_s": wall,
        "real_time_factor": float(duration / wall) if wall > 0 else None,
    }


def run_transport(sc: TransportScenario, out: Path | str, trigger: str | None = None,
                  video: bool = True, progress: bool = True, figures: bool = True,
                  log=print) -> dict:
    """Run a robot scenario headless and write its outputs; returns the summary.

    ``figures=False`` skips the PNGs (sweeps run thousands of these and want only numbers).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trigger = sc.mechanism if trigger is None else trigger
    wall0 = time.perf_counter()
    plant, loop = build(sc, trigger)
    n_steps = int(round(sc.seconds / sc.ctrl_dt))
    writer = None
    if video:
        from .run_video import TransportVideo

        writer = TransportVideo(out, sc, plant, loop.network, trigger)
    rec_log = Log()
    stopped = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=f"{sc.name} ({trigger})", leave=False)
    try:
        for _ in range(n_steps):
            x_true, positions = plant.true_state(), plant.positions()
            try:
                rec = loop.step()
            except SimulationDiverged as exc:
                stopped = f"{exc}"
                break
            rec_log.append(rec, plant, x_true, positions)
            msg = plant.status()
            if msg is not None:
                stopped = f"t = {loop.t:.2f} s: {msg}"
                break
            if writer is not None:
                writer.step(rec, x_true, loop.t)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - wall0
    arr = rec_log.arrays()
    ev_t = np.concatenate([np.asarray(e, float) for e in loop.network.instants])
    ev_i = np.concatenate([np.full(len(e), i) for i, e in enumerate(loop.network.instants)])
    np.savez_compressed(out / "log.npz", **arr, event_times=ev_t, event_robot=ev_i,
                        slots=plant.slots, goal=plant.goal)
    summary = summarize(sc, arr, loop, plant, stopped, wall, trigger)
    with open(out / "summary.json", "w") as fh:
        json.dump(json_safe(summary), fh, indent=2, allow_nan=False)
    if arr and figures:
        from .figures import save_run_figures

        save_run_figures(arr, loop.network.instants, out)
    if stopped is not None:
        import sys

        print(f"error: the run stopped: {stopped} (logs and summary so far are in {out})",
              file=sys.stderr)
        raise RunStopped(stopped, summary)
    return summary
