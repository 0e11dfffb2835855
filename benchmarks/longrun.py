"""Long runs stay healthy: resident memory and step rate of a long robot run and a long view.

Run: ``detc bench longrun`` (the defaults: a 600 s run, then a 10-minute view), or
``python -m benchmarks.longrun [--run-seconds 600] [--view-seconds 600] [--robots 4]``.

1. *Run*: what ``detc run --seconds 600 --no-video`` does per control step (the same
   :func:`robots.run.build`, :func:`robots.step.step_once` and :class:`robots.run.Log`),
   in this process, with the resident set size (``VmRSS``) and the step rate sampled every
   60 s of simulated time. The log grows by design (one row per control step, including the
   full MuJoCo state, as ``log.npz`` needs it): its size is printed beside the memory, so
   that growth beyond the log's own bytes is visible as what it is, a leak.
2. *View*: a ``detc view`` session (one viser server on 127.0.0.1, real-time pacing, the
   render thread at 30 Hz) for ``--view-seconds`` of wall time, with a websocket client that
   connects, drains what it receives for ``--client-seconds`` and leaves, over and over. The
   resident memory, the simulation's real-time factor and the viewer's frame rate are
   sampled every 60 s of wall time.

Targets (a long run's): memory flat (apart from the run's log) and the step rate steady from
the first to the last minute. Prints the figures; exit status 0 either way.
"""

from __future__ import annotations

import argparse
import os
import time


def rss_mib() -> float:
    """This process's resident set size [MiB] (Linux ``/proc/self/status``)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status (not Linux?)")


def _log_mib(log) -> float:
    """Bytes held by the run's log so far [MiB]."""
    return log.nbytes / 2**20


def bench_run(seconds: float = 600.0, robots: int | None = None, every: float = 60.0,
              log=print) -> list[dict]:
    """Step a robot run for ``seconds`` simulated seconds; one sample per ``every`` s."""
    import scenarios
    from robots.run import Log, build
    from robots.step import step_once
    from scenarios.robots import parse

    sc = parse(scenarios.load("transport"), robots=robots, seconds=seconds)
    plant, loop = build(sc)
    rec_log = Log()
    per = int(round(every / sc.ctrl_dt))
    n_steps = int(round(seconds / sc.ctrl_dt))
    samples, w0 = [], time.perf_counter()
    wall_prev = w0
    for k in range(1, n_steps + 1):
        step = step_once(plant, loop)
        rec_log.append(step.row)
        if step.stopped is not None:
            log(f"  the run stopped at t = {loop.t:.2f} s: {step.stopped}")
            break
        if k % per == 0:
            now = time.perf_counter()
            s = {"t": loop.t, "rss_mib": rss_mib(), "log_mib": _log_mib(rec_log),
                 "steps_per_s": per / (now - wall_prev)}
            wall_prev = now
            samples.append(s)
            log(f"  t = {s['t']:5.0f} s  RSS {s['rss_mib']:7.1f} MiB  log {s['log_mib']:6.1f} MiB"
                f"  {s['steps_per_s']:6.0f} steps/s")
    return samples


def bench_view(seconds: float = 600.0, robots: int = 4, client_seconds: float = 3.0,
               every: float = 60.0, log=print) -> list[dict]:
    """A real-time view for ``seconds`` of wall time with clients coming and going."""
    import scenarios
    from benchmarks.viewer import DrainClient, free_port
    from viewer.page import Viewer
    from viewer.session import SimSession

    session = SimSession(scenarios.load("transport"), robots=robots)
    port = free_port()
    viewer = Viewer(session, host="127.0.0.1", port=port, speed=1.0)
    samples, visits = [], 0
    try:
        viewer.runner.start()
        viewer.start()
        w0 = time.perf_counter()
        mark = w0 + every
        t_sim0, frames0, wall_prev = session.t, viewer.scene.frames, w0
        while time.perf_counter() - w0 < seconds:
            client = DrainClient(f"ws://127.0.0.1:{port}")
            client.start()
            try:
                time.sleep(client_seconds)
            finally:
                client.stop()
            visits += 1
            time.sleep(0.5)
            now = time.perf_counter()
            if now >= mark:
                s = {"wall": now - w0, "rss_mib": rss_mib(), "visits": visits,
                     "realtime_factor": (session.t - t_sim0) / (now - wall_prev),
                     "fps": (viewer.scene.frames - frames0) / (now - wall_prev),
                     "stopped": session.stopped}
                t_sim0, frames0, wall_prev = session.t, viewer.scene.frames, now
                mark += every
                samples.append(s)
                log(f"  {s['wall'] / 60:4.1f} min  RSS {s['rss_mib']:7.1f} MiB  "
                    f"real-time factor {s['realtime_factor']:.3f}  viewer "
                    f"{s['fps']:5.1f} frames/s  {visits} client visits")
    finally:
        viewer.stop()
    return samples


def _verdict(first: dict, last: dict, key: str, rate: str, log_growth: float | None = None
             ) -> str:
    """First-to-last memory and rate; with ``log_growth`` [MiB] also the growth beyond it."""
    growth = last["rss_mib"] - first["rss_mib"]
    beyond = ("" if log_growth is None
              else f", {growth - log_growth:+.1f} MiB beyond the log's {log_growth:.1f} MiB")
    return (f"memory {first['rss_mib']:.1f} -> {last['rss_mib']:.1f} MiB ({growth:+.1f} MiB"
            f"{beyond}); {rate} {first[key]:.3g} -> {last[key]:.3g} "
            f"({last[key] / first[key]:.2f}x)")


def bench_longrun(run_seconds: float = 600.0, view_seconds: float = 600.0, robots: int = 4,
                  client_seconds: float = 3.0) -> dict:
    """Both parts; prints per-minute samples and the first-to-last verdicts."""
    print(f"long-run benchmark on {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}")
    out: dict = {}
    if run_seconds > 0:
        print(f"run: transport, {robots} robots, {run_seconds:g} s simulated, no video")
        run = bench_run(run_seconds, robots, every=min(60.0, run_seconds))
        out["run"] = run
        if len(run) >= 2:
            grow = run[-1]["log_mib"] - run[0]["log_mib"]
            print("  first -> last sample: " + _verdict(run[0], run[-1], "steps_per_s",
                                                        "steps/s", grow))
    if view_seconds > 0:
        print(f"view: transport, {robots} robots, {view_seconds:g} s of wall time at real "
              f"time, a client connecting for {client_seconds:g} s and leaving, repeatedly")
        view = bench_view(view_seconds, robots, client_seconds,
                          every=min(60.0, view_seconds / 2))
        out["view"] = view
        if len(view) >= 2:
            print("  first -> last sample: " + _verdict(view[0], view[-1], "realtime_factor",
                                                        "real-time factor"))
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run-seconds", type=float, default=600.0)
    p.add_argument("--view-seconds", type=float, default=600.0)
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--client-seconds", type=float, default=3.0)
    a = p.parse_args(argv)
    bench_longrun(a.run_seconds, a.view_seconds, a.robots, a.client_seconds)


if __name__ == "__main__":
    main()
