"""The broadcast medium on a graph that changes: what each robot holds of the robots it hears.

:class:`controllers.network.fixed.Network` serves a fixed graph. When a radio decides the links
every step (:mod:`controllers.network.radio`), :class:`SwitchingNetwork` takes its place in the
sampled loop. Every receiver keeps its own copy of each sender (``views[i, j]``, carried on
by the hold), and the law of robot i sums over the neighbours **in force** for it now: the
senders j that i hears (``in_force[i, j]``). The rules (docs/holds-and-radio.md, "Switching
links", with the measurements that chose them):

* **A newly heard neighbour** (a link that came up after being out of force) counts only once
  i holds a copy of j sent after the link came up: under ``link_up = "wait"`` that is j's next
  broadcast, whenever its trigger fires; under ``link_up = "broadcast"`` (the default) the
  link-up makes j broadcast at once (j's radio learns its new receiver from i's beacon: both
  ends of a link know it is up).
* **A neighbour whose link dropped** leaves the sum after ``link_timeout`` seconds (0.5 s by
  default; 0: at once; during the timeout i keeps using its last copy, carried on by the
  hold, and a link back within it keeps that copy).
  Its weight is simply gone (``renormalise = false``, the default: ``q_i`` falls), or the
  remaining weights are scaled so that ``sum_j a_ij`` stays as configured
  (``renormalise = true``). The leader's pin is live (the base station broadcasts the leader
  itself); it is in force while its link is up.
* **A broadcast carries what the closed hold needs** to predict its sender: the estimate,
  the pull point ``r_i`` from the neighbours in force for the sender now, and its degree in
  force ``q_i``; each copy keeps the ``q_i`` it came with. When the sender's neighbourhood in
  force changes (a neighbour or the pin gained or lost), its holders' prediction is wrong;
  the sender carries its own copy on exactly as they do, so that error is in its ``eps_i``
  and its trigger answers it (the default). With ``announce = true`` it broadcasts at once
  instead (the closed hold only).

Counted per link ``[receiver, sender]``: copies delivered, and copies lost to range (the link
was out of range), to line of sight (in range, blocked), and to the channel (the path-loss
packet error rate, and the channel's own loss); and the broadcasts the link-up and the
neighbourhood rules forced. Copies of a sender whose radio failed are not sent (as in
:class:`~controllers.network.fixed.Network`).
"""

from __future__ import annotations

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph
from controllers.law.consensus import disagreement_weighted
from controllers.network.channel import Channel, ChannelConfig
from controllers.network.holds import Hold, ZeroOrderHold
from controllers.network.medium import Medium
from controllers.network.radio import Links, Radio
from controllers.portable import exp


class SwitchingNetwork(Medium):
    """Last broadcasts of N followers over links that come and go (module docstring).

    Args:
        graph: the configured graph: the links allowed and their weights ``a_ij``.
        xhat0: (N, n1) the estimates broadcast at t = 0 (delivered over every link up at 0).
        hold: the hold (default zero-order).
        channel: the channel's own loss, delay and failure on top of the radio (default none).
        x0: (n1,) the leader at t = 0 (needed by the closed hold).
        radio: the :class:`controllers.network.radio.Radio` whose draws decide the packet errors.
        links: the links at t = 0.

    Attributes:
        counts: (N,) broadcasts sent after t = 0; instants: per agent, its send times [s].
        lost_range, lost_sight, lost_channel: (N, N) copies lost per link, by cause.
        forced_link_up, forced_change: (N,) broadcasts forced by a new receiver and by a
            change of the sender's neighbourhood in force.
    """

    def __init__(self, graph: Graph, xhat0: np.ndarray, hold: Hold | None, channel:
                 ChannelConfig | None, x0: np.ndarray | None, radio: Radio, links: Links):
        xhat0 = np.asarray(xhat0, dtype=float)
        n = graph.n
        if xhat0.ndim != 2 or xhat0.shape[0] != n:
            raise BadShape(f"initial estimates must have shape ({n}, n1), got {xhat0.shape}")
        self.graph, self.radio = graph, radio
        self.config = radio.config
        self.hold = ZeroOrderHold() if hold is None else hold
        self.channel_config = ChannelConfig() if channel is None else channel
        self._channel = None if self.channel_config.ideal else Channel(self.channel_config, n)
        self.t = 0.0
        self._adj = np.asarray(graph.adjacency, dtype=float)
        self._degree = self._adj.sum(axis=1)
        self._held = xhat0.copy()
        self._views = np.broadcast_to(xhat0, (n, n, xhat0.shape[1])).copy()
        self.counts = np.zeros(n, dtype=int)
        self.instants: list[list[float]] = [[0.0] for _ in range(n)]
        self._received = np.zeros((n, n), dtype=int)
        self.lost_range = np.zeros((n, n), dtype=int)
        self.lost_sight = np.zeros((n, n), dtype=int)
        self.lost_channel = np.zeros((n, n), dtype=int)
        self.forced_link_up = np.zeros(n, dtype=int)
        self.forced_change = np.zeros(n, dtype=int)
        self._pending: list[tuple] = []
        self.links = links
        self._up = links.topology.hears.copy()
        self._fresh = self._up.copy()  # the t = 0 broadcast reached every link up at 0
        self._down_since = np.where(self._up, np.inf, 0.0)
        self._pins = links.topology.pins.copy()
        self.in_force = self._up.copy()
        self._weights = self._weights_of(self.in_force)
        self._pull = self._views_pull = self._q = self._views_q = None
        self._sent_nbhd = self.in_force.copy()
        self._sent_pin = self._pins > 0
        if self.hold.carries_pull:
            if x0 is None:
                raise BadValue(f"the {self.hold.name} hold needs the leader's x0 at t = 0")
            everyone = np.arange(n)
            self._pull = self.hold.pull_weighted(self._held, self._views, x0, everyone,
                                                 self._weights, self._pins)
            self._q = self._weights.sum(axis=1) + self._pins
            self._views_pull = np.broadcast_to(self._pull, self._views.shape).copy()
            self._views_q = np.broadcast_to(self._q, (n, n)).copy()

    # -- what the law reads ----------------------------------------------------------------
    ideal = False

    @property
    def held(self) -> np.ndarray:
        """(N, n1) what each agent believes its receivers hold of it (read-only view)."""
        v = self._held.view()
        v.setflags(write=False)
        return v

    @property
    def views(self) -> np.ndarray:
        """(N, N, n1) ``views[i, j]``: what i holds of j (read-only; used where in force)."""
        v = self._views.view()
        v.setflags(write=False)
        return v

    @property
    def pull(self) -> np.ndarray | None:
        if self._pull is None:
            return None
        v = self._pull.view()
        v.setflags(write=False)
        return v

    @property
    def weights(self) -> np.ndarray:
        """(N, N) the weights in force ``[receiver, sender]`` (renormalised if configured)."""
        return self._weights

    @property
    def pins(self) -> np.ndarray:
        """(N,) the leader's gains in force."""
        return self._pins

    def _weights_of(self, in_force: np.ndarray) -> np.ndarray:
        w = np.where(in_force, self._adj, 0.0)
        if self.config.renormalise:
            s = w.sum(axis=1)
            scale = np.where(s > 0, self._degree / np.where(s > 0, s, 1.0), 0.0)
            w = w * scale[:, None]
        return w

    # -- the links of a step ----------------------------------------------------------------
    def set_links(self, t: float, links: Links) -> np.ndarray:
        """Take the links of the step at ``t`` [s]; returns (N,) bool, the agents the rules
        make broadcast now (a new receiver under ``link_up = "broadcast"``; a changed
        neighbourhood in force under the closed hold with ``announce``)."""
        c = self.config
        up = links.topology.hears
        came_up = up & ~self._up
        went_down = self._up & ~up
        self._down_since[went_down] = t
        self._down_since[up] = np.inf
        # a link that comes back while its old copy is still in force keeps it
        self._fresh &= ~(came_up & ~self.in_force)
        self._up = up.copy()
        self.links = links
        self._pins = links.topology.pins.copy()
        self._update_in_force(t)
        force = np.zeros(self.graph.n, dtype=bool)
        if c.link_up == "broadcast":
            new_rx = (came_up & ~self._fresh).any(axis=0)
            force |= new_rx
            self._new_rx = new_rx
        else:
            self._new_rx = force.copy()
        self._changed = np.zeros(self.graph.n, dtype=bool)
        if c.announce and self.hold.carries_pull:
            changed = ((self.in_force != self._sent_nbhd).any(axis=1)
                       | ((self._pins > 0) != self._sent_pin))
            self._changed = changed
            force |= changed
        return force

    def count_forced(self, fire: np.ndarray) -> None:
        """Count the broadcasts of ``fire`` that the link rules forced (after the trigger)."""
        fire = np.asarray(fire, dtype=bool)
        self.forced_link_up += fire & self._new_rx
        self.forced_change += fire & self._changed & ~self._new_rx

    # -- broadcasts ----------------------------------------------------------------------
    def broadcast_inplace(self, t: float, fire: np.ndarray, xhat: np.ndarray,
                          x0: np.ndarray | None = None) -> None:
        """Agents with ``fire[i]`` publish ``xhat[i]`` at ``t`` [s] over the links up now;
        each copy is lost to range, line of sight or the channel, or delivered (now or, with
        a channel delay, later)."""
        idx = np.asarray(fire, dtype=bool).reshape(-1).nonzero()[0]
        if not idx.size:
            return
        if self._pull is not None and x0 is None:
            raise BadValue(f"a broadcast under the {self.hold.name} hold needs x0")
        t = float(t)
        links, ch = self.links, self._channel
        allowed = links.allowed
        now, late, sent = [], [], []
        for j in idx.tolist():
            if ch is not None and not ch.transmits(j, t):
                continue  # a failed radio: nothing on air
            self._held[j] = xhat[j]
            sent.append(j)
            self.counts[j] += 1
            self.instants[j].append(t)
            rx = np.flatnonzero(allowed[:, j])
            if not rx.size:
                continue
            out_range = ~links.in_range[rx, j]
            blocked = ~out_range & ~links.clear[rx, j]
            self.lost_range[rx[out_range], j] += 1
            self.lost_sight[rx[blocked], j] += 1
            cand = rx[~out_range & ~blocked]
            if not cand.size:
                continue
            lost = self.radio.draw_losses(links.per[cand, j])
            self.lost_channel[cand[lost], j] += 1
            cand = cand[~lost]
            if ch is None:
                arrival = np.full(cand.size, t)
            else:
                ok, arrival = ch.deliveries(j, cand, t)
                self.lost_channel[cand[~ok], j] += 1
                cand, arrival = cand[ok], arrival[ok]
            for i, a in zip(cand.tolist(), arrival.tolist(), strict=True):
                if a <= t + 1e-12:
                    self._views[i, j] = xhat[j]
                    self._received[i, j] += 1
                    self._fresh[i, j] = True
                    now.append((i, j))
                else:
                    late.append((a, i, j))
        self._refresh()
        sent = np.array(sent, dtype=int)
        if self._pull is not None and sent.size:
            # the sender's pull point and degree on what it holds now, in force for it now
            self._pull[sent] = self.hold.pull_weighted(self._held, self._views, x0, sent,
                                                       self._weights, self._pins)
            self._q[sent] = self._weights[sent].sum(axis=1) + self._pins[sent]
            for i, j in now:
                self._views_pull[i, j] = self._pull[j]
                self._views_q[i, j] = self._q[j]
        if sent.size:
            self._sent_nbhd[sent] = self.in_force[sent]
            self._sent_pin[sent] = self._pins[sent] > 0
        for a, i, j in late:
            extra = None if self._pull is None else (self._pull[j].copy(), float(self._q[j]))
            self._pending.append((a, t, i, j, xhat[j].copy(), extra))

    def _refresh(self) -> None:
        """The neighbours in force after deliveries (a first copy after link-up counts)."""
        self._update_in_force(self.t)

    def _update_in_force(self, t: float) -> None:
        """The links in force at ``t`` [s]: a neighbour is summed while its link is up, or
        dropped less than ``link_timeout`` ago, once a copy has arrived since it came up."""
        held_on = (t - self._down_since) < self.config.link_timeout - 1e-12
        self.in_force = self._fresh & (self._up | held_on)
        self._weights = self._weights_of(self.in_force)

    # -- time -------------------------------------------------------------------------------
    def begin_step(self, t, links=None):
        """:meth:`set_links` with the period's links: the broadcasts the link rules force."""
        return self.set_links(t, links)

    def local_disagreement(self, law, held, x0):
        """:func:`controllers.law.consensus.disagreement_weighted` on the graph in force."""
        return disagreement_weighted(self.weights, self.pins, held, self.views, x0)

    def law_input(self, law, t, held, x0, dhat):
        """:meth:`ConsensusLaw.with_weights` on the graph in force."""
        return law.with_weights(t, held, self.views, x0, dhat, self.weights, self.pins)

    def decided(self, fire):
        self.count_forced(fire)

    def advance_inplace(self, dt: float) -> None:
        """Carry every held value ``dt`` [s] on (the hold; under the closed hold each copy
        with the degree it was sent with) and deliver the late copies that have arrived."""
        hold = self.hold
        if self._pull is not None:
            kint = hold.gain_integral(self.t, dt)  # (N,) per sender
            phi_t = hold.transition_t(dt)
            f_own = exp(-self._q * kint)[:, None]
            tmp = (self._held - self._pull) * f_own + self._pull
            phi_t(tmp, out=self._held)
            phi_t(self._pull, out=self._pull)
            f = exp(-self._views_q * kint[None, :])[..., None]
            tmp = (self._views - self._views_pull) * f + self._views_pull
            phi_t(tmp, out=self._views)
            phi_t(self._views_pull, out=self._views_pull)
        elif hold.moves:
            hold.propagate_inplace(self._held, dt)
            hold.propagate_inplace(self._views, dt)
        self.t = t = self.t + float(dt)
        if not self._pending:
            return
        due = sorted((p for p in self._pending if p[0] <= t + 1e-9), key=lambda p: (p[0], p[1]))
        if not due:
            return
        self._pending = [p for p in self._pending if p[0] > t + 1e-9]
        for _, t_sent, i, j, value, extra in due:
            tau = t - t_sent
            if extra is None:
                self._views[i, j] = hold.propagate(value, tau)
            else:
                pull, q = extra
                f = float(exp(np.array(-q * hold.gain_integral(t_sent, tau)[j])))
                phi_t = hold.transition_t(tau)
                self._views[i, j] = phi_t(pull + (value - pull) * f)
                self._views_pull[i, j] = phi_t(pull)
                self._views_q[i, j] = q
            self._received[i, j] += 1
            if self._up[i, j]:
                self._fresh[i, j] = True
        self._refresh()

    # -- counts -------------------------------------------------------------------------
    @property
    def received(self) -> np.ndarray:
        """(N, N) copies delivered after t = 0 per link ``[receiver, sender]``."""
        return self._received.copy()

