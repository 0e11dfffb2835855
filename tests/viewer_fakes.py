"""Fakes and helpers shared by the viewer's tests (tests/test_viewer_*.py).

:class:`FakeServer` is the subset of viser's API the viewer calls, recording every call;
:class:`FakeClock` and :class:`ClockSession` pace a runner without sleeping; the functions
step a viewer, run what its page queued, and wait (with a deadline) on its threads.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from types import SimpleNamespace

from viewer.page import Viewer
from viewer.runner import SimRunner


class FakeNode:
    """A scene node or GUI handle: attribute writes are recorded with the atomic block."""

    def __init__(self, server, kind, name, **props):
        d = self.__dict__
        d["_server"], d["kind"], d["name"] = server, kind, name
        d["props"] = dict(props)
        d["updates"] = []  # (block id or None, prop, value)
        d["removed"] = False
        d["_callbacks"] = []

    def __getattr__(self, key):
        props = self.__dict__["props"]
        if key in props:
            return props[key]
        raise AttributeError(key)

    def __setattr__(self, key, value):
        if self.removed:
            raise RuntimeError(f"{self.name} was removed")
        self.props[key] = value
        self.updates.append((self._server.block, key, value))

    def remove(self):
        self.__dict__["removed"] = True

    # GUI handle behaviour
    def on_update(self, cb):
        self._callbacks.append(cb)
        return cb

    on_click = on_update

    def user_sets(self, value=None):
        """What a browser does: set the value (buttons: none) and run the callbacks."""
        if value is not None:
            self.props["value"] = value
        for cb in list(self._callbacks):
            cb(SimpleNamespace(client=object(), client_id=1, target=self))

    # containers
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def add_tab(self, label, icon=None):
        return FakeNode(self._server, "tab", label)

    def dock_left(self):
        pass

    def dock_right(self):
        pass

    def set_width(self, width):
        pass


class _Api:
    def __init__(self, server, kind):
        self._server, self._kind = server, kind

    def __getattr__(self, method):
        def call(*args, **kwargs):
            self._server.calls.append((self._kind, method, args, kwargs))
            if method.startswith("add_"):
                name = args[0] if args and isinstance(args[0], str) else method
                node = FakeNode(self._server, method[4:], name, **kwargs)
                node.props.setdefault("order", float(len(self._server.calls)))  # as viser's
                if method == "add_uplot":
                    node.props["data"] = args[0]
                    node.props.setdefault("visible", True)
                if "initial_value" in kwargs:
                    node.props["value"] = kwargs["initial_value"]
                if method == "add_button":
                    node.props["label"] = args[0]
                self._server.nodes.setdefault(name, []).append(node)
                return node
            return None

        return call


class _Gui(_Api):
    @property
    def main_panel(self):
        return FakeNode(self._server, "panel", "main")


class FakeServer:
    """The subset of viser's server the viewer calls: every call recorded in ``calls``,
    every node made in ``nodes`` (name -> list of :class:`FakeNode`)."""

    def __init__(self, clients: int = 1):
        self.calls, self.nodes = [], {}
        self.block = None
        self.blocks = 0
        self.clients = {i: object() for i in range(clients)}
        self.scene = _Api(self, "scene")
        self.gui = _Gui(self, "gui")
        self.initial_camera = SimpleNamespace(position=None, look_at=None)
        self.stopped = False

    @contextlib.contextmanager
    def atomic(self):
        assert self.block is None, "nested atomic block"
        self.blocks += 1
        self.block = self.blocks
        try:
            yield
        finally:
            self.block = None

    def get_clients(self):
        return dict(self.clients)

    def stop(self):
        self.stopped = True

    def node(self, name):
        live = [n for n in self.nodes.get(name, []) if not n.removed]
        assert len(live) == 1, f"{name}: {len(live)} live nodes"
        return live[0]

    def gui_node(self, label):
        return self.node(label)


def advance(v: Viewer, steps: int) -> None:
    """Step the viewer's session ``steps`` control periods and publish the frame."""
    for _ in range(steps):
        v.session.step()
    v.runner.publish()


def run_pending(v: Viewer) -> None:
    """Run the commands the page queued for the simulation thread, here."""
    v.runner.run_pending()


def wait_until(cond, what: str, timeout: float = 30.0) -> None:
    """Poll ``cond`` until it holds (a liveness deadline, not a timing assertion)."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"{what} (waited {timeout:g} s)"
        time.sleep(0.01)


def passes(runner: SimRunner, k: int = 2) -> None:
    """Return after the simulation thread has gone through ``k`` more passes of its loop
    (each runs the submitted commands first)."""
    for _ in range(k):
        done = threading.Event()
        runner.submit(done.set)
        assert done.wait(30), "the simulation thread does not run commands"


class FakeClock:
    """Seconds that pass only when something spends them: ``wait`` and the steps' cost."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def wait(self, seconds: float) -> None:
        self.now += seconds


class ClockSession:
    """Minimal source for the pacer: t advances by ctrl_dt per step, which costs ``cost``
    seconds of the fake clock."""

    mode = "live"

    def __init__(self, clock: FakeClock, ctrl_dt=0.01, cost=0.0):
        self.clock, self.t, self.ctrl_dt, self.cost, self.n = clock, 0.0, ctrl_dt, cost, 1

    def can_step(self):
        return True

    def step(self):
        self.clock.now += self.cost
        self.t = round(self.t + self.ctrl_dt, 9)
        return True

    def frame(self):
        return None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return int(sk.getsockname()[1])
