"""Benchmark of the browser viewer (``detc view``): frame rate and cost to the simulation.

Run: ``detc bench viewer`` (the defaults), or
``python -m benchmarks.viewer [--robots 8] [--seconds 6] [--browser]``.

All in one process, one scenario (transport, N robots), one viser server on a free port, with
one browser connected: by default a minimal websocket client that receives and discards every
message (what a browser costs the *server*: the serialisation and sending), or with
``--browser`` a headless Debian chromium (whose software WebGL then also competes for this
machine's CPUs, which a real user's browser on a GPU machine would not).

Phases (``--seconds`` each, every one from a fresh reset so that all cover the same stretch of
the run; A and B alternate ``--rounds`` times, and the medians are shown, since other work on
the machine makes single phases noisy):

A. simulation alone, as fast as it goes (the render thread off): sim steps/s;
B. the same with the viewer pushing frames at 30 Hz and charts at 4 Hz: sim steps/s and the
   viewer's frames/s; the cost is ``1 - B/A``;
C. real time (speed 1): the real-time factor reached and the viewer's frames/s.

Targets (the live view's): >= 30 frames/s for N = 8 while the simulation keeps real time, and a cost
of at most 20 % of the simulation's throughput. Prints the figures; exit status 0 either way.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import shutil
import socket
import statistics
import threading
import time


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def camera_message() -> bytes:
    """A viser ``ViewerCameraMessage`` as a browser sends it (msgpack)."""
    import msgspec

    return msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (0.0, -5.0, 3.0), "fov": 1.0, "near": 0.01, "far": 100.0,
        "image_height": 800, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
        "up_direction": (0.0, 0.0, 1.0)})


class DrainClient:
    """A websocket client that speaks viser's subprotocol and discards what it receives."""

    def __init__(self, url: str):
        self.url, self.messages, self.bytes = url, 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="bench-drain")
        self.connected = threading.Event()

    def start(self) -> None:
        self._thread.start()
        if not self.connected.wait(10):
            raise RuntimeError(f"could not connect to {self.url}")

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        import viser
        from websockets.asyncio.client import connect

        async with connect(self.url, subprotocols=[f"viser-v{viser.__version__}"],
                           max_size=None) as ws:
            # viser counts a client as connected once it reports its camera
            await ws.send(camera_message())
            self.connected.set()
            while not self._stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                self.messages += 1
                self.bytes += len(msg)


class BrowserClient:
    """Headless chromium showing the page (playwright, Debian's /usr/bin/chromium)."""

    def __init__(self, url: str):
        self.url = url

    def start(self) -> None:
        from playwright.sync_api import sync_playwright

        exe = shutil.which("chromium")
        if exe is None:
            raise RuntimeError("--browser needs Debian's chromium (apt-get install chromium)")
        self._pw = sync_playwright().start()
        self._browser = self._pw.chromium.launch(
            executable_path=exe, args=["--headless", "--no-sandbox", "--disable-gpu",
                                       "--disable-background-networking"])
        page = self._browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(self.url, timeout=30000)
        page.wait_for_selector("canvas", timeout=30000)
        time.sleep(3.0)

    def stop(self) -> None:
        self._browser.close()
        self._pw.stop()


def _thread_cpu() -> dict[str, float]:
    """CPU seconds used so far by each thread of this process, by name (needs psutil)."""
    try:
        import psutil
    except ImportError:
        return {}
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, float] = {}
    for t in psutil.Process().threads():
        name = names.get(t.id, "other")
        if name.startswith("detc-sim"):
            key = "sim"
        elif name.startswith("detc-render"):
            key = "render"
        elif name.startswith("bench"):
            key = "client"
        else:
            key = "viser+other"  # viser's event loop, its pool, the main thread
        out[key] = out.get(key, 0.0) + t.user_time + t.system_time
    return out


def _phase(viewer, seconds: float, with_viewer: bool) -> dict:
    """Restart the run, then measure ``seconds`` of wall time with or without the render
    thread: sim steps/s, sim s per wall s, viewer frames/s, CPU share per thread kind."""
    r, s = viewer.runner, viewer.session
    viewer._stop.set()
    if viewer._thread is not None:
        viewer._thread.join()
        viewer._thread = None
    done = threading.Event()
    r.submit(lambda: (s.reset(), done.set()))
    if not done.wait(30):
        raise RuntimeError("the simulation thread did not reset the run")
    if with_viewer:
        viewer._stop.clear()
        viewer.start()
    time.sleep(0.3)
    s0, t0, f0, c0 = r.steps, s.t, viewer.scene.frames, _thread_cpu()
    w0 = time.perf_counter()
    time.sleep(seconds)
    w = time.perf_counter() - w0
    c1 = _thread_cpu()
    return {"steps": (r.steps - s0) / w, "rtf": (s.t - t0) / w,
            "fps": (viewer.scene.frames - f0) / w,
            "cpu": {k: (c1[k] - c0.get(k, 0.0)) / w for k in c1},
            "stopped": s.stopped}


def bench_viewer(robots: int = 8, seconds: float = 3.0, browser: bool = False,
                 rounds: int = 4) -> dict:
    """Run the phases (module docstring) and print and return the figures."""
    import os

    import scenarios
    from viewer.page import Viewer
    from viewer.session import SimSession

    session = SimSession(scenarios.load("transport"), robots=robots)
    port = free_port()
    viewer = Viewer(session, host="127.0.0.1", port=port, speed=math.inf)
    client = (BrowserClient if browser else DrainClient)(
        viewer.url if browser else f"ws://127.0.0.1:{port}")
    res: dict = {"robots": robots, "client": "chromium" if browser else "websocket drain"}
    load0 = os.getloadavg()[0]
    try:
        client.start()
        viewer.runner.start()
        a_runs, b_runs = [], []
        for k in range(rounds):  # A B, then B A: the order does not favour either
            for with_v in ((False, True) if k % 2 == 0 else (True, False)):
                (b_runs if with_v else a_runs).append(_phase(viewer, seconds, with_v))
        # medians of each, and of the per-round ratios: other processes on this machine make
        # single phases noisy
        a = statistics.median(p["steps"] for p in a_runs)
        b = statistics.median(p["steps"] for p in b_runs)
        ratios = [pb["steps"] / pa["steps"] for pa, pb in zip(a_runs, b_runs, strict=True)]
        cpu_a = {k: statistics.median(p["cpu"].get(k, 0.0) for p in a_runs)
                 for k in a_runs[0]["cpu"]}
        cpu_b = {k: statistics.median(p["cpu"].get(k, 0.0) for p in b_runs)
                 for k in b_runs[0]["cpu"]}
        viewer_cpu = sum(v for k, v in cpu_b.items() if k != "sim") - sum(
            v for k, v in cpu_a.items() if k != "sim")
        res.update(sim_steps_per_s_alone=a, sim_steps_per_s_with_viewer=b,
                   viewer_cost=1 - statistics.median(ratios), round_ratios=ratios,
                   viewer_fps_flat_out=statistics.median(p["fps"] for p in b_runs),
                   cpu_alone=cpu_a, cpu_with_viewer=cpu_b, viewer_cpu=viewer_cpu)
        viewer.runner.set_speed(1.0)
        c = _phase(viewer, seconds, True)
        res.update(realtime_factor=c["rtf"], viewer_fps_realtime=c["fps"],
                   behind_flag=bool(viewer.runner.behind), cpu_realtime=c["cpu"],
                   stopped=[p["stopped"] for p in (*a_runs, *b_runs, c) if p["stopped"]])
    finally:
        client.stop()
        viewer.stop()
    res["load_average"] = (load0, os.getloadavg()[0])
    dt = session.ctrl_dt
    print(f"viewer benchmark: transport, N = {robots}, client: {res['client']}, "
          f"{seconds:g} s per phase, {rounds} rounds, load average {load0:.1f} on "
          f"{os.cpu_count()} CPUs")
    print(f"  A  simulation alone            {a:7.1f} steps/s ({a * dt:.2f}x real time)")
    print(f"  B  simulation + viewer (30 Hz) {b:7.1f} steps/s ({b * dt:.2f}x real time), "
          f"viewer {res['viewer_fps_flat_out']:.1f} frames/s")
    print(f"     viewer cost                 {100 * res['viewer_cost']:7.1f} % of the "
          "simulation's throughput (target <= 20 %; median of the rounds' "
          + ", ".join(f"{100 * (1 - q):.0f}" for q in ratios) + ")")
    if cpu_b:
        print("     CPU in A (% of one core):   " + ", ".join(
            f"{k} {100 * v:.0f}" for k, v in sorted(cpu_a.items())))
        print("     CPU in B (% of one core):   " + ", ".join(
            f"{k} {100 * v:.0f}" for k, v in sorted(cpu_b.items()))
            + f"; the viewer's threads: {100 * viewer_cpu:.1f}")
    print(f"  C  real time: real-time factor {res['realtime_factor']:.3f}, viewer "
          f"{res['viewer_fps_realtime']:.1f} frames/s (target >= 30), page warning "
          f"{'ON' if res['behind_flag'] else 'off'}")
    if res["cpu_realtime"]:
        print("     CPU in C (% of one core):   " + ", ".join(
            f"{k} {100 * v:.0f}" for k, v in sorted(res["cpu_realtime"].items())))
    for msg in res["stopped"]:
        print(f"  note: a phase's run stopped early ({msg}); its figures cover it up to then")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=8)
    p.add_argument("--seconds", type=float, default=3.0, help="wall seconds per phase")
    p.add_argument("--rounds", type=int, default=4, help="A/B rounds (medians are shown)")
    p.add_argument("--browser", action="store_true",
                   help="connect headless chromium instead of a websocket client")
    args = p.parse_args(argv)
    bench_viewer(args.robots, args.seconds, args.browser, args.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
