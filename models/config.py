"""Scene configuration, robot/payload geometry and the default formation layout.

Everything that ``models.scene`` needs to build a world is in :class:`SceneConfig`, a frozen
dataclass validated on construction: a bad value raises ``ValueError`` naming the field, the
value and the valid range.

Geometry of the robot and payload is measured from ``robot.xml`` / ``payload.xml`` once
(:func:`robot_geometry`, :func:`payload_geometry`), so the MJCF files are the single source
of truth for sizes.

Large teams: the default slots are a ring for 2..6 robots and a centred grid for 7 or more
(spacing = robot footprint diameter + 3 cm). The default payload grows to cover the slots
(never smaller than payload.xml's 1.2 x 1.2 m) and keeps payload.xml's mass per unit area
(10 kg per 1.44 m^2), so each robot carries a similar load for any N; N = 64 gives a
5.5 m square plank of ~210 kg. The default terrain is sized to the route plus a margin.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.errors import BadValue
from controllers.portable import atan2_scalar, mat, sin_cos

from .terrain import TerrainConfig, _pair

MODELS_DIR = Path(__file__).resolve().parent
ROBOT_XML = MODELS_DIR / "robot.xml"
PAYLOAD_XML = MODELS_DIR / "payload.xml"

#: Clearance added between neighbouring robots' footprints in the default layout [m].
SLOT_CLEARANCE = 0.03
#: Margin of ground around the route when the terrain is sized automatically [m].
TERRAIN_MARGIN = 2.0
MAX_PAYLOAD_SIDE = 6.0
"""Longest payload side the scene builds [m]: a plank beyond it is no longer the rigid board
that rests on the decks (and a team that needs one, more than 64 robots in the default slots,
runs far below real time on a small machine; ``detc bench transport`` measures N = 64)."""


@dataclass(frozen=True)
class RobotGeometry:
    """Dimensions of robot.xml, measured from the compiled model (chassis frame, x forward).

    Attributes:
        wheel_radius: [m].
        half_track: lateral distance from the robot centre line to each wheel [m].
        axle_offset: distance l from the wheel axle forward to the controlled point p
            (the chassis origin and deck centre) [m].
        ride_height: height of the chassis origin above flat ground [m].
        deck_top: height of the deck's top face above the chassis origin, lift at 0 [m].
        deck_travel: (lowest, highest) position of the deck lift [m].
        deck_half: (hx, hy) half extents of the deck [m].
        footprint_radius: radius around p of a circle containing the whole robot in plan [m].
        max_wheel_speed: actuator ctrlrange bound [rad/s].
        max_wheel_torque: actuator forcerange bound [N m].
        kv: velocity-actuator gain [N m s/rad].
        wheel_inertia: wheel spin inertia incl. the motor's reflected armature [kg m^2].
        mass: total mass [kg].
    """

    wheel_radius: float
    half_track: float
    axle_offset: float
    ride_height: float
    deck_top: float
    deck_travel: tuple[float, float]
    deck_half: tuple[float, float]
    footprint_radius: float
    max_wheel_speed: float
    max_wheel_torque: float
    kv: float
    wheel_inertia: float
    mass: float

    @property
    def deck_radius(self) -> float:
        """Radius of the deck's circumscribed circle [m] (the deck turns with the robot)."""
        hx, hy = self.deck_half
        return math.sqrt(hx * hx + hy * hy)  # not libm's hypot: the same bits everywhere


@dataclass(frozen=True)
class PayloadGeometry:
    """payload.xml's plank: full sizes (sx, sy, sz) [m] and mass [kg]."""

    size: tuple[float, float, float]
    mass: float


def _geom_plan_corners(model, data, gid: int) -> np.ndarray:
    """(8, 2) xy of the corners of geom gid's bounding box, in the world frame."""
    center, half = model.geom_aabb[gid, :3], model.geom_aabb[gid, 3:]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    local = center + signs * half
    world = data.geom_xpos[gid] + mat(local, data.geom_xmat[gid].reshape(3, 3).T)
    return world[:, :2]


@functools.cache
def robot_geometry(path: str = str(ROBOT_XML)) -> RobotGeometry:
    """Measure a robot MJCF (default models/robot.xml), standing at its qpos0."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    chassis = m.body("chassis").id
    wl = m.body("wheel_left")
    wheel_r = float(m.geom("wheel_left").size[0])
    origin = d.xpos[chassis, :2]
    corners = np.concatenate(
        [
            _geom_plan_corners(m, d, g)
            for g in range(m.ngeom)
            if m.geom_bodyid[g] != 0 and m.geom_group[g] != 3  # group 3: hidden wheel spheres
        ]
    )
    deck = m.geom("deck")
    lift = m.joint("deck_lift")
    wl_dof = m.joint("wheel_left").dofadr[0]
    act = m.actuator("wheel_left")
    return RobotGeometry(
        wheel_radius=wheel_r,
        half_track=float(abs(wl.pos[1])),
        axle_offset=float(-wl.pos[0]),
        ride_height=wheel_r - float(wl.pos[2]),
        deck_top=float(d.geom_xpos[deck.id, 2] + deck.size[2] - d.xpos[chassis, 2]),
        deck_travel=(float(lift.range[0]), float(lift.range[1])),
        deck_half=(float(deck.size[0]), float(deck.size[1])),
        footprint_radius=float(np.linalg.norm(corners - origin, axis=1).max()),
        max_wheel_speed=float(act.ctrlrange[1]),
        max_wheel_torque=float(act.forcerange[1]),
        kv=float(act.gainprm[0]),
        wheel_inertia=float(m.dof_armature[wl_dof] + m.body_inertia[wl.id, 1]),
        mass=float(m.body_subtreemass[chassis]),
    )


@functools.cache
def payload_geometry(path: str = str(PAYLOAD_XML)) -> PayloadGeometry:
    """Measure the payload MJCF (default models/payload.xml)."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(path)
    g = m.geom("plank")
    return PayloadGeometry(
        size=tuple(float(2 * s) for s in g.size),
        mass=float(m.body_subtreemass[m.body("plank").id]),
    )


def default_slots(n: int, spacing: float | None = None) -> np.ndarray:
    """Default formation offsets c_i of n robots around the payload centre.

    One robot sits at the centre; 2..6 robots on a ring whose neighbours are ``spacing``
    apart (symmetric about the x axis); 7 or more on a grid of ceil(sqrt(n)) columns with
    each row centred.

    Args:
        n: number of robots, >= 1.
        spacing: distance between neighbouring slots [m]; default = robot footprint
            diameter + SLOT_CLEARANCE.
    Returns:
        (n, 2) offsets [m] in the world (task) frame.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise BadValue(f"n (number of robots) must be an int >= 1, got {n!r}")
    if spacing is None:
        spacing = 2 * robot_geometry().footprint_radius + SLOT_CLEARANCE
    if n == 1:
        return np.zeros((1, 2))
    if n <= 6:
        radius = spacing / (2 * float(sin_cos(math.pi / n)[0]))
        offset = math.pi / n if n % 2 == 0 else 0.0
        ang = offset + 2 * math.pi * np.arange(n) / n
        s, c = sin_cos(ang)
        return radius * np.stack([c, s], 1)
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    out = []
    for r in range(rows):
        k = min(cols, n - r * cols)
        xs = (np.arange(k) - (k - 1) / 2) * spacing
        y = ((rows - 1) / 2 - r) * spacing
        out += [(-y, x) for x in xs]  # rows across the x (driving) axis
    return np.array(out, dtype=float)


def auto_payload_dims(slots: np.ndarray) -> tuple[float, float, float]:
    """Full payload sizes (sx, sy, sz) [m] of the automatic payload over ``slots`` (N, 2):
    payload.xml's plank, grown to cover every deck with 2 cm to spare, in whole centimetres."""
    base = payload_geometry().size
    need = 2 * (np.abs(slots).max(axis=0) + robot_geometry().deck_radius + 0.02)
    need = np.ceil(need * 100 - 1e-9) / 100  # whole centimetres
    return (max(base[0], float(need[0])), max(base[1], float(need[1])), base[2])


@functools.cache
def max_default_team() -> int:
    """Largest team whose default slots fit under a payload of :data:`MAX_PAYLOAD_SIDE`."""
    n = 1
    while max(auto_payload_dims(default_slots(n + 1))[:2]) <= MAX_PAYLOAD_SIDE + 1e-9:
        n += 1
    return n


@dataclass(frozen=True)
class PayloadSpec:
    """One of several payloads (``SceneConfig.payloads``): a plank carried by some robots.

    Attributes:
        robots: the indices of the robots under it (each robot carries one payload).
        offset: (x, y) its centre from the team's formation centre [m] (the payload is
            delivered when its centre is within the tolerance of ``goal + offset``).
        size: full sizes (sx, sy, sz) [m]; None: payload.xml's plank grown to cover its
            robots' slots.
        mass: [kg]; None: payload.xml's areal density times its area.
    """

    robots: tuple[int, ...]
    offset: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float, float] | None = None
    mass: float | None = None

    def __post_init__(self):
        rob = tuple(self.robots)
        if not rob or not all(isinstance(i, int | np.integer) and not isinstance(i, bool)
                              and i >= 0 for i in rob):
            raise BadValue(f"a payload's robots must be a non-empty list of robot indices, "
                           f"got {self.robots!r}")
        object.__setattr__(self, "robots", tuple(int(i) for i in rob))
        object.__setattr__(self, "offset", _pair(self.offset, "payload offset"))
        if self.size is not None:
            ps = np.asarray(self.size, dtype=float).reshape(-1)
            if ps.shape != (3,) or not np.all(np.isfinite(ps)) or np.any(ps <= 0):
                raise BadValue(f"payload size must be three sizes (sx, sy, sz) > 0 m, got "
                               f"{self.size!r}")
            object.__setattr__(self, "size", tuple(ps.tolist()))
        if self.mass is not None:
            _finite("payload mass", self.mass, lambda v: v > 0, "> 0 kg")


@dataclass(frozen=True)
class Plank:
    """A payload as the scene builds it: ``offset`` (2,) [m] from the formation centre,
    full ``dims`` (sx, sy, sz) [m], ``kg``, and the ``robots`` under it."""

    offset: tuple[float, float]
    dims: tuple[float, float, float]
    kg: float
    robots: tuple[int, ...]


def _finite(name, value, ok, valid: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise BadValue(f"{name} must be a number {valid}, got {value!r}") from exc
    if not (math.isfinite(v) and ok(v)):
        raise BadValue(f"{name} must be {valid}, got {value!r}")
    return v


@dataclass(frozen=True)
class SceneConfig:
    """Everything that defines a scene. Frozen and validated; ``None`` fields are automatic.

    Attributes:
        n_robots: team size N, >= 1.
        seed: seed of the terrain bumps (and of anything random in the scene).
        terrain: ground parameters, see :class:`models.terrain.TerrainConfig`.
        slots: (N, 2) formation offsets c_i of the robots' controlled points (= deck
            centres) from the payload centre, world frame [m]; None -> :func:`default_slots`.
        start: (x, y) payload centre at t = 0 [m].
        goal: (x, y) goal g of the payload centre [m].
        start_yaw: initial heading of every robot [rad]; None -> facing the goal.
        sim_dt: physics time step [s], in (0, 0.01].
        payload_size: full sizes (sx, sy, sz) [m]; None -> payload.xml's plank, grown to
            cover the slots.
        payload_mass: [kg], > 0; None -> payload.xml's areal density times the area.
        render_width, render_height: offscreen buffer size [px] (>= 64).
        payloads: several payloads (:class:`PayloadSpec`, each over some robots, every robot
            under exactly one), or None: one payload over the whole team, sized and weighed
            by ``payload_size`` and ``payload_mass`` (which then must be None).
    """

    n_robots: int = 4
    seed: int = 0
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    slots: tuple[tuple[float, float], ...] | None = None
    start: tuple[float, float] = (-2.5, 0.0)
    goal: tuple[float, float] = (2.5, 0.0)
    start_yaw: float | None = None
    sim_dt: float = 0.002
    payload_size: tuple[float, float, float] | None = None
    payload_mass: float | None = None
    render_width: int = 640
    render_height: int = 480
    payloads: tuple[PayloadSpec, ...] | None = None

    def __post_init__(self):
        if not (isinstance(self.n_robots, (int, np.integer)) and self.n_robots >= 1):
            raise BadValue(f"n_robots must be an int >= 1, got {self.n_robots!r}")
        if not isinstance(self.terrain, TerrainConfig):
            raise BadValue(f"terrain must be a TerrainConfig, got {type(self.terrain)}")
        object.__setattr__(self, "start", _pair(self.start, "start"))
        object.__setattr__(self, "goal", _pair(self.goal, "goal"))
        _finite("sim_dt", self.sim_dt, lambda v: 0 < v <= 0.01, "in (0, 0.01] s")
        if self.start_yaw is not None:
            _finite("start_yaw", self.start_yaw, lambda v: True, "a finite angle [rad]")
        for name in ("render_width", "render_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and 64 <= v <= 8192):
                raise BadValue(f"{name} must be an int in [64, 8192] px, got {v!r}")
        if self.slots is not None:
            arr = np.asarray(self.slots, dtype=float)
            if arr.shape != (self.n_robots, 2) or not np.all(np.isfinite(arr)):
                raise BadValue(
                    f"slots must be finite with shape (n_robots, 2) = ({self.n_robots}, 2), "
                    f"got shape {arr.shape}"
                )
            object.__setattr__(self, "slots", tuple(map(tuple, arr.tolist())))
        if self.payload_size is not None:
            ps = np.asarray(self.payload_size, dtype=float).reshape(-1)
            if ps.shape != (3,) or not np.all(np.isfinite(ps)) or np.any(ps <= 0):
                raise BadValue(
                    f"payload_size must be three sizes (sx, sy, sz) > 0 m, "
                    f"got {self.payload_size!r}"
                )
            object.__setattr__(self, "payload_size", tuple(ps.tolist()))
        if self.payload_mass is not None:
            _finite("payload_mass", self.payload_mass, lambda v: v > 0, "> 0 kg")
        if self.payloads is not None:
            self._check_payloads()
        self._check_payload_side()
        self._check_slots()
        self._check_route()

    def _check_payloads(self):
        pays = tuple(self.payloads)
        if not pays or not all(isinstance(p, PayloadSpec) for p in pays):
            raise BadValue("payloads must be a non-empty list of PayloadSpec")
        if self.payload_size is not None or self.payload_mass is not None:
            raise BadValue("give each payload its size and mass in payloads, not payload_size "
                           "or payload_mass")
        owner = {}
        for k, p in enumerate(pays):
            for i in p.robots:
                if i >= self.n_robots:
                    raise BadValue(f"payload {k} names robot {i}, outside the team "
                                   f"0..{self.n_robots - 1}")
                if i in owner:
                    raise BadValue(f"robot {i} is under payloads {owner[i]} and {k}: each "
                                   "robot carries one")
                owner[i] = k
        missing = sorted(set(range(self.n_robots)) - set(owner))
        if missing:
            raise BadValue(f"robots {missing} are under no payload: every robot carries one")
        object.__setattr__(self, "payloads", pays)

    def planks(self) -> tuple[Plank, ...]:
        """The payloads the scene builds, in order (one over the whole team by default)."""
        if self.payloads is None:
            return (Plank((0.0, 0.0), self.payload_dims, self.payload_kg,
                          tuple(range(self.n_robots))),)
        pg = payload_geometry()
        slots = self.slot_array
        out = []
        for p in self.payloads:
            local = slots[list(p.robots)] - np.asarray(p.offset)
            dims = p.size if p.size is not None else auto_payload_dims(local)
            kg = (float(p.mass) if p.mass is not None
                  else round(pg.mass * (dims[0] * dims[1]) / (pg.size[0] * pg.size[1]), 3))
            out.append(Plank(p.offset, dims, kg, p.robots))
        return tuple(out)

    # -- resolved values -------------------------------------------------------------------
    @property
    def slot_array(self) -> np.ndarray:
        """(N, 2) formation offsets c_i [m]."""
        if self.slots is None:
            return default_slots(self.n_robots)
        return np.array(self.slots, dtype=float)

    @property
    def payload_dims(self) -> tuple[float, float, float]:
        """Full payload sizes (sx, sy, sz) [m] (of the first payload when there are several)."""
        if self.payloads is not None:
            return self.planks()[0].dims
        if self.payload_size is not None:
            return self.payload_size
        return auto_payload_dims(self.slot_array)

    @property
    def payload_kg(self) -> float:
        """Payload mass [kg] (of the first payload when there are several)."""
        if self.payloads is not None:
            return self.planks()[0].kg
        if self.payload_mass is not None:
            return float(self.payload_mass)
        pg = payload_geometry()
        sx, sy, _ = self.payload_dims
        return round(pg.mass * (sx * sy) / (pg.size[0] * pg.size[1]), 3)

    @property
    def yaw0(self) -> float:
        """Initial heading of the robots [rad]."""
        if self.start_yaw is not None:
            return float(self.start_yaw)
        dx, dy = np.subtract(self.goal, self.start)
        return atan2_scalar(dy, dx) if (dx or dy) else 0.0

    def circle_limit(self, offset=(0.0, 0.0)) -> tuple[float, float]:
        """(R, R_max) [m] of a leader that circles the goal: R = |start - goal + offset|, the
        radius the payload centre circles the goal at, and R_max the largest radius for which
        the payload and every robot's footprint stay on the heightfield all round the
        circle."""
        geo = robot_geometry()
        reach = max(0.5 * math.hypot(*self.payload_dims[:2]),
                    float(np.linalg.norm(self.slot_array, axis=1).max()) + geo.footprint_radius)
        hx, hy = self.terrain_half_size
        gx, gy = self.goal
        radius = float(np.linalg.norm(np.subtract(self.start, self.goal) + offset))
        return radius, min(hx - abs(gx), hy - abs(gy)) - reach

    @property
    def terrain_half_size(self) -> tuple[float, float]:
        """(hx, hy) of the heightfield [m]: the configured one, or route + margin."""
        if self.terrain.half_size is not None:
            return self.terrain.half_size
        hx = hy = 0.0
        for pl in self.planks():
            sx, sy = pl.dims[:2]
            reach = 0.5 * math.sqrt(sx * sx + sy * sy) + TERRAIN_MARGIN
            pts = np.abs(np.array([self.start, self.goal]) + np.asarray(pl.offset))
            px, py = pts.max(axis=0) + reach
            hx, hy = max(hx, float(px)), max(hy, float(py))
        return (max(3.0, math.ceil(2 * hx) / 2), max(3.0, math.ceil(2 * hy) / 2))

    # -- validation ------------------------------------------------------------------------
    def _check_payload_side(self):
        if self.payloads is not None:
            for k, pl in enumerate(self.planks()):
                if max(pl.dims[:2]) > MAX_PAYLOAD_SIDE + 1e-9:
                    raise BadValue(f"payload {k} is {pl.dims[0]:.2f} x {pl.dims[1]:.2f} m, "
                                   f"larger than the largest payload the scene builds "
                                   f"({MAX_PAYLOAD_SIDE:g} m a side)")
            return
        sx, sy, _ = self.payload_dims
        if max(sx, sy) <= MAX_PAYLOAD_SIDE + 1e-9:
            return
        what = "payload_size" if self.payload_size is not None else (
            f"{self.n_robots} robots in the default slots need a payload of")
        raise BadValue(
            f"{what} {sx:.2f} x {sy:.2f} m, larger than the largest payload the scene builds "
            f"({MAX_PAYLOAD_SIDE:g} m a side); at most {max_default_team()} robots fit under it "
            "in the default slots"
        )

    def _check_slots(self):
        geo = robot_geometry()
        c = self.slot_array
        min_sep = 2 * geo.footprint_radius
        if len(c) > 1:
            diff = c[:, None, :] - c[None, :, :]
            dist = np.linalg.norm(diff, axis=2) + np.eye(len(c)) * 1e9
            i, j = np.unravel_index(np.argmin(dist), dist.shape)
            if dist[i, j] < min_sep - 1e-9:
                raise BadValue(
                    f"slots {min(i, j)} and {max(i, j)} overlap: they are {dist[i, j]:.3f} m "
                    f"apart, robots need >= {min_sep:.3f} m (2 x footprint radius "
                    f"{geo.footprint_radius:.3f} m)"
                )
        for pl in self.planks():
            sx, sy, _ = pl.dims
            lim = np.array([sx / 2, sy / 2]) - geo.deck_radius
            idx = np.array(pl.robots)
            local = c[idx] - np.asarray(pl.offset)
            bad = idx[np.any(np.abs(local) > lim + 1e-9, axis=1)]
            if len(bad):
                k = bad[0]
                raise BadValue(
                    f"slot {k} at ({c[k, 0]:.3f}, {c[k, 1]:.3f}) m does not fit under the "
                    f"{sx:.2f} x {sy:.2f} m payload: each deck (radius {geo.deck_radius:.3f} "
                    f"m) must lie under it, so |x| <= {lim[0]:.3f} and |y| <= {lim[1]:.3f} m "
                    "from the payload's centre"
                )

    def _check_route(self):
        hx, hy = self.terrain_half_size
        for pl in self.planks():
            sx, sy = pl.dims[:2]
            reach = 0.5 * math.sqrt(sx * sx + sy * sy)
            ox, oy = pl.offset
            for name, (x, y) in (("start", self.start), ("goal", self.goal)):
                x, y = x + ox, y + oy
                if abs(x) + reach > hx or abs(y) + reach > hy:
                    raise BadValue(
                        f"{name} ({x:.2f}, {y:.2f}) m puts the payload (half diagonal "
                        f"{reach:.2f} m) off the terrain [-{hx:.2f}, {hx:.2f}] x "
                        f"[-{hy:.2f}, {hy:.2f}] m"
                    )
