"""Physics and rendering throughput of the carrier-team scene.

    python benchmarks/bench_physics.py                  # N = 4, 8, 16, 32, 64 + render
    python benchmarks/bench_physics.py --n 8 --no-render

Columns:
    bare     mj_step(nstep=k) alone, wheels at a constant command [physics steps/s]
    loop     RobotPlant closed loop: measure + P-law + apply + advance every ctrl_dt
    ratio    loop / bare (target >= 0.8: the adapter's Python work stays small)
    x real   bare steps/s * sim_dt (how much faster than real time)
    render   offscreen frames/s at 640x480 (tracking camera), and with mp4 encoding

CPU time of this process is used for the physics (robust when other work shares the
machine); rendering is timed on the wall clock because Mesa renders on worker threads.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from models import Patch, SceneConfig, TerrainConfig  # noqa: E402
from robots import PlantConfig, RobotPlant  # noqa: E402

PATCHES = (Patch.ice((0.0, 0.3), radius=0.9), Patch.mud((1.8, -0.5), half_size=(0.6, 1.0)))


def _plant(n: int) -> RobotPlant:
    scene = SceneConfig(n_robots=n, terrain=TerrainConfig(patches=PATCHES))
    return RobotPlant(PlantConfig(scene=scene, A=((0.0, 0.0), (0.0, 0.0))))


def physics(n: int, seconds: float) -> dict:
    """Steps per second of bare mj_step and of the closed loop, best of 3 CPU-timed runs."""
    plant = _plant(n)
    m, d = plant.model, plant.data
    k = round(plant.ctrl_dt / plant.sim_dt)
    chunks = max(5, int(seconds / plant.ctrl_dt))
    d.ctrl[:] = 3.0
    bare = []
    for _ in range(3):
        t = time.process_time()
        for _ in range(chunks):
            mujoco.mj_step(m, d, nstep=k)
        bare.append(chunks * k / (time.process_time() - t))
    plant.reset()
    v = np.array([0.3, 0.0])
    loop = []
    for _ in range(3):
        t = time.process_time()
        x0 = plant.true_state().mean(axis=0)
        for _ in range(chunks):
            y = plant.measure()
            plant.apply(v + 1.0 * (x0 - y[:, :2]))
            plant.advance()
            plant.status()
            x0 = x0 + v * plant.ctrl_dt
        loop.append(chunks * k / (time.process_time() - t))
        plant.reset()
    b, lo = max(bare), max(loop)
    return {
        "n": n,
        "bare": b,
        "loop": lo,
        "ratio": lo / b,
        "xreal": b * plant.sim_dt,
        "ncon": d.ncon,
        "nv": m.nv,
    }


def render(n: int, frames: int) -> tuple[float, float]:
    """(render-only fps, render + mp4 encode fps) at 640x480."""
    from robots.video import OffscreenRenderer, TrackingCamera, VideoWriter

    plant = _plant(n)
    r = OffscreenRenderer(plant.model, 640, 480)
    cam = TrackingCamera(plant.chassis_ids)
    cam.update(r.camera, plant.data)
    r.render(plant.data)
    t = time.perf_counter()
    for _ in range(frames):
        plant.advance()
        cam.update(r.camera, plant.data)
        r.render(plant.data)
    fps_render = frames / (time.perf_counter() - t)
    r.close()
    with tempfile.TemporaryDirectory() as tmp:
        with VideoWriter(Path(tmp) / "b.mp4", plant.model, track_body_ids=plant.chassis_ids) as w:
            w.add_frame(plant.data)
            t = time.perf_counter()
            for _ in range(frames):
                plant.advance()
                w.add_frame(plant.data)
            fps_video = frames / (time.perf_counter() - t)
    return fps_render, fps_video


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[4, 8, 16, 32, 64])
    ap.add_argument("--seconds", type=float, default=1.0, help="sim seconds per physics run")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--no-render", action="store_true")
    args = ap.parse_args(argv)
    print(
        f"mujoco {mujoco.__version__}, {os.cpu_count()} CPUs, MUJOCO_GL="
        f"{os.environ.get('MUJOCO_GL', '(auto)')}"
    )
    print(
        f"{'N':>4} {'nv':>5} {'ncon':>5} {'bare [st/s]':>12} {'loop [st/s]':>12} "
        f"{'ratio':>6} {'x real':>7} {'render fps':>11} {'+mp4 fps':>9}"
    )
    for n in args.n:
        r = physics(n, args.seconds)
        fr = fv = float("nan")
        if not args.no_render and n <= 16:
            fr, fv = render(n, args.frames)
        print(
            f"{n:>4} {r['nv']:>5} {r['ncon']:>5} {r['bare']:>12.0f} {r['loop']:>12.0f} "
            f"{r['ratio']:>6.2f} {r['xreal']:>7.1f} {fr:>11.1f} {fv:>9.1f}"
        )


if __name__ == "__main__":
    main()
