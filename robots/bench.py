"""``detc bench transport``: the closed loop against bare physics, rendering, memory.

For N = 4, 8, 16, 32, 64 robots the same scene is stepped twice in one process: the full
closed loop (sensors, observer, trigger, network, law, drive, pushes, friction map) at the
default rates, and bare ``mj_step`` replaying exactly the inputs the loop wrote, from the
same state; the ratio of their physics-step throughputs is the controller's cost. Then the
software renderer's frame rate at 640x480, and the peak memory of a 20 s ``transport`` run
with video in a subprocess.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time

import mujoco

from .run import build
from .scenario import load_transport


def _closed_then_replayed(sc) -> tuple[float, float]:
    """Physics steps per second of the closed loop, and of bare ``mj_step`` replaying it.

    The closed loop runs first and records, per control period, everything it wrote into
    MuJoCo (wheel commands, push forces, wheel frictions); then the plant is reset and the
    same inputs are replayed with bare ``mj_step`` from the same state, so both do the same
    physics (same contacts) and the difference is the cost of our control stack.
    """
    plant, loop = build(sc)
    m, d = plant.model, plant.data
    k = int(round(loop.ctrl_dt / plant.sim_dt))
    n = int(round(sc.seconds / loop.ctrl_dt))
    ctrl, xfrc, fric = [], [], []
    spent = 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        loop.step()
        spent += time.perf_counter() - t0
        ctrl.append(d.ctrl.copy())  # the copies for the replay are not timed
        xfrc.append(d.xfrc_applied.copy())
        fric.append(m.geom_friction.copy())
    closed = n * k / spent
    plant.reset()
    t0 = time.perf_counter()
    for i in range(n):
        d.ctrl[:] = ctrl[i]
        d.xfrc_applied[:] = xfrc[i]
        m.geom_friction[:] = fric[i]
        mujoco.mj_step(m, d, nstep=k)
    bare = n * k / (time.perf_counter() - t0)
    return closed, bare


def bench_transport(sizes=(4, 8, 16, 32, 64), seconds: float = 4.0, log=print) -> dict:
    out = {"sizes": {}}
    log(f"{'N':>4} {'bare steps/s':>14} {'loop steps/s':>14} {'ratio':>7} {'loop x real time':>17}")
    for n in sizes:
        sc = load_transport("transport", robots=n, seconds=seconds)
        closed, bare = _closed_then_replayed(sc)
        rt = closed * sc.plant_config.scene.sim_dt
        out["sizes"][n] = {"bare_steps_per_s": bare, "loop_steps_per_s": closed,
                           "ratio": closed / bare, "real_time_factor": rt}
        log(f"{n:>4} {bare:>14.0f} {closed:>14.0f} {closed / bare:>7.2f} {rt:>17.1f}")
    from .video import OffscreenRenderer

    for n in (4, 8):
        sc = load_transport("transport", robots=n)
        plant, loop = build(sc)
        with OffscreenRenderer(plant.model, 640, 480) as r:
            r.render(plant.data)
            frames, t0 = 30, time.perf_counter()
            for _ in range(frames):
                loop.step()
                r.render(plant.data)
            fps = frames / (time.perf_counter() - t0)
        out[f"render_fps_640x480_N{n}"] = fps
        log(f"rendering 640x480, N = {n}: {fps:.1f} frames/s (one control step between frames)")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "detc.cli", "run", "--out", tmp, "--quiet",
                               "--seconds", "20"], check=False, capture_output=True, text=True)
        if proc.returncode != 0:
            log(f"the 20 s run failed ({proc.returncode}): {proc.stderr.strip()[-300:]}")
        wall = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    out["run20_with_video_peak_mib"] = peak
    out["run20_with_video_wall_s"] = wall
    log(f"20 s transport run with video: peak memory {peak:.0f} MiB, wall {wall:.1f} s")
    return out


if __name__ == "__main__":
    bench_transport()
