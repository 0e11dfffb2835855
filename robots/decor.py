"""Decor drawn into the rendered scene each frame: forces, estimates, slip, leader, messages.

Nothing here is a body of the model: after ``mjv_updateScene`` has filled an ``MjvScene``,
:meth:`Decor.draw` appends visual-only geoms to ``scene.geoms`` (``mjv_initGeom`` and
``mjv_connector``) and recolours the tyres already there, so the physics never sees them and a
frame costs a few dozen extra geoms.

What a frame shows (per robot i, in its colour from :data:`ROBOT_RGBA` where it has one)
    * the gust on the chassis: an orange arrow ending at the robot, ``GUST_M_PER_N`` m per N;
    * the disturbance felt (red) and the observer's estimate (cyan), two arrows from the
      robot, ``DISTURBANCE_M_PER_MPS`` m per m/s (they coincide when the observer is right);
    * slip: each tyre from black (rolling) to red (``|slip ratio| >= SLIP_FULL_RED``);
    * the virtual leader (a gold disc and post, labelled) and the formation slots x0 + g + c_i
      (a disc in the robot's colour on the ground: the robot should sit on it);
    * a broadcast: a yellow ring under the robot and a line to each neighbour that hears it
      (the graph's adjacency), for as long as the caller flags it;
    * the ground patches' labels (kind and friction) at their centres;
    * on a radio (:mod:`robots.radio_link`): a line between the antennas of every two robots
      that hear each other now (green; cyan where only one hears the other), a grey line for
      a link that dropped in the last :data:`DROPPED_SECONDS`, and a red ball where the ray of
      a blocked link hit the ground or a rock.

The arrows are drawn above the payload (at ``arrow_z``), so no plank hides them.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

#: Robot colours (RGBA), cycled for larger teams; charts use the same ones.
ROBOT_RGBA = np.array([
    [0.20, 0.55, 1.00, 1.0],
    [1.00, 0.45, 0.20, 1.0],
    [0.30, 0.85, 0.35, 1.0],
    [0.85, 0.35, 0.90, 1.0],
    [0.95, 0.85, 0.25, 1.0],
    [0.40, 0.90, 0.90, 1.0],
    [0.95, 0.40, 0.55, 1.0],
    [0.65, 0.65, 0.65, 1.0],
])
GUST_RGBA = np.array([1.0, 0.55, 0.05, 1.0])
FELT_RGBA = np.array([0.95, 0.15, 0.15, 1.0])
ESTIMATE_RGBA = np.array([0.10, 0.85, 0.95, 1.0])
BROADCAST_RGBA = np.array([1.0, 0.9, 0.1, 0.55])
LINK_RGBA = np.array([1.0, 0.9, 0.1, 1.0])
LEADER_RGBA = np.array([0.95, 0.75, 0.1, 0.9])
TYRE_RGBA = np.array([0.08, 0.08, 0.08, 1.0])
SLIP_RGBA = np.array([1.0, 0.1, 0.05, 1.0])
RADIO_LINK_RGBA = np.array([0.2, 0.9, 0.35, 1.0])
RADIO_ONE_WAY_RGBA = np.array([0.2, 0.85, 0.95, 1.0])
RADIO_DROPPED_RGBA = np.array([0.55, 0.55, 0.55, 0.8])
RADIO_HIT_RGBA = np.array([0.95, 0.1, 0.1, 1.0])
#: How long a dropped link is drawn greyed [s].
DROPPED_SECONDS = 0.6
#: Arrow length per unit of gust force [m/N] (10 N: 0.4 m).
GUST_M_PER_N = 0.04
#: Arrow length per unit of disturbance velocity [m per m/s] (0.1 m/s: 0.3 m).
DISTURBANCE_M_PER_MPS = 3.0
#: Longest arrow drawn [m] (longer ones are cut to it).
MAX_ARROW_M = 0.8
#: |slip ratio| at which a tyre is fully red [-].
SLIP_FULL_RED = 0.5
#: Extra scene geoms Decor may add per robot, and for the rest (leader, labels).
GEOMS_PER_ROBOT = 6
GEOMS_FIXED = 8

_EYE = np.eye(3).ravel()


def robot_rgba(n: int) -> np.ndarray:
    """(n, 4) colours of robots 0..n-1 (:data:`ROBOT_RGBA` cycled)."""
    return ROBOT_RGBA[np.arange(n) % len(ROBOT_RGBA)]


def max_decor_geoms(n: int) -> int:
    """Scene geoms :meth:`Decor.draw` may add for a team of n robots (links: n (n - 1); the
    radio's lines and hits: n (n - 1) more)."""
    return GEOMS_FIXED + GEOMS_PER_ROBOT * n + 2 * n * (n - 1)


def slip_rgba(slip: np.ndarray) -> np.ndarray:
    """Tyre colours of slip ratios: (...,) -> (..., 4), black at 0, red at SLIP_FULL_RED."""
    a = np.clip(np.abs(np.asarray(slip, float)) / SLIP_FULL_RED, 0.0, 1.0)[..., None]
    return TYRE_RGBA + a * (SLIP_RGBA - TYRE_RGBA)


@dataclass
class DecorState:
    """What one frame shows (N robots; world frame, metres unless noted).

    Attributes:
        points: (N, 3) the robots' controlled points (chassis origins).
        gust: (N, 2) push force on each chassis [N].
        felt: (N, 2) disturbance felt, p' - (A x + u) [m/s].
        estimate: (N, 2) the observer's estimate E1 dhat_i [m/s].
        slip: (N, 2) slip ratio of the left and right wheel [-].
        leader: (2,) the virtual leader's point x0 + g.
        slots: (N, 2) the formation slots x0 + g + c_i.
        broadcast: (N,) bool, robots shown as broadcasting.
        antennas: (N, 3) the radio's antennas, or None (no radio: nothing drawn of it).
        hears: (N, N) bool, the links up now ``[receiver, sender]``.
        dropped: (N, N) bool, links that dropped recently (drawn grey).
        hits: (K, 3) where the rays of blocked links hit.
    """

    points: np.ndarray
    gust: np.ndarray
    felt: np.ndarray
    estimate: np.ndarray
    slip: np.ndarray
    leader: np.ndarray
    slots: np.ndarray
    broadcast: np.ndarray
    antennas: np.ndarray | None = None
    hears: np.ndarray | None = None
    dropped: np.ndarray | None = None
    hits: np.ndarray | None = None


class Decor:
    """Adds the decor of a :class:`DecorState` to a rendered scene.

    Args:
        model: the MjModel (for the tyre geom ids).
        tyre_geoms: (N, 2) geom ids of the left and right tyres.
        adjacency: (N, N) graph weights; a_ij > 0: i hears j's broadcasts (the hearers of
            j are column j; the same as row j for an undirected graph).
        ground_z: callable (K, 2) -> (K,) terrain height [m] (markers sit on the ground).
        labels: (text, (x, y)) pairs written on the ground (e.g. the patches).
        arrow_z: height of the arrows above the ground under the robot [m].
    """

    def __init__(self, model, tyre_geoms, adjacency, ground_z, labels=(), arrow_z: float = 0.45):
        self.model = model
        self.tyre_geoms = np.asarray(tyre_geoms, dtype=int).reshape(-1, 2)
        self.adjacency = np.asarray(adjacency, dtype=float)
        self.n = len(self.tyre_geoms)
        self.ground_z = ground_z
        self.arrow_z = float(arrow_z)
        self.rgba = robot_rgba(self.n)
        self._slot_rgba = self.rgba.copy()
        self._slot_rgba[:, 3] = 0.6  # the formation slots: the robot's colour, translucent
        self._hearers = [np.flatnonzero(self.adjacency[:, j] > 0) for j in range(self.n)]
        self._tyre_slot = {int(g): (i, s) for i, row in enumerate(self.tyre_geoms)
                           for s, g in enumerate(row)}
        lab = list(labels)
        self._labels = [(text, np.array([x, y, float(ground_z(np.array([[x, y]]))[0]) + 0.05]))
                        for text, (x, y) in lab]

    # -- low-level geoms ---------------------------------------------------------------------
    @staticmethod
    def _new(scene, gtype, size, pos, rgba, label: str = ""):
        if scene.ngeom >= scene.maxgeom:
            return None
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float), _EYE,
                            np.asarray(rgba, np.float32))
        g.category = mujoco.mjtCatBit.mjCAT_DECOR
        if label:
            g.label = label
        scene.ngeom += 1
        return g

    def _connector(self, scene, gtype, width, p0, p1, rgba):
        g = self._new(scene, gtype, [0, 0, 0], [0, 0, 0], rgba)
        if g is not None:
            mujoco.mjv_connector(g, gtype, width, np.asarray(p0, float), np.asarray(p1, float))

    def _arrow(self, scene, p0, p1, rgba, width=0.018):
        d = np.subtract(p1, p0)
        length = np.linalg.norm(d)
        if length > MAX_ARROW_M:  # start-up transients: keep the arrow in the picture
            p1 = p0 + d * (MAX_ARROW_M / length)
        if length > 1e-3:
            self._connector(scene, mujoco.mjtGeom.mjGEOM_ARROW, width, p0, p1, rgba)

    def _disc(self, scene, xy, z, radius, rgba, label=""):
        self._new(scene, mujoco.mjtGeom.mjGEOM_CYLINDER, [radius, 0.004, 0], [xy[0], xy[1], z],
                  rgba, label)

    # -- the frame ---------------------------------------------------------------------------
    def recolour_tyres(self, scene, slip: np.ndarray) -> None:
        """Colour the tyres already in ``scene`` by slip (N, 2)."""
        colours = slip_rgba(slip).astype(np.float32)
        geom_type = mujoco.mjtObj.mjOBJ_GEOM
        for k in range(scene.ngeom):
            g = scene.geoms[k]
            if g.objtype == geom_type:
                hit = self._tyre_slot.get(g.objid)
                if hit is not None:
                    g.rgba[:] = colours[hit]

    def draw(self, scene, s: DecorState) -> None:
        """Append the decor of ``s`` to ``scene`` (after mjv_updateScene)."""
        self.recolour_tyres(scene, s.slip)
        ground = self.ground_z(np.vstack([s.slots, s.leader[None], s.points[:, :2]]))
        n = self.n
        g_slot, g_lead, g_pts = ground[:n], ground[n], ground[n + 1:]
        lead = np.array([s.leader[0], s.leader[1], g_lead])
        self._disc(scene, s.leader, g_lead + 0.01, 0.12, LEADER_RGBA, "leader")
        self._connector(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.012, lead,
                        lead + [0, 0, self.arrow_z], LEADER_RGBA)
        for text, pos in self._labels:
            self._new(scene, mujoco.mjtGeom.mjGEOM_LABEL, [0.1, 0.1, 0.1], pos, [1, 1, 1, 1], text)
        top = np.column_stack([s.points[:, :2], g_pts + self.arrow_z])
        for i in range(n):
            self._disc(scene, s.slots[i], g_slot[i] + 0.012, 0.07, self._slot_rgba[i])
            gust = np.append(s.gust[i] * GUST_M_PER_N, 0.0)
            self._arrow(scene, top[i] - gust, top[i], GUST_RGBA, 0.025)
            hi = top[i] + [0, 0, 0.06]
            self._arrow(scene, hi, hi + np.append(s.felt[i] * DISTURBANCE_M_PER_MPS, 0.0),
                        FELT_RGBA)
            self._arrow(scene, hi, hi + np.append(s.estimate[i] * DISTURBANCE_M_PER_MPS, 0.0),
                        ESTIMATE_RGBA, 0.012)
            if s.broadcast[i]:
                self._disc(scene, s.points[i, :2], g_pts[i] + 0.015, 0.38, BROADCAST_RGBA)
                for j in self._hearers[i]:
                    if s.hears is not None and not s.hears[j, i]:
                        continue  # on a radio: only to those who hear it now
                    self._connector(scene, mujoco.mjtGeom.mjGEOM_LINE, 4, top[i], top[j],
                                    LINK_RGBA)
        if s.antennas is not None:
            self.draw_radio(scene, s)

    def draw_radio(self, scene, s: DecorState) -> None:
        """The radio's links between the antennas, dropped links greyed, and ray hits."""
        a, h = s.antennas, s.hears
        line = mujoco.mjtGeom.mjGEOM_LINE
        for i in range(self.n):
            for j in range(i + 1, self.n):
                if h[i, j] or h[j, i]:
                    rgba = RADIO_LINK_RGBA if h[i, j] and h[j, i] else RADIO_ONE_WAY_RGBA
                    self._connector(scene, line, 3, a[i], a[j], rgba)
                elif s.dropped is not None and (s.dropped[i, j] or s.dropped[j, i]):
                    self._connector(scene, line, 2, a[i], a[j], RADIO_DROPPED_RGBA)
        if s.hits is not None:
            for p in s.hits:
                self._new(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.05, 0, 0], p,
                          RADIO_HIT_RGBA)
