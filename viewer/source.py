"""What the viewer needs from the simulation it shows: a :class:`Frame` per instant, and the
:class:`Source` protocol that the live session and the replay session implement.

The page, the scene and the runner use nothing else of a source: the static scene (model,
data, terrain, slots, goal, the body batches), the clock (``t``, ``can_step``, ``step``), the
per-instant state (``frame``, ``chart_data``, ``counts``) and, by ``mode``, the live controls
(:class:`LiveSource`) or the replay's time slider (:class:`ReplaySource`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from .geometry import Batch


@dataclass
class Frame:
    """What the scene shows at one instant (copies; safe to read in another thread).

    Attributes:
        seq: increases with every new frame of a source (a new simulation state).
        t: simulated time [s].
        body_pos: (B, 3) world positions of the drawn bodies [m] (``Source.body_ids``
            order), or None when the source has no body poses (a log without qpos).
        body_quat: (B, 4) their orientations, quaternions w, x, y, z; or None.
        positions: (N, 2) controlled points p_i of the robots [m].
        heights: (N,) ground height under each p_i [m].
        payload_pos: (3,) payload centre [m]; payload_quat: (4,) w, x, y, z.
        x0: (2,) virtual leader state [m] (task frame: world = x0 + slot + goal).
        flash: (N,) bool, robots that broadcast within the last FLASH_SECONDS.
        fire: (N,) bool, robots that broadcast at the last control step.
        d_true: (N, 2) disturbance actually felt over the last step [m/s].
        dhat: (N, 2) the observers' estimate of it [m/s].
        counts: (N,) transmissions so far.
        status: None while healthy, else why the run stopped.
        generation: the source's plant generation the frame belongs to.
        links: (N, N) bool, the radio's links up now ``[receiver, sender]``, or None (no
            radio: nothing is drawn of it).
        antennas: (N, 3) the antennas [m] (with ``links``).
        link_hits: (K, 3) where the rays of the blocked links hit [m] (with ``links``).
    """

    seq: int
    t: float
    body_pos: np.ndarray | None
    body_quat: np.ndarray | None
    positions: np.ndarray
    heights: np.ndarray
    payload_pos: np.ndarray
    payload_quat: np.ndarray
    x0: np.ndarray
    flash: np.ndarray
    fire: np.ndarray
    d_true: np.ndarray
    dhat: np.ndarray
    counts: np.ndarray
    status: str | None
    generation: int = 0
    links: np.ndarray | None = None
    antennas: np.ndarray | None = None
    link_hits: np.ndarray | None = None


@runtime_checkable
class Source(Protocol):
    """A simulation the viewer can show; stepped and changed by the runner's thread only.

    Attributes:
        mode: ``"live"`` (a :class:`LiveSource`) or ``"replay"`` (a :class:`ReplaySource`).
        name: shown in the page; n: robots N; ctrl_dt: control period [s].
        model, data, terrain: the MuJoCo model and data and the models.terrain.Terrain of the
            scene (static geometry); slots: (N, 2) formation offsets [m]; goal: (2,) [m].
        batches: the instanced meshes of the bodies (empty: draw markers); body_ids: (B,) the
            bodies whose poses ``Frame.body_pos`` holds.
        generation: changes when the plant is rebuilt (the scene re-reads the geometry).
        chart_window: seconds of chart history [s].
        stopped: None while the run can go on, else why not.
    """

    mode: Literal["live", "replay"]
    name: str
    n: int
    ctrl_dt: float
    batches: list[Batch]
    body_ids: np.ndarray
    generation: int
    chart_window: float
    stopped: str | None

    @property
    def model(self): ...

    @property
    def data(self): ...

    @property
    def terrain(self): ...

    @property
    def slots(self) -> np.ndarray: ...

    @property
    def goal(self) -> np.ndarray: ...

    @property
    def t(self) -> float:
        """Simulated time [s]."""

    @property
    def counts(self) -> np.ndarray:
        """(N,) transmissions so far."""

    def can_step(self) -> bool:
        """True while :meth:`step` can advance."""

    def step(self) -> bool:
        """Advance one control period; False when it could not."""

    def frame(self) -> Frame:
        """The current state for the scene (copies)."""

    def chart_data(self) -> dict[str, np.ndarray]:
        """The chart window: ``t`` (K,), ``err``, ``counts``, ``eta`` (K, N), ``version``."""


@runtime_checkable
class LiveSource(Source, Protocol):
    """A live run the page can steer (``mode == "live"``)."""

    seed: int
    trigger_name: str
    compensate: bool
    hold: str
    loss: float
    delay: float
    amplitude: float
    frequency: float

    def reset(self, seed: int | None = None, trigger: str | None = None,
              hold: str | None = None, loss: float | None = None,
              delay: float | None = None) -> None:
        """Start again from t = 0 with the given changes: seed, trigger, hold ("zoh", "model"
        or "closed"), packet loss probability and delay [s] of the radio."""

    def set_compensation(self, on: bool) -> None:
        """Switch the law's -E1 dhat term."""

    def set_push(self, amplitude: float | None = None, frequency: float | None = None) -> None:
        """Change every robot's push: amplitude [N], frequency [rad/s]."""


@runtime_checkable
class ReplaySource(Source, Protocol):
    """A recorded run played back (``mode == "replay"``).

    ``note``: None, or what the page should say about the log (e.g. that it has no qpos and
    the robots are drawn as markers)."""

    path: Path
    trigger_name: str
    note: str | None

    @property
    def duration(self) -> float:
        """Time of the last logged step [s]."""

    def seek(self, t: float) -> None:
        """Jump to the logged step nearest to t [s]."""
