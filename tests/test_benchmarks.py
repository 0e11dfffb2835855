"""The benchmarks measure what they say (their figures are printed, not asserted here)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from benchmarks.transport import closed_then_replayed, decor_frame_rate, ratio_table
from scenarios.robots import load_robot_scenario


def test_bench_measures_loop_and_bare_physics_on_both_clocks():
    sc = load_robot_scenario("transport", robots=2, seconds=0.5)
    for clock in (time.perf_counter, time.thread_time):
        states = []
        closed, bare = closed_then_replayed(sc, clock=clock, chunk=7, states=states)
        assert closed > 0 and bare > 0 and np.isfinite(closed / bare)
        # the replay did exactly the loop's physics, bit for bit
        loop_q, replay_q = states
        assert np.abs(loop_q[:2] - sc.plant_config.scene.start).max() > 0.05  # it moved
        np.testing.assert_array_equal(loop_q, replay_q)


def test_the_ratio_table_prints_the_median_of_its_rounds_and_the_kernels_off():
    lines = []
    out = ratio_table((2,), 0.5, lines.append, repeats=2)
    row = out["sizes"][2]
    assert out["repeats"] == 2 and row["ratio_min"] <= row["ratio"] <= row["ratio_max"]
    assert all(row[k] > 0 for k in ("ratio_cpu_time", "ratio_kernels_off", "real_time_factor"))
    assert "median of 2" in lines[1] and lines[-1].split()[0] == "2"
    assert f"{row['ratio_kernels_off']:.2f}" == lines[-1].split()[-1]


@pytest.mark.slow
def test_the_video_frame_rate_bench_renders_the_frames_it_counts(monkeypatch):
    """On clocks that advance 0.25 s (wall) and 0.5 s (CPU) per reading, every timed step
    takes 0.25 s (0.5 s): the figures are the 3 frames asked for over the k steps it timed
    after the first frame, 3 / (0.25 k) and 3 / (0.5 k), with k >= 3 a whole number."""
    import types

    import benchmarks.transport as bt

    reads = {"wall": 0, "cpu": 0}

    def ticking(name, step):
        def read():
            reads[name] += 1
            return reads[name] * step
        return read

    monkeypatch.setattr(bt, "time", types.SimpleNamespace(perf_counter=ticking("wall", 0.25),
                                                          process_time=ticking("cpu", 0.5)))
    fps, cpu_fps = decor_frame_rate("320x240", frames=3)
    k = 3 / (0.25 * fps)
    assert k == round(k) and 3 <= k < reads["wall"]
    assert (fps, cpu_fps) == (3 / (0.25 * k), 3 / (0.5 * k))


def test_the_longrun_bench_samples_memory_and_rate_per_interval():
    from benchmarks.longrun import bench_run, rss_mib

    lines = []
    samples = bench_run(seconds=1.0, robots=2, every=0.5, log=lines.append)
    assert [round(s["t"], 6) for s in samples] == [0.5, 1.0] and len(lines) == 2
    assert all(0 < s["rss_mib"] <= rss_mib() + 1 and s["steps_per_s"] > 0 for s in samples)
    # the log's bytes grow with its rows: twice the rows, about twice the bytes
    assert 1.8 < samples[1]["log_mib"] / samples[0]["log_mib"] < 2.2


def test_the_kernel_bench_finds_the_first_differing_step(tmp_path):
    from benchmarks.kernels import first_difference

    t = np.arange(5.0)
    q = np.zeros((5, 3))
    for name in ("a", "b", "c"):
        (tmp_path / name).mkdir()
    np.savez(tmp_path / "a" / "log.npz", t=t, qpos=q, seed=np.array(0))
    np.savez(tmp_path / "b" / "log.npz", t=t, qpos=q.copy(), seed=np.array(0))
    q2 = q.copy()
    q2[3, 1] = np.nextafter(0.0, 1.0)  # one bit
    np.savez(tmp_path / "c" / "log.npz", t=t, qpos=q2, seed=np.array(1))
    assert first_difference(tmp_path / "a", tmp_path / "b") == (None, [])
    assert first_difference(tmp_path / "a", tmp_path / "c") == (3, ["qpos@3", "seed"])


def test_the_primitive_table_probes_the_portable_operations():
    from benchmarks.kernel_prims import probe

    digests = probe()
    assert "portable.sin_cos" in digests and "matmul (4,4)@(4,2) [law: lap @ held]" in digests
    assert all(len(v) == 16 for v in digests.values())


def test_the_radio_bench_counts_the_rays_it_times():
    from benchmarks.transport import radio_rate

    out = radio_rate(4, 0.2)
    r = out["radio"]
    assert set(out) == {"plain", "radio"} and "rays_per_step" not in out["plain"]
    # transport's ring of 4: 4 configured pairs, all within 2 m: 4 rays a step
    assert r["rays_per_step"] == 4.0
    assert 0.0 < r["rays_share"] < 1.0 and r["ray_s"] > 0


def test_the_longrun_bench_prints_both_parts_and_their_verdicts(capsys):
    """bench_longrun on a 1 s run and 1 s of the live view with a client that comes and goes:
    a sample of each part and its first-to-last line."""
    from benchmarks.longrun import bench_longrun

    out = bench_longrun(run_seconds=1.0, view_seconds=1.0, robots=2, client_seconds=0.3)
    assert set(out) == {"run", "view"} and out["run"] and out["view"]
    text = capsys.readouterr().out
    assert "run: transport, 2 robots, 1 s simulated, no video" in text
    assert "view: transport, 2 robots, 1 s of wall time at real time" in text
    assert all(s["realtime_factor"] > 0 for s in out["view"])


def test_the_viewer_bench_measures_the_three_phases(capsys):
    """bench_viewer with 2 robots, 0.3 s phases and 2 rounds: the simulation alone, with the
    viewer flat out and at real time, and the viewer's cost from the rounds' ratios."""
    from benchmarks.viewer import bench_viewer

    r = bench_viewer(robots=2, seconds=0.3, rounds=2)
    assert r["robots"] == 2 and r["client"] == "websocket drain"
    assert len(r["round_ratios"]) == 2
    assert r["sim_steps_per_s_alone"] > 0 and r["sim_steps_per_s_with_viewer"] > 0
    # the cost is the median over the rounds of one minus B's steps over A's
    assert r["viewer_cost"] == pytest.approx(1 - sum(r["round_ratios"]) / 2)
    text = capsys.readouterr().out
    assert "A  simulation alone" in text and "C  real time: real-time factor" in text


def test_the_kernel_bench_sees_what_a_setting_changes(tmp_path):
    """A fresh interpreter with numpy's AVX2 dispatch turned off says so; the environment it
    gets has no other kernel setting; the sincos preload compiles."""
    import os
    import shutil

    from benchmarks.kernels import compile_preload, environment, in_force

    env = environment({"NPY_DISABLE_CPU_FEATURES": "X86_V3"})
    assert env["NPY_DISABLE_CPU_FEATURES"] == "X86_V3" and "OPENBLAS_CORETYPE" not in env
    assert env["PATH"] == os.environ["PATH"]
    assert in_force({"NPY_DISABLE_CPU_FEATURES": "X86_V3"})["numpy_x86_v3"] is False
    assert shutil.which("gcc"), "gcc is on every machine of this project's kind"
    assert compile_preload(tmp_path).stat().st_size > 0
