"""The viewer's sources (see viewer.source): a live robot run and a replayed log.

:class:`SimSession` runs a scenario live (robots.run.build, one control period by
robots.step.step_once, as ``detc run`` does) and takes the GUI's changes: reset with a
seed, trigger mechanism, hold, packet loss and delay (each rebuilds the loop), push
amplitude and frequency, compensation.
:class:`ReplaySession` plays a ``log.npz`` written by ``detc run``. Both are stepped by the
runner's thread only (viewer.runner).
"""

from __future__ import annotations

import json
import math
import threading
import traceback
from pathlib import Path

import mujoco
import numpy as np

from controllers.errors import BadShape, BadValue, ConfigError, MissingKey, SimulationDiverged
from models.display import FLASH_SECONDS
from robots.plant import payload_qpos_address
from robots.result import consensus_error
from robots.run import build
from robots.step import step_once
from scenarios.robots import parse

from .geometry import Batch, body_batches
from .source import Frame

#: Default chart window [s] and sample period [s].
CHART_WINDOW = 20.0
CHART_DT = 0.05


class ChartHistory:
    """Ring buffer of chart samples: time, per-robot consensus error, transmissions, eta.

    Args:
        n: robots N.
        window: seconds kept [s]; sample_dt: seconds between samples [s].
    """

    def __init__(self, n: int, window: float = CHART_WINDOW, sample_dt: float = CHART_DT):
        self.n, self.window, self.sample_dt = n, float(window), float(sample_dt)
        self.capacity = int(math.ceil(window / sample_dt)) + 2
        self._lock = threading.Lock()
        self.version = 0  # changes with every append or clear (never repeats)
        self.clear()

    def clear(self) -> None:
        with self._lock:
            k, n = self.capacity, self.n
            self._t = np.zeros(k)
            self._err = np.zeros((k, n))
            self._cnt = np.zeros((k, n))
            self._eta = np.full((k, n), np.nan)
            self._size = 0
            self._head = 0  # next write slot
            self._next_t = -np.inf
            self.version += 1

    def due(self, t: float) -> bool:
        """True when a sample at time t [s] is due."""
        return t >= self._next_t - 1e-9

    def append(self, t: float, err, counts, eta) -> None:
        """Add one sample: t [s], err (N,) [m], counts (N,), eta (N,) (NaN when undefined)."""
        with self._lock:
            h = self._head
            self._t[h], self._err[h], self._cnt[h], self._eta[h] = t, err, counts, eta
            self._head = (h + 1) % self.capacity
            self._size = min(self._size + 1, self.capacity)
            self._next_t = t + self.sample_dt
            self.version += 1

    def data(self) -> dict[str, np.ndarray]:
        """The samples of the last ``window`` seconds, oldest first: ``t`` (K,), ``err``,
        ``counts``, ``eta`` (K, N)."""
        with self._lock:
            idx = (self._head - self._size + np.arange(self._size)) % self.capacity
            t = self._t[idx]
            keep = t >= (t[-1] - self.window - 1e-9) if len(t) else np.zeros(0, bool)
            idx = idx[keep]
            return {"t": self._t[idx].copy(), "err": self._err[idx].copy(),
                    "counts": self._cnt[idx].copy(), "eta": self._eta[idx].copy(),
                    "version": self.version}


def error_text(exc: BaseException) -> str:
    """``"TypeName: message"`` of an exception, as the page shows it."""
    return f"{type(exc).__name__}: {exc}"


class SimSession:
    """A live robot run the viewer can steer (a viewer.source.LiveSource). Used from the
    simulation thread only.

    Args:
        data: the scenario table (``scenarios.load(name)``); a copy is kept.
        robots, seed, trigger, compensate, hold: overrides as on the command line (None keeps
            the scenario's value).
        network: overrides of ``[network]`` keys (``loss``, ``delay`` [s], ...), as
            ``detc run --loss/--delay`` gives them.
        chart_window, chart_dt: chart history window and sample period [s].

    Attributes:
        sc, plant, loop: the current scenario, plant and loop (replaced on reset).
        trigger_name, seed, compensate, hold, loss, delay [s], amplitude [N], frequency
            [rad/s]: current settings, kept across resets.
        stopped: None while running, else the message of why the run stopped.
        generation: increases whenever the plant is rebuilt (the scene then re-reads the
            static geometry).
    """

    mode = "live"

    def __init__(self, data: dict, robots: int | None = None, seed: int | None = None,
                 trigger: str | None = None, compensate: bool | None = None,
                 hold: str | None = None, network: dict | None = None,
                 chart_window: float = CHART_WINDOW, chart_dt: float = CHART_DT):
        self._data = dict(data)
        self._robots = robots
        self._network = dict(network or {})
        sc = parse(self._data, robots=robots, seed=seed, mechanism=trigger,
                   compensate=compensate, hold=hold, network=self._network)
        self.trigger_name = sc.mechanism
        self.seed = sc.seed
        self.compensate = sc.compensate
        a, w = sc.plant_config.push.arrays(sc.n)[:2]
        self.amplitude = float(np.mean(a))
        self.frequency = float(np.mean(w))
        self._push_default = (self.amplitude, self.frequency)
        self.history = ChartHistory(sc.n, chart_window, chart_dt)
        self.chart_window = float(chart_window)
        self.generation = 0
        self._seq = 0
        self._build(sc)

    # -- building ------------------------------------------------------------------------
    def _build(self, sc) -> None:
        plant, loop = build(sc, self.trigger_name)
        self.sc, self.plant, self.loop = sc, plant, loop
        self.hold = sc.hold
        self.loss, self.delay = sc.channel.loss, sc.channel.delay
        self.n = sc.n
        self.name = sc.name
        self.ctrl_dt = sc.ctrl_dt
        self.batches: list[Batch] = body_batches(plant.model, sc.n)
        self.body_ids = np.array(sorted({b for bt in self.batches for b in bt.bodies}), int)
        self._payload_qadr = payload_qpos_address(plant.model)
        loop.law.compensate = bool(self.compensate)
        if (self.amplitude, self.frequency) != self._push_default:
            plant.disturbances.set_push(amplitude=self.amplitude, frequency=self.frequency,
                                        t=0.0)
        self.stopped: str | None = None
        self._flash_until = np.full(sc.n, -np.inf)
        self._fire = np.zeros(sc.n, bool)
        self._dhat = np.zeros((sc.n, 2))
        self._d_true = np.zeros((sc.n, 2))
        self.history.clear()
        self._sample()
        self.generation += 1

    @property
    def model(self):
        return self.plant.model

    @property
    def data(self):
        return self.plant.data

    @property
    def terrain(self):
        return self.plant.terrain

    @property
    def slots(self) -> np.ndarray:
        return self.plant.slots

    @property
    def goal(self) -> np.ndarray:
        return self.plant.goal

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return float(self.loop.t)

    @property
    def counts(self) -> np.ndarray:
        """(N,) transmissions so far."""
        return np.asarray(self.loop.network.counts).copy()

    def can_step(self) -> bool:
        return self.stopped is None

    # -- commands (simulation thread) ----------------------------------------------------
    def reset(self, seed: int | None = None, trigger: str | None = None,
              hold: str | None = None, loss: float | None = None,
              delay: float | None = None) -> None:
        """Start again from t = 0, rebuilding the scenario with the given changes (None
        keeps the current setting): seed, trigger, hold, packet loss probability, delay
        [s]. The radio's draws are seeded with the run's seed, so a reset with the same
        settings replays the same losses. Nothing changes when a value is refused.

        Raises:
            ConfigError: from the scenario reader (scenarios.robots.parse, the one place that
                validates them): an unknown trigger or hold, a seed, loss or delay it
                rejects (the message names the valid values).
        """
        network = dict(self._network)
        network.update({k: float(v) for k, v in (("loss", loss), ("delay", delay))
                        if v is not None})
        seed = self.seed if seed is None else int(seed)
        trigger = self.trigger_name if trigger is None else trigger
        sc = parse(self._data, robots=self._robots, seed=seed, mechanism=trigger,
                   compensate=self.compensate, hold=hold or self.hold, network=network)
        self.seed, self.trigger_name, self._network = seed, trigger, network
        self._build(sc)

    def set_compensation(self, on: bool) -> None:
        """Switch the -E1 dhat term of the law on or off (kept across resets)."""
        self.compensate = bool(on)
        self.loop.law.compensate = self.compensate

    def set_push(self, amplitude: float | None = None, frequency: float | None = None) -> None:
        """Change the pushes of every robot: amplitude [N], frequency [rad/s]."""
        self.plant.disturbances.set_push(amplitude=amplitude, frequency=frequency,
                                         t=self.plant.time)
        if amplitude is not None:
            self.amplitude = float(amplitude)
        if frequency is not None:
            self.frequency = float(frequency)

    # -- stepping ------------------------------------------------------------------------
    def step(self) -> bool:
        """One control period; False (and ``stopped`` set) when the run cannot go on."""
        if self.stopped is not None:
            return False
        try:
            step = step_once(self.plant, self.loop)
        except SimulationDiverged as exc:
            self.stopped = f"the run diverged: {exc}"
            return False
        except Exception as exc:  # noqa: BLE001 - shown in the page, the viewer lives on
            traceback.print_exc()
            self.stopped = f"t = {self.t:.2f} s: the simulation failed: {error_text(exc)}"
            return False
        row = step.row
        self._fire = np.asarray(row.fire, bool)
        self._flash_until[self._fire] = float(row.t) + FLASH_SECONDS
        self._dhat = np.asarray(row.dhat)[:, :2]
        self._d_true = row.d_true
        self.stopped = step.stopped
        if self.history.due(self.t):
            self._sample()
        self._seq += 1
        return self.stopped is None

    def _sample(self) -> None:
        t = self.t
        err = consensus_error(self.plant.true_state(), self.loop.leader(t))
        ts = np.asarray(self.loop.trigger.state)
        eta = ts[:, 0] if ts.ndim == 2 and ts.shape[1] > 0 else np.full(self.n, np.nan)
        self.history.append(t, err, self.loop.network.counts, eta)

    def chart_data(self) -> dict[str, np.ndarray]:
        return self.history.data()

    def frame(self) -> Frame:
        """The current state for the scene (copies)."""
        d = self.plant.data
        pos = self.plant.positions()
        qa = self._payload_qadr
        return Frame(
            seq=self._seq, t=self.t,
            body_pos=d.xpos[self.body_ids].copy(), body_quat=d.xquat[self.body_ids].copy(),
            positions=pos, heights=self.plant.terrain.height_at(pos),
            payload_pos=d.qpos[qa:qa + 3].copy(), payload_quat=d.qpos[qa + 3:qa + 7].copy(),
            x0=np.asarray(self.loop.leader(self.t), float),
            flash=self._flash_until > self.t + 1e-9, fire=self._fire.copy(),
            d_true=self._d_true.copy(), dhat=self._dhat.copy(), counts=self.counts,
            status=self.stopped, generation=self.generation, **self._radio(),
        )

    def _radio(self) -> dict:
        """The radio's part of a frame (none without a radio): the links of the last step."""
        links = self.loop.network.links
        if links is None:
            return {}
        cut = links.in_range & ~links.clear
        hits = links.hit[np.triu(cut | cut.T, 1)]
        return {"links": links.topology.hears.copy(), "antennas": links.points.copy(),
                "link_hits": hits[np.isfinite(hits).all(axis=1)]}


#: The arrays a replay needs in a log (see robots.run for the log's keys).
REPLAY_KEYS = ("t", "positions", "x0", "fire", "dhat", "d_true", "payload_xy", "x_true")


def log_path(path: str | Path) -> Path:
    """The ``log.npz`` of a run: ``path`` itself, or the one in the folder ``path``."""
    path = Path(path)
    return path / "log.npz" if path.is_dir() else path


def read_log(path: Path) -> dict[str, np.ndarray]:
    """Every array of the log at ``path``.

    Raises:
        BadValue: no such file, or not a readable npz.
        MissingKey: one of :data:`REPLAY_KEYS` missing.
    """
    if not path.exists():
        raise BadValue(f"no replay log {str(path)!r}")
    try:
        with np.load(path) as z:
            log = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001
        raise BadValue(f"{path}: not a readable log.npz: {error_text(exc)}") from None
    missing = [k for k in REPLAY_KEYS if k not in log]
    if missing:
        raise MissingKey(f"{path}: the log lacks {', '.join(missing)}; write it with "
                          "`detc run`")
    return log


def read_summary(path: Path) -> dict:
    """The ``summary.json`` beside the log at ``path`` ({} when there is none)."""
    sp = path.with_name("summary.json")
    return json.loads(sp.read_text()) if sp.exists() else {}


def run_scenario(summary: dict) -> dict:
    """The scenario table a run was made from: its source file when it still loads, else
    the preset it names (``transport`` when the summary names none)."""
    import scenarios

    src = summary.get("source") or summary.get("scenario") or "transport"
    try:
        return scenarios.load(src)
    except ConfigError:
        return scenarios.load(summary.get("scenario", "transport"))


class ReplaySession:
    """Plays a ``log.npz`` of ``detc run`` (a viewer.source.ReplaySource; see robots.run for
    the log's keys).

    The model is rebuilt from the run's scenario (``summary.json`` beside the log, or the
    scenario given): terrain, patches, slots and goal. The frame of logged step k (time
    ``t[k]``) writes the state at ``t[k]`` into its data (the ``qpos`` logged at the end of
    step k - 1; at k = 0 the rebuilt plant's settled start) and runs ``mj_kinematics``, so
    robots, wheels and payload are drawn at the recorded poses (``xpos``/``xquat``), as in
    the live view. A log without ``qpos`` (written
    before it was logged) falls back to markers at the logged controlled points and a level
    plank at ``payload_xy``, and :attr:`note` says so.

    Args:
        path: the log file, or the run folder that holds ``log.npz``.
        data: scenario table to rebuild the world from; None reads ``summary.json``.
        robots, seed: overrides (None: from summary.json).
        chart_window, chart_dt: chart window and sample period [s].

    Raises:
        BadValue: the log is missing, unreadable or empty, or has another team size than
            ``robots``.
        MissingKey: the log lacks an array of :data:`REPLAY_KEYS`.
        BadShape: its qpos is of another model than the scenario's.
        ConfigError: the scenario refused by its reader.
    """

    mode = "replay"

    def __init__(self, path: str | Path, data: dict | None = None, robots: int | None = None,
                 seed: int | None = None, chart_window: float = CHART_WINDOW,
                 chart_dt: float = CHART_DT):
        self.path = log_path(path)
        self.log = read_log(self.path)
        summary = read_summary(self.path)
        n = int(self.log["positions"].shape[1])
        if data is None:
            data = run_scenario(summary)
        if robots is not None and robots != n:
            raise BadValue(f"the log has {n} robots, --robots says {robots}")
        self._rebuild(data, n, seed if seed is not None else summary.get("seed"), summary)
        self._poses()
        self.generation = 1
        self._index_steps()
        self._chart_series(chart_window, chart_dt)
        self.k = 0
        self.stopped = None
        self._seq = 0

    # -- building ------------------------------------------------------------------------
    def _rebuild(self, data: dict, n: int, seed: int | None, summary: dict) -> None:
        """The run's world: its scenario for n robots, the plant at its settled start."""
        self.sc = parse(data, robots=n, seed=seed, mechanism=summary.get("trigger"))
        self.plant, _ = build(self.sc)
        self.n, self.name, self.ctrl_dt = n, f"{self.sc.name} (replay)", self.sc.ctrl_dt
        self.trigger_name = summary.get("trigger", self.sc.mechanism)
        self._qpos_start = self.plant.data.qpos.copy()  # the settled state at t = 0
        self._payload_qadr = payload_qpos_address(self.plant.model)
        self._plank_z = float(self.plant.data.qpos[self._payload_qadr + 2])

    def _poses(self) -> None:
        """What the frames draw: the bodies at the logged qpos, or (a log without qpos)
        markers, said in :attr:`note`."""
        self._qpos = self.log.get("qpos")
        self.note: str | None = None
        nq = self.plant.model.nq
        if self._qpos is None:
            self.note = ("this log has no qpos (written before the full state was logged): "
                         "robots are drawn as markers at the logged positions")
            self.batches: list[Batch] = []
            self.body_ids = np.zeros(0, int)
        elif self._qpos.ndim != 2 or self._qpos.shape[1] != nq:
            raise BadShape(f"{self.path}: the log's qpos has shape {self._qpos.shape}, the "
                           f"scenario {self.sc.name!r} rebuilt for it has nq = {nq}; give "
                           "the scenario the run used")
        else:
            self.batches = body_batches(self.plant.model, self.n)
            self.body_ids = np.array(sorted({b for bt in self.batches for b in bt.bodies}),
                                     int)

    def _index_steps(self) -> None:
        """The logged times [s] (K,), the transmissions so far and each robot's last
        broadcast time [s] at every step (K, N)."""
        self._t = np.asarray(self.log["t"], float)
        self.K = len(self._t)
        if self.K == 0:
            raise BadValue(f"{self.path}: the log is empty")
        fire = np.asarray(self.log["fire"], bool)
        self._counts = np.cumsum(fire, axis=0)
        self._last_fire_t = np.full((self.K, self.n), -np.inf)
        last = np.full(self.n, -np.inf)
        for k in range(self.K):
            last = np.where(fire[k], self._t[k], last)
            self._last_fire_t[k] = last

    def _chart_series(self, chart_window: float, chart_dt: float) -> None:
        """The charts' series at every step (K, N): consensus error [m] and eta (NaN for a
        rule without one); the window [s] and the stride of chart samples (every chart_dt
        [s])."""
        self._err = consensus_error(self.log["x_true"], self.log["x0"])
        ts = self.log.get("trigger_state")
        self._eta = (ts[:, :, 0] if ts is not None and ts.ndim == 3 and ts.shape[2] > 0
                     else np.full((self.K, self.n), np.nan))
        self._stride = max(1, int(round(chart_dt / self.ctrl_dt)))
        self.chart_window = chart_window

    model = property(lambda self: self.plant.model)
    data = property(lambda self: self.plant.data)
    terrain = property(lambda self: self.plant.terrain)
    slots = property(lambda self: np.asarray(self.log.get("slots", self.plant.slots)))
    goal = property(lambda self: np.asarray(self.log.get("goal", self.plant.goal)))

    @property
    def duration(self) -> float:
        """Time of the last logged step [s]."""
        return float(self._t[-1])

    @property
    def t(self) -> float:
        return float(self._t[self.k])

    @property
    def counts(self) -> np.ndarray:
        return self._counts[self.k].astype(int)

    def can_step(self) -> bool:
        return self.k < self.K - 1

    def step(self) -> bool:
        if self.k >= self.K - 1:
            return False
        self.k += 1
        self._seq += 1
        return True

    def seek(self, t: float) -> None:
        """Jump to the logged step nearest to t [s]."""
        self.k = int(np.clip(np.searchsorted(self._t, t - 1e-9), 0, self.K - 1))
        self._seq += 1

    def chart_data(self) -> dict[str, np.ndarray]:
        k = self.k
        k0 = int(np.searchsorted(self._t, self._t[k] - self.chart_window - 1e-9))
        idx = np.arange(k0, k + 1)[::-1][:: self._stride][::-1]
        return {"t": self._t[idx], "err": self._err[idx], "counts": self._counts[idx],
                "eta": self._eta[idx], "version": self._seq}

    def frame(self) -> Frame:
        k, lg = self.k, self.log
        pos = np.asarray(lg["positions"][k], float)
        ground = self.plant.terrain.height_at(pos)
        body_pos = body_quat = None
        if self._qpos is not None:
            m, d = self.plant.model, self.plant.data
            # row k's qpos is the state at the end of its period: the start of row k + 1
            d.qpos[:] = self._qpos[k - 1] if k > 0 else self._qpos_start
            mujoco.mj_kinematics(m, d)
            body_pos, body_quat = d.xpos[self.body_ids].copy(), d.xquat[self.body_ids].copy()
            qa = self._payload_qadr
            payload_pos, payload_quat = d.qpos[qa:qa + 3].copy(), d.qpos[qa + 3:qa + 7].copy()
        else:
            pxy = np.asarray(lg["payload_xy"][k], float)
            payload_pos = np.array([pxy[0], pxy[1], self._plank_z])
            payload_quat = np.array([1.0, 0.0, 0.0, 0.0])
        return Frame(
            seq=self._seq, t=self.t, body_pos=body_pos, body_quat=body_quat, positions=pos,
            heights=ground, payload_pos=payload_pos, payload_quat=payload_quat,
            x0=np.asarray(lg["x0"][k], float),
            flash=self._last_fire_t[k] > self._t[k] - FLASH_SECONDS,
            fire=np.asarray(lg["fire"][k], bool),
            d_true=np.asarray(lg["d_true"][k], float),
            dhat=np.asarray(lg["dhat"][k][:, :2], float), counts=self.counts,
            status=None, generation=self.generation, **self._radio(k),
        )

    def _radio(self, k: int) -> dict:
        """The radio's part of frame ``k``, from the log's ``radio_*`` arrays (if any)."""
        lg = self.log
        if "radio_hears" not in lg:
            return {}
        hit = np.asarray(lg["radio_hit"][k], float)
        cut = np.asarray(lg["radio_blocked"][k], bool)
        hits = hit[np.triu(cut | cut.T, 1)]
        return {"links": np.asarray(lg["radio_hears"][k], bool),
                "antennas": np.asarray(lg["radio_antennas"][k], float),
                "link_hits": hits[np.isfinite(hits).all(axis=1)]}
