"""The robots' radio in MuJoCo: antennas, line-of-sight rays, and what the run keeps of it.

:class:`RadioLinks` is the link source the sampled loop calls every control step
(:class:`controllers.sim.loop.SampledLoop`, ``links=``): it reads every robot's antenna (the site
``robot{i}_antenna`` on the mast of models/robot.xml, 0.45 m above flat ground), casts, with
line of sight on, one ray per configured pair of robots whose distance the range could still
allow (``mujoco.mj_ray`` from one antenna towards the other, with only the geom group
:data:`models.scene.RADIO_BLOCK_GROUP` enabled: the terrain and the obstacles, not the
robots, not the payloads), and one per robot towards the base station if there is one. A hit
closer than the other end blocks the link; where it hit is kept for the pictures. The link
model itself (range, hysteresis, path loss) is :mod:`controllers.network.radio`.

What it keeps per step (:meth:`RadioLinks.log`, written to ``log.npz`` as ``radio_*`` arrays
when the radio is on): the links up (``radio_hears`` (K, N, N) bool ``[receiver, sender]``),
the pins up (``radio_pinned`` (K, N)), whether the leader reaches everyone
(``radio_rooted`` (K,)), the blocked segments and where their rays hit
(``radio_blocked`` (K, N, N), ``radio_hit`` (K, N, N, 3) float32, NaN where none), and the
antennas (``radio_antennas`` (K, N, 3) float32). :func:`radio_summary` is summary.json's
``radio``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from controllers.network.radio import Radio, RadioConfig
from models import robot_prefix
from models.scene import RADIO_BLOCK_GROUP

#: The antenna site's name in robot.xml (prefixed per robot in the scene).
ANTENNA_SITE = "antenna"


class RadioLinks:
    """The link source of a robot run (module docstring).

    Args:
        plant: the :class:`robots.plant.RobotPlant` (its model and data are read).
        config: the radio's :class:`controllers.network.radio.RadioConfig`.
        adjacency, pinning: the configured graph's weights (N, N) and pins (N,).

    Attributes:
        radio: the :class:`controllers.network.radio.Radio` (the sampled loop draws packet losses
            from it).
        rays: rays cast so far.
    """

    def __init__(self, plant, config: RadioConfig, adjacency: np.ndarray, pinning: np.ndarray):
        self.plant = plant
        self.config = config
        self.radio = Radio(config, adjacency, pinning)
        m = plant.model
        n = self.n = plant.n_agents
        self._sites = np.array([m.site(robot_prefix(i) + ANTENNA_SITE).id for i in range(n)])
        self._group = np.zeros(6, dtype=np.uint8)
        self._group[RADIO_BLOCK_GROUP] = 1
        allowed = self.radio.allowed | self.radio.allowed.T
        self._pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if allowed[i, j]]
        self._reach = self.radio.range + config.hysteresis  # no ray beyond what can be up
        self._geomid = np.zeros(1, dtype=np.int32)
        self.rays = 0
        self._hears: list[np.ndarray] = []
        self._pinned: list[np.ndarray] = []
        self._rooted: list[bool] = []
        self._blocked: list[np.ndarray] = []
        self._hit: list[np.ndarray] = []
        self._antennas: list[np.ndarray] = []
        self.last = None

    def antennas(self) -> np.ndarray:
        """(N, 3) the antennas' positions now [m]."""
        return self.plant.data.site_xpos[self._sites].copy()

    def _ray(self, a: np.ndarray, b: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Whether the segment a -> b (3,) is cut by the terrain or an obstacle, and where."""
        vec = b - a
        length = math.sqrt(float(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2]))
        if length <= 0.0:
            return False, None
        unit = vec / length
        self.rays += 1
        d = mujoco.mj_ray(self.plant.model, self.plant.data, a, unit, self._group, 1, -1,
                          self._geomid)
        if 0.0 <= d < length:
            return True, a + d * unit
        return False, None

    def sight(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(blocked (N, N) bool, hit (N, N, 3) [m] NaN where none, pin_blocked (N,) or None)
        for the antennas ``pts`` (N, 3): one ray per configured pair within reach."""
        n = self.n
        blocked = np.zeros((n, n), dtype=bool)
        hit = np.full((n, n, 3), np.nan)
        for i, j in self._pairs:
            dx, dy, dz = (pts[i] - pts[j]).tolist()
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            if dist > max(self._reach[i], self._reach[j]):
                continue  # out of range both ways: down whatever lies between
            cut, where = self._ray(pts[i], pts[j])
            if cut:
                blocked[i, j] = blocked[j, i] = True
                hit[i, j] = hit[j, i] = where
        pin_blocked = None
        base = self.config.base
        if base is not None:
            b = np.array(base, dtype=float)
            pin_blocked = np.zeros(n, dtype=bool)
            for i in range(n):
                pin_blocked[i] = self._ray(pts[i], b)[0]
        return blocked, hit, pin_blocked

    def __call__(self):
        """The links now (:class:`controllers.network.radio.Links`), kept in the run's history."""
        pts = self.antennas()
        if self.config.line_of_sight:
            blocked, hit, pin_blocked = self.sight(pts)
        else:
            blocked, hit, pin_blocked = None, None, None
        links = self.radio.update(pts, blocked, pin_blocked, hit)
        topo = links.topology
        self._hears.append(topo.hears)
        self._pinned.append(topo.pinned)
        self._rooted.append(topo.has_rooted_spanning_tree())
        self._blocked.append(links.in_range & ~links.clear)
        self._hit.append(links.hit.astype(np.float32))
        self._antennas.append(pts.astype(np.float32))
        self.last = links
        return links

    def log(self, steps: int) -> dict[str, np.ndarray]:
        """The ``radio_*`` arrays of the first ``steps`` control steps (module docstring)."""
        k = steps
        n = self.n
        if k == 0:
            return {}
        return {
            "radio_hears": np.array(self._hears[:k]).reshape(k, n, n),
            "radio_pinned": np.array(self._pinned[:k]).reshape(k, n),
            "radio_rooted": np.array(self._rooted[:k], dtype=bool),
            "radio_blocked": np.array(self._blocked[:k]).reshape(k, n, n),
            "radio_hit": np.array(self._hit[:k]).reshape(k, n, n, 3),
            "radio_antennas": np.array(self._antennas[:k]).reshape(k, n, 3),
        }


def _stretches(mask: np.ndarray, dt: float) -> list[float]:
    """Lengths [s] of the runs of True in ``mask`` (K,), each step ``dt`` [s] long."""
    out, run = [], 0
    for v in mask.tolist():
        if v:
            run += 1
        elif run:
            out.append(run * dt)
            run = 0
    if run:
        out.append(run * dt)
    return out


def radio_summary(links: RadioLinks, net, log: dict, ctrl_dt: float) -> dict:
    """summary.json's ``radio``: the links over the run.

    Keys: ``config`` (the radio's settings); ``switches`` (links that came up or went down
    between two control steps, after the hysteresis, summed over directed links) and
    ``pin_switches`` (the same for the links to the leader); ``uptime`` (per configured
    directed link ``"i<-j"``: the share of the run it was up); ``links_mean`` (directed links up,
    on average); ``rooted_share`` (share of the run with a spanning tree rooted at the leader)
    and ``longest_unrooted_s``; ``leader_unreachable_s`` (time during which no robot heard the
    leader); ``copies_lost_range``, ``copies_lost_sight``, ``copies_lost_channel`` (team
    totals of copies of broadcasts lost, by cause); ``broadcasts_forced_link_up`` and
    ``broadcasts_forced_change`` (what the link rules cost in messages); ``rays`` (cast).
    """
    from dataclasses import asdict

    hears = log.get("radio_hears")
    cfg = asdict(links.config)
    if hears is None or not len(hears):
        return {"config": cfg}
    pinned, rooted = log["radio_pinned"], log["radio_rooted"]
    k = len(hears)
    allowed = links.radio.allowed
    switches = int(np.count_nonzero(hears[1:] != hears[:-1]))
    pin_switches = int(np.count_nonzero(pinned[1:] != pinned[:-1]))
    up = hears.mean(axis=0)
    uptime = {f"{i}<-{j}": float(up[i, j]) for i, j in zip(*np.nonzero(allowed), strict=True)}
    unrooted = _stretches(~rooted, ctrl_dt)
    no_leader = ~pinned.any(axis=1)
    return {
        "config": cfg,
        "switches": switches,
        "pin_switches": pin_switches,
        "uptime": uptime,
        "links_mean": float(hears.sum(axis=(1, 2)).mean()),
        "rooted_share": float(rooted.mean()),
        "longest_unrooted_s": max(unrooted) if unrooted else 0.0,
        "unrooted_stretches": len(unrooted),
        "leader_unreachable_s": float(no_leader.sum() * ctrl_dt),
        "copies_lost_range": int(net.lost_range.sum()),
        "copies_lost_sight": int(net.lost_sight.sum()),
        "copies_lost_channel": int(net.lost_channel.sum()),
        "broadcasts_forced_link_up": int(net.forced_link_up.sum()),
        "broadcasts_forced_change": int(net.forced_change.sum()),
        "rays": int(links.rays),
        "steps": int(k),
    }
