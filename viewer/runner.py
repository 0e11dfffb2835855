"""The simulation thread of the viewer: it alone steps and changes the source, paced in time.

Threads
    One background thread (:class:`SimRunner`) owns the simulation: it alone steps it and
    changes it. Everything else (GUI callbacks, the render thread) talks to it through
    :meth:`SimRunner.submit` (a command run between two control steps) and
    :meth:`SimRunner.request_frame` (the thread publishes a :class:`viewer.source.Frame`, a
    copy of what the scene needs, at its next chance). So the simulation never waits for a
    browser, and a GUI callback never sees a half-stepped plant.

Pacing
    Real time by default: sim time follows ``speed * clock time`` from an anchor that moves on
    pause, resume, reset and speed changes. When stepping falls more than ``max_lag`` clock
    seconds behind, the backlog is dropped (the anchor moves) instead of being caught up in a
    burst, and :attr:`SimRunner.behind` reports it, with the measured real-time factor, so the
    page can say that the machine cannot keep up. The clock and the waiting are injectable
    (``clock``, ``wait``): :meth:`SimRunner.tick` is one pass of the thread's loop, so a test
    can drive it with a fake clock and count steps.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from collections.abc import Callable

from controllers.errors import BadValue

from .session import error_text
from .source import Frame, Source


class SimRunner:
    """The simulation thread: paces a source (viewer.source.Source) in real time.

    Args:
        session: what to step.
        speed: sim seconds per clock second (``math.inf``: as fast as possible).
        max_lag: clock seconds of backlog after which it is dropped [s].
        paused: start paused.
        clock: seconds now (default ``time.perf_counter``).
        wait: ``wait(seconds)`` idles at most that long; it may return early. The default
            waits on the runner's wake-up event (a command or a frame request ends it).

    Attributes (read from any thread):
        paused, speed, rtf (measured sim s / wall s over the last ~2 s), behind (True while
        the machine cannot keep the requested speed), steps (total steps), error (message of
        the last failed command, or None), step_wall (EMA of clock seconds per step).
    """

    def __init__(self, session: Source, speed: float = 1.0, max_lag: float = 0.25,
                 paused: bool = False, clock: Callable[[], float] = time.perf_counter,
                 wait: Callable[[float], object] | None = None):
        self.session = session
        self.clock = clock
        self._wait = wait if wait is not None else self._wait_for_wake
        self.speed = float(speed)
        self.max_lag = float(max_lag)
        self.paused = bool(paused)
        self.rtf = 0.0
        self.behind = False
        self.steps = 0
        self.step_wall = 0.0
        self.error: str | None = None
        self._cmds: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._frame_wanted = threading.Event()
        self._frame: Frame | None = None
        self._thread: threading.Thread | None = None
        self._hist: collections.deque = collections.deque()
        self._anchor()

    # -- any thread ----------------------------------------------------------------------
    def submit(self, fn, *args, **kwargs) -> None:
        """Run ``fn(*args, **kwargs)`` in the simulation thread before its next step."""
        self._cmds.put((fn, args, kwargs))
        self._wake.set()

    def request_frame(self) -> None:
        """Ask for a fresh :attr:`frame` (published between two steps)."""
        self._frame_wanted.set()
        self._wake.set()

    @property
    def frame(self) -> Frame | None:
        """The last published frame (None before the first)."""
        return self._frame

    def set_paused(self, paused: bool) -> None:
        self.submit(self._set_paused, bool(paused))

    def set_speed(self, speed: float) -> None:
        if not (speed > 0):
            raise BadValue(f"speed must be > 0, got {speed!r}")
        self.submit(self._set_speed, float(speed))

    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="detc-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread and wait for it (at most ``timeout`` seconds)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- simulation thread ---------------------------------------------------------------
    def _wait_for_wake(self, seconds: float) -> None:
        self._wake.wait(seconds)
        self._wake.clear()

    def _anchor(self) -> None:
        self._wall0 = self.clock()
        self._sim0 = self.session.t
        self._hist.clear()

    def _set_paused(self, paused: bool) -> None:
        self.paused = paused
        self._anchor()
        if paused:
            self.rtf, self.behind = 0.0, False

    def _set_speed(self, speed: float) -> None:
        self.speed = speed
        self._anchor()
        self.behind = False

    def run_pending(self) -> None:
        """Run the submitted commands now (simulation thread, or tests without a thread)."""
        while True:
            try:
                fn, args, kwargs = self._cmds.get_nowait()
            except queue.Empty:
                return
            t_before = self.session.t
            try:
                fn(*args, **kwargs)
                self.error = None
            except Exception as exc:  # noqa: BLE001 - reported in the page
                self.error = error_text(exc)
            if self.session.t != t_before:  # reset or seek: time jumped
                self._anchor()

    def publish(self) -> None:
        """Publish the session's current frame (simulation thread)."""
        self._frame_wanted.clear()
        self._frame = self.session.frame()

    def _measure(self, now: float) -> None:
        h = self._hist
        h.append((now, self.session.t))
        while len(h) > 2 and now - h[0][0] > 2.0:
            h.popleft()
        if len(h) >= 2 and h[-1][0] - h[0][0] > 0.25:
            self.rtf = (h[-1][1] - h[0][1]) / (h[-1][0] - h[0][0])
            if math.isfinite(self.speed):
                self.behind = (h[-1][0] - h[0][0] > 0.9) and self.rtf < 0.9 * self.speed

    def tick(self) -> None:
        """One pass of the thread's loop: run the commands, publish a frame if asked, then
        one step if it is due, else wait until it is (at most 0.05 s)."""
        s = self.session
        self.run_pending()
        if self._frame_wanted.is_set() or self._frame is None:
            self.publish()
        if self.paused or not s.can_step():
            self.rtf, self.behind = 0.0, False
            self._anchor()
            self._wait(0.05)
            return
        now = self.clock()
        target = self._sim0 + self.speed * (now - self._wall0) if math.isfinite(
            self.speed) else math.inf
        if s.t + 0.5 * s.ctrl_dt <= target + 1e-9:  # 1 ns: a clock's rounding, not a wait
            t0 = self.clock()
            s.step()
            self.steps += 1
            now = self.clock()
            dt = now - t0
            self.step_wall = dt if self.step_wall == 0 else 0.95 * self.step_wall + 0.05 * dt
            self._measure(now)
            if math.isfinite(self.speed) and (target - s.t) / self.speed > self.max_lag:
                self._wall0, self._sim0 = now, s.t  # drop the backlog, say so
                self.behind = True
            return
        wait = (s.t + 0.5 * s.ctrl_dt - target) / self.speed
        self._wait(min(max(wait, 0.0), 0.05))

    def _run(self) -> None:
        while not self._stop.is_set():
            self.tick()
        self.publish()
