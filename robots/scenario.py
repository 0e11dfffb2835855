"""Read a robot scenario (``plant = "robots"``, e.g. the built-in ``transport``).

The scenario fixes the world (team, terrain, patches, pushes), the paper-form agents that drive
it (observer gains, coupling gains, graph, trigger) and the run settings. Every table rejects
unknown keys, naming the valid ones; physical values are validated by the models/robots
dataclasses, whose ``ValueError`` is re-raised as :class:`ConfigError` with the table named.

Observer design (the paper gives no recipe): the gains ``[G_i1; G_i2]`` place the poles of the
nominal error dynamics ``[[A, E1], [0, D0]] - [G1; G2] [C, E2]`` at ``[observer] poles``, with
``D0`` the nominal exosystem: a harmonic oscillator per planar axis at ``nominal_frequency``
(d = (dx, dy, qx, qy), ``dx' = w qx``, ``qx' = -w dx``). ``Dhat_i(0) = D0``, and the adaptive
law ``Dhat' = P ytilde dhat^T`` with ``P = adaptation * E2^T`` refines it online.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import place_poles

from controllers.channel import ChannelConfig
from controllers.errors import ConfigError
from controllers.gains import CouplingGains
from controllers.graph import GRAPH_KINDS, Graph
from controllers.hold import make_hold
from controllers.observer import ObserverGains
from controllers.system import LinearSystem
from controllers.triggers import TRIGGER_NAMES, Trigger, make_trigger
from scenarios import check_keys, check_seed, load, network_table, number, trigger_tables

from .paper_form import paper_matrices

TOP_KEYS = ("name", "description", "plant", "team", "leader", "scene", "terrain", "patches",
            "push", "drive", "sensors", "observer", "coupling", "trigger", "network", "run",
            "video", "_source")


#: The largest team a scenario may ask for (the scene is built per robot; 64 runs in real time).
MAX_ROBOTS = 1024


def nominal_exosystem(w: float) -> np.ndarray:
    """(4, 4) D0 for d = (dx, dy, qx, qy): one harmonic oscillator per axis at ``w`` [rad/s]."""
    D = np.zeros((4, 4))
    D[0, 2] = D[1, 3] = w
    D[2, 0] = D[3, 1] = -w
    return D


def design_observer(system: LinearSystem, D0: np.ndarray, poles, n: int,
                    adaptation: float) -> ObserverGains:
    """Pole-placement observer gains, the same for every robot."""
    n1, m = system.n1, system.m
    Aaug = np.block([[system.A, system.E1], [np.zeros((m, n1)), D0]])
    Caug = np.hstack([system.C, system.E2])
    poles = _floats(poles, "[observer] poles", f"a list of {n1 + m} numbers")
    if poles.shape != (n1 + m,):
        raise ConfigError(f"[observer] poles needs {n1 + m} values, got {poles.size}")
    if not np.all(np.isfinite(poles)) or np.any(poles >= 0):
        raise ConfigError(f"[observer] poles must be finite and negative, got {poles.tolist()}")
    try:
        with warnings.catch_warnings():  # a miss is checked below, by name
            warnings.simplefilter("ignore", UserWarning)
            placed = place_poles(Aaug.T, Caug.T, poles)
    except ValueError as exc:
        raise ConfigError(f"[observer] poles {poles.tolist()} cannot be placed: {exc}") from None
    got = np.sort_complex(placed.computed_poles)
    if not np.allclose(got, np.sort_complex(poles), rtol=1e-6, atol=1e-9):
        raise ConfigError(f"[observer] poles {poles.tolist()} cannot be placed with these "
                          f"sensors (placed at {np.round(got.real, 6).tolist()}); give poles "
                          "that differ, e.g. [-4, -5, -6, -7, -8, -9]")
    L = placed.gain_matrix.T
    G1, G2 = L[:n1], L[n1:]
    P = adaptation * system.E2.T
    return ObserverGains.from_values(system, n, G1, G2, P)


def _graph(team: dict, n: int, resized: bool = False) -> Graph:
    """The team's graph. ``resized``: the robot count was overridden (``--robots``); pinned
    robots that no longer exist are dropped then (robot 0 is pinned if none is left)."""
    kind = team.get("graph", "ring")
    pinned = team.get("pinned", [0])
    if not isinstance(pinned, list) or not all(isinstance(p, int) for p in pinned):
        raise ConfigError(f"[team] pinned must be a list of robot indices, got {pinned!r}")
    if resized:
        pinned = [p for p in pinned if 0 <= p < n] or [0]
    gamma = np.zeros(n)
    for p in pinned:
        if not 0 <= p < n:
            raise ConfigError(f"[team] pinned robot {p} is outside 0..{n - 1}")
        gamma[p] = number(team, "pinning_gain", "team", 1.0, positive=True)
    if isinstance(kind, list):
        if not all(isinstance(e, list) and len(e) == 2
                   and all(isinstance(i, int) and not isinstance(i, bool) for i in e)
                   for e in kind):
            raise ConfigError(f"[team] graph as a list must be edges [[i, j], ...] of robot "
                              f"indices, got {kind!r}")
        return Graph.from_edges(n, [tuple(e) for e in kind], gamma)
    if not isinstance(kind, str) or kind not in GRAPH_KINDS:
        raise ConfigError(f"[team] graph {kind!r} is unknown; valid: {', '.join(GRAPH_KINDS)}, "
                          "or a list of edges [[i, j], ...]")
    edges = GRAPH_KINDS[kind](n)
    return Graph.from_edges(n, edges, gamma)


@dataclass(frozen=True)
class TransportScenario:
    """A validated robot scenario; see the module docstring."""

    name: str
    plant_config: object  # robots.plant.PlantConfig
    system: LinearSystem
    graph: Graph
    observer: ObserverGains
    Dhat0: np.ndarray
    observer_substeps: int
    leader_offset: np.ndarray
    coupling: CouplingGains
    compensate: bool
    compensation_limit: float | None
    mechanism: str
    triggers: dict
    seconds: float
    ctrl_dt: float
    seed: int
    video: dict
    raw: dict
    hold: str = "zoh"
    channel: ChannelConfig = ChannelConfig()
    leader_omega: float | None = None  # [rad/s] when the leader circles the goal (A = w J)

    @property
    def n(self) -> int:
        return self.graph.n

    @property
    def leader_start(self) -> np.ndarray:
        """(2,) the leader's x0(0) = start - goal + offset [m] (task frame: the goal at 0)."""
        scene = self.plant_config.scene
        return np.subtract(scene.start, scene.goal) + self.leader_offset

    def make_hold(self):
        """The hold object of the scenario (the model hold uses the leader's ``A``; the
        closed hold also the law's graph and coupling gains)."""
        return make_hold(self.hold, self.system.A, self.graph, self.coupling)

    def trigger(self, name: str | None = None, **overrides) -> Trigger:
        name = self.mechanism if name is None else name
        params = dict(self.triggers.get(name, {}))
        params.update(overrides)
        return make_trigger(name, self.n, **params)


#: The 90-degree rotation J: ``A = omega J`` turns the leader counter-clockwise for omega > 0.
ROTATION = np.array([[0.0, -1.0], [1.0, 0.0]])


def leader_matrix(lead: dict) -> tuple[np.ndarray, float | None]:
    """The leader's (2, 2) ``A`` [1/s] from ``[leader]``, and ``omega`` [rad/s] (None unless set).

    One of three keys: ``a`` (``A = -a I``, the default 0.2: the leader converges to the
    goal), ``A`` (the matrix itself), or ``omega`` (``A = omega J``, J = :data:`ROTATION`:
    the leader circles the goal at ``omega`` on the circle through its start).
    """
    given = [k for k in ("a", "A", "omega") if k in lead]
    if len(given) > 1:
        raise ConfigError(f"[leader] gives {' and '.join(given)}; give one of a (A = -a I), "
                          "A (2 x 2) or omega (A = omega J)")
    if "omega" in lead:
        omega = number(lead, "omega", "leader")
        return omega * ROTATION, omega
    if "A" in lead:
        A = _floats(lead["A"], "[leader] A", "a 2 x 2 matrix")
        if A.shape != (2, 2) or not np.all(np.isfinite(A)):
            raise ConfigError(f"[leader] A must be a finite 2 x 2 matrix, got {lead['A']!r}")
        return A, None
    return -number(lead, "a", "leader", 0.2) * np.eye(2), None


def circle_limit(scene, offset=(0.0, 0.0)) -> tuple[float, float]:
    """(R, R_max) [m] of a circling leader: R = |start - goal + offset|, the radius the payload
    centre circles the goal at, and R_max the largest radius for which the payload and every
    robot's footprint stay on the heightfield all round the circle."""
    from models import robot_geometry

    geo = robot_geometry()
    reach = max(0.5 * math.hypot(*scene.payload_dims[:2]),
                float(np.linalg.norm(scene.slot_array, axis=1).max()) + geo.footprint_radius)
    hx, hy = scene.terrain_half_size
    gx, gy = scene.goal
    radius = float(np.linalg.norm(np.subtract(scene.start, scene.goal) + offset))
    return radius, min(hx - abs(gx), hy - abs(gy)) - reach


def check_circle(scene, offset) -> None:
    """ConfigError unless the circle of a circling leader fits on the terrain (see
    :func:`circle_limit`)."""
    radius, limit = circle_limit(scene, offset)
    if radius > limit:
        hx, hy = scene.terrain_half_size
        raise ConfigError(
            f"[leader] omega: the payload circles the goal {scene.goal} at radius "
            f"{radius:.3f} m (|start - goal + offset|), but the terrain [-{hx:g}, {hx:g}] x "
            f"[-{hy:g}, {hy:g}] m holds the payload and the robots only up to radius "
            f"{limit:.3f} m: move start closer to the goal or give [terrain] half_size")


def _floats(value, where: str, what: str) -> np.ndarray:
    """``value`` as a float array, or a ConfigError naming ``where`` and ``what`` it must be."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} must be {what}, got {value!r}") from None


def _pairs(value, where: str):
    arr = _floats(value, where, "a list of [x, y] pairs")
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where} must be a list of [x, y] pairs, got {value!r}")
    return tuple(map(tuple, arr.tolist()))


def parse(data: dict, robots: int | None = None, seed: int | None = None,
          seconds: float | None = None, mechanism: str | None = None,
          compensate: bool | None = None, hold: str | None = None,
          network: dict | None = None, camera: str | None = None,
          resolution: str | None = None) -> TransportScenario:
    """Validate a robot scenario table; the keyword arguments override it (command line).

    ``network``: overrides of ``[network]`` keys (e.g. ``{"loss": 0.2, "latency": 0.05}``);
    ``resolution`` is ``"WxH"`` [px] (both even, see :func:`parse_resolution`).
    """
    from models import Patch, SceneConfig, TerrainConfig
    from robots.disturbances import PushConfig
    from robots.plant import DriveConfig, PlantConfig
    from robots.sensors import SensorNoise

    check_keys(data, TOP_KEYS, "scenario")
    if data.get("plant") != "robots":
        raise ConfigError(f"scenario {data.get('name')!r} is not a robot scenario "
                          "(plant = \"robots\")")
    team = data.get("team", {})
    check_keys(team, ("robots", "graph", "pinned", "pinning_gain", "slots"), "team")
    n = robots if robots is not None else number(team, "robots", "team", 4, integer=True)
    if not 1 <= n <= MAX_ROBOTS:
        raise ConfigError(f"the team needs 1..{MAX_ROBOTS} robots, got {n}")
    lead = data.get("leader", {})
    check_keys(lead, ("a", "A", "omega", "offset"), "leader")
    offset = _floats(lead.get("offset", [0.0, 0.0]), "[leader] offset", "[dx, dy] in metres")
    if offset.shape != (2,) or not np.all(np.isfinite(offset)):
        raise ConfigError(f"[leader] offset must be [dx, dy] in metres, got {lead['offset']!r}")
    A, omega = leader_matrix(lead)
    system = paper_matrices(A)
    run = data.get("run", {})
    check_keys(run, ("seconds", "ctrl_dt", "seed", "video_fps", "video_width", "video_height"),
               "run")
    seed = (check_seed(seed, "--seed") if seed is not None
            else check_seed(number(run, "seed", "run", 0, integer=True), "[run] seed"))
    scene_t = data.get("scene", {})
    check_keys(scene_t, ("seed", "start", "goal", "sim_dt", "payload_size", "payload_mass",
                         "start_yaw"), "scene")
    terr = data.get("terrain", {})
    check_keys(terr, ("half_size", "resolution", "amplitude", "roughness", "n_modes",
                      "base_friction"), "terrain")
    patches = data.get("patches", [])
    if not isinstance(patches, list):
        raise ConfigError("[[patches]] must be an array of tables")
    try:
        pts = []
        for k, p in enumerate(patches):
            check_keys(p, ("kind", "center", "radius", "half_size", "friction", "rgba"),
                       f"patches[{k}]", required=("kind", "center"))
            pts.append(Patch(**{key: (tuple(v) if isinstance(v, list) else v)
                                for key, v in p.items()}))
        terrain = TerrainConfig(patches=tuple(pts), **{
            k: (tuple(v) if isinstance(v, list) else v) for k, v in terr.items()})
        slots = team.get("slots")
        scene = SceneConfig(
            n_robots=n, terrain=terrain,
            seed=check_seed(scene_t.get("seed", seed), "[scene] seed"),
            slots=None if slots in (None, "auto") else _pairs(slots, "[team] slots"),
            **{k: (tuple(v) if isinstance(v, list) else v) for k, v in scene_t.items()
               if k != "seed"},
        )
        push_t = data.get("push", {})
        check_keys(push_t, ("amplitude", "frequency", "phase", "direction"), "push")
        push = PushConfig(**{k: (tuple(v) if isinstance(v, list) else v)
                             for k, v in push_t.items()})
        drive_t = data.get("drive", {})
        check_keys(drive_t, ("kv", "max_wheel_speed", "max_wheel_torque"), "drive")
        sens_t = data.get("sensors", {})
        check_keys(sens_t, ("pos_std", "vel_std", "heading_std"), "sensors")
        ctrl_dt = number(run, "ctrl_dt", "run", 0.02, positive=True)
        plant_config = PlantConfig(scene=scene, A=tuple(map(tuple, A.tolist())), ctrl_dt=ctrl_dt,
                                   drive=DriveConfig(**drive_t), push=push,
                                   noise=SensorNoise(**sens_t), seed=seed)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"scenario {data.get('name')!r}: {exc}") from None
    graph = _graph(team, n, resized=robots is not None)
    ob = data.get("observer", {})
    check_keys(ob, ("poles", "nominal_frequency", "adaptation", "substeps"), "observer")
    w0 = number(ob, "nominal_frequency", "observer", 1.0)
    D0 = nominal_exosystem(w0)
    gains = design_observer(system, D0, ob.get("poles", [-2.0, -2.5, -3.0, -3.5, -4.0, -4.5]),
                            n, number(ob, "adaptation", "observer", 0.0))
    co = data.get("coupling", {})
    check_keys(co, ("k", "compensate", "compensation_limit"), "coupling")
    ks = co.get("k", 1.0)
    ks = ks if isinstance(ks, list) else [ks] * n
    if len(ks) != n:
        raise ConfigError(f"[coupling] k lists {len(ks)} gains for {n} robots")
    trig = data.get("trigger", {})
    triggers = trigger_tables(trig, n, extra=("mechanism",))
    mech = mechanism or trig.get("mechanism", "dynamic")
    if mech not in TRIGGER_NAMES:
        raise ConfigError(f"unknown trigger {mech!r}; valid triggers: {', '.join(TRIGGER_NAMES)}")
    t_probe = make_trigger(mech, n, **triggers.get(mech, {}))
    if ctrl_dt > t_probe.max_dt():
        raise ConfigError(f"[run] ctrl_dt = {ctrl_dt} s exceeds {t_probe.max_dt():.4g} s, the "
                          f"longest period for which the sampled {mech} rule keeps eta > 0")
    video = {
        "fps": number(run, "video_fps", "run", 30, integer=True, positive=True),
        "width": number(run, "video_width", "run", 640, integer=True, positive=True),
        "height": number(run, "video_height", "run", 480, integer=True, positive=True),
        "camera": video_camera(data.get("video", {}) if camera is None else {"camera": camera}),
    }
    if resolution is not None:
        video["width"], video["height"] = parse_resolution(resolution)
    if plant_config.scene.render_width < video["width"] or (
            plant_config.scene.render_height < video["height"]):
        try:
            plant_config = replace(plant_config, scene=replace(
                plant_config.scene, render_width=video["width"], render_height=video["height"]))
        except ValueError as exc:
            raise ConfigError(f"[run] video_width x video_height = {video['width']} x "
                              f"{video['height']}: {exc}") from None
    secs = seconds if seconds is not None else number(run, "seconds", "run", 20.0, positive=True)
    steps = secs / ctrl_dt if math.isfinite(secs) else math.nan
    if not (steps >= 1 - 1e-9 and abs(steps - round(steps)) <= 1e-6 * max(1.0, steps)):
        near = max(1, round(steps) if math.isfinite(steps) else 1) * ctrl_dt
        raise ConfigError(f"seconds = {secs} must be a positive multiple of ctrl_dt = {ctrl_dt} s "
                          f"(e.g. {near:g})")
    if omega is not None:
        check_circle(plant_config.scene, offset)
    hold_name, channel = network_table(data.get("network"), n, seed, hold=hold,
                                       **(network or {}))
    return TransportScenario(
        name=str(data.get("name", "robots")), plant_config=plant_config, system=system,
        graph=graph, observer=gains, Dhat0=np.broadcast_to(D0, (n, 4, 4)).copy(),
        observer_substeps=number(ob, "substeps", "observer", 2, integer=True, positive=True),
        leader_offset=offset,
        coupling=CouplingGains(ks),
        compensate=bool(co.get("compensate", True)) if compensate is None else compensate,
        compensation_limit=(number(co, "compensation_limit", "coupling", positive=True)
                            if "compensation_limit" in co else None),
        mechanism=mech, triggers=triggers, seconds=float(secs), ctrl_dt=ctrl_dt, seed=seed,
        video=video, raw=data, hold=hold_name, channel=channel, leader_omega=omega,
    )


def video_camera(table: dict) -> str:
    """The ``[video] camera`` of a scenario (default "follow"), validated."""
    from .video import CAMERAS

    check_keys(table, ("camera",), "video")
    cam = table.get("camera", "follow")
    if not isinstance(cam, str) or cam not in CAMERAS:
        raise ConfigError(f"[video] camera = {cam!r} is not a camera; valid: "
                          f"{', '.join(CAMERAS)}")
    return cam


#: Largest frame side accepted by --resolution [px].
MAX_RESOLUTION = 3840


def parse_resolution(text: str) -> tuple[int, int]:
    """``"WxH"`` -> (W, H) [px]; both even (H.264 yuv420p) and in 16..MAX_RESOLUTION."""
    parts = str(text).lower().split("x")
    try:
        w, h = (int(v) for v in parts)
    except ValueError:
        w = h = None
    if len(parts) != 2 or w is None:
        raise ConfigError(f"resolution {text!r} is not WxH in pixels, e.g. 640x480 or 1280x720")
    if not (16 <= w <= MAX_RESOLUTION and 16 <= h <= MAX_RESOLUTION) or w % 2 or h % 2:
        raise ConfigError(f"resolution {text!r}: width and height must be even numbers of "
                          f"pixels from 16 to {MAX_RESOLUTION}")
    return w, h


def load_transport(name_or_path="transport", **overrides) -> TransportScenario:
    return parse(load(name_or_path), **overrides)


def condition_report(sc: TransportScenario):
    """The paper's conditions for a parsed robot scenario (``detc check transport``)."""
    from controllers.conditions import check_all

    # Assumption 1 needs a bound d on ||D_i||. The robots' lumped disturbance is not an
    # exosystem at all; the check uses the observer's nominal D0 (the pushes' model), so the
    # verdicts are about that model, not a guarantee for the physics.
    d = float(np.linalg.norm(sc.Dhat0[0], 2))
    return check_all(sc.system, sc.graph, sc.observer, sc.coupling, d, sc.seconds,
                     sc.trigger("dynamic") if "dynamic" in sc.triggers else None)
