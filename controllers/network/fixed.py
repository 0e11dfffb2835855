"""The broadcast medium: the only thing the followers share.

It holds, for every follower, the value its neighbours hold of it: the estimate it broadcast
last, ``xhat_i(t_k^i)``, carried on by the hold (:mod:`controllers.network.holds`: constant for the
paper's zero-order hold, ``expm(A (t - t_k^i)) xhat_i(t_k^i)`` for the model hold; under the
closed-loop hold a broadcast also carries the sender's pull point ``r_i``, kept beside it in
:attr:`pull` and propagated with it). It counts
every transmission and remembers when each happened. An agent's controller reads its
neighbours' entries through :attr:`Network.held` (or :attr:`Network.views`); it never sees a
neighbour's live observer.

With an ideal channel (the paper's: no loss, no delay) every neighbour holds the same value
of agent i, so one (N, n1) array serves all: :attr:`held`, and :attr:`views` is None. With an
imperfect one (:mod:`controllers.network.channel`) each receiver keeps its own last *delivered* copy
of each neighbour, :attr:`views` (N, N, n1) with ``views[i, j]`` what receiver i holds of
sender j, and :attr:`held` is what each sender believes it holds of itself (what it sent:
it does not learn who missed it). Counts: :attr:`counts` (N,) sent after t = 0,
:attr:`received` (N, N) delivered copies per link ``[receiver, sender]``.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph
from controllers.law.consensus import disagreement, disagreement_views
from controllers.network.channel import Channel, ChannelConfig
from controllers.network.holds import Hold, ZeroOrderHold
from controllers.network.medium import Medium


class Network(Medium):
    """Last broadcast estimates of N followers, held and (maybe imperfectly) delivered.

    Args:
        graph: who hears whom.
        xhat0: (N, n1) initial estimates: the broadcast at t = 0 (delivered to everyone,
            whatever the channel: it is the agreed starting point).
        hold: a :class:`controllers.network.holds.Hold` (default: zero-order, the paper's).
        channel: a :class:`ChannelConfig` (default: ideal).
        x0: (n1,) the leader at t = 0; needed by a hold that carries a pull point (the t = 0
            broadcast carries one too), ignored otherwise.

    Attributes:
        counts: (N,) transmissions sent after t = 0.
        instants: per agent, the send times [s] (the first is 0).
    """

    def __init__(self, graph: Graph, xhat0: np.ndarray, hold: Hold | None = None,
                 channel: ChannelConfig | None = None, x0: np.ndarray | None = None):
        xhat0 = np.asarray(xhat0, dtype=float)
        if xhat0.ndim != 2 or xhat0.shape[0] != graph.n:
            raise BadShape(
                f"initial estimates must have shape ({graph.n}, n1), got {xhat0.shape}"
            )
        self.graph = graph
        self.hold = ZeroOrderHold() if hold is None else hold
        self.channel_config = ChannelConfig() if channel is None else channel
        n = graph.n
        self._held = xhat0.copy()
        self._held_view = None  # the read-only view :attr:`held` hands out
        self.counts = np.zeros(n, dtype=int)
        self.instants: list[list[float]] = [[0.0] for _ in range(n)]
        self._received = np.zeros((n, n), dtype=int)
        self.t = 0.0
        self._receivers = [graph.receivers(j) for j in range(n)]  # who hears sender j
        if self.channel_config.ideal:
            self._channel = None
            self._views = None
        else:
            self._channel = Channel(self.channel_config, n)
            self._views = np.broadcast_to(xhat0, (n, n, xhat0.shape[1])).copy()
        self._pending: list[tuple[float, float, int, int, np.ndarray, np.ndarray | None]] = []
        self._pull = self._views_pull = None
        if self.hold.carries_pull:
            if x0 is None:
                raise BadValue(f"the {self.hold.name} hold needs the leader's x0 at t = 0")
            everyone = np.arange(n)
            self._pull = self.hold.pull(self._held, self._views, x0, everyone)
            if self._views is not None:
                self._views_pull = np.broadcast_to(self._pull, self._views.shape).copy()

    @property
    def ideal(self) -> bool:
        """True when every neighbour holds the same value of each sender (:attr:`views` None)."""
        return self._views is None

    @property
    def held(self) -> np.ndarray:
        """(N, n1) what each agent's neighbours hold of it, as the agent itself knows it
        (a read-only view: it shows later broadcasts)."""
        view = self._held_view
        if view is None or view.base is not self._held:  # made once (again after a copy)
            view = self._held_view = self._held.view()
            view.setflags(write=False)
        return view

    @property
    def pull(self) -> np.ndarray | None:
        """(N, n1) each agent's pull point as its receivers propagate it (read-only), or None
        for a hold whose broadcast is the estimate alone."""
        if self._pull is None:
            return None
        view = self._pull.view()
        view.setflags(write=False)
        return view

    @property
    def views(self) -> np.ndarray | None:
        """(N, N, n1) ``views[i, j]``: what receiver i holds of sender j (read-only), or None
        for an ideal channel (then every receiver holds :attr:`held`)."""
        if self._views is None:
            return None
        view = self._views.view()
        view.setflags(write=False)
        return view

    def broadcast_inplace(self, t: float, fire: np.ndarray, xhat: np.ndarray,
                          x0: np.ndarray | None = None) -> None:
        """Agents with ``fire[i]`` publish ``xhat[i]`` at time ``t`` [s] (and, under a hold
        that carries one, their pull point from what they hold and the leader ``x0`` (n1,)).

        A sender always updates its own held value (it believes it was heard); with an
        imperfect channel each copy is lost, delayed or delivered now (a copy due by ``t``
        is delivered at once)."""
        fire = np.asarray(fire, dtype=bool).reshape(-1)
        who = fire.tolist()
        if True not in who:  # nobody broadcasts (most instants): nothing changes
            return
        idx = fire.nonzero()[0]
        self._held[idx] = xhat[idx]
        if self._pull is not None and x0 is None:
            raise BadValue(f"a broadcast under the {self.hold.name} hold needs x0")
        t = float(t)
        ch = self._channel
        if ch is None:
            if self._pull is not None:
                # the pull point is where the law pulls the sender at this instant: from
                # what it holds after this instant's broadcasts (those of its neighbours too)
                self._pull[idx] = self.hold.pull(self._held, None, x0, idx)
            self._sent(t, idx.tolist())
            return
        now, late = [], []  # (receiver, sender) landing at t; (arrival, receiver, sender)
        for j in idx.tolist():
            if not ch.transmits(j, t):
                continue  # a failed radio: nothing goes on air
            self._sent(t, (j,))
            rx = self._receivers[j]
            if not rx.size:
                continue
            ok, arrival = ch.deliveries(j, rx, t)
            for i, a in zip(rx[ok].tolist(), arrival[ok].tolist(), strict=True):
                if a <= t + 1e-12:
                    self._views[i, j] = xhat[j]
                    self._received[i, j] += 1
                    now.append((i, j))
                else:
                    late.append((a, i, j))
        if self._pull is not None:  # as above, from what each sender holds after delivery
            self._pull[idx] = self.hold.pull(self._held, self._views, x0, idx)
            for i, j in now:
                self._views_pull[i, j] = self._pull[j]
        for a, i, j in late:
            pull = None if self._pull is None else self._pull[j].copy()
            self._pending.append((a, t, i, j, xhat[j].copy(), pull))

    def _sent(self, t: float, senders) -> None:
        """Count a transmission at ``t`` [s] by each agent of ``senders`` (ints)."""
        for i in senders:
            self.counts[i] += 1
            self.instants[i].append(t)

    def local_disagreement(self, law, held, x0):
        """:func:`controllers.law.consensus.disagreement` on the configured graph (each
        receiver's own copies on an imperfect channel)."""
        if self.ideal:
            return disagreement(law.graph, held, x0)
        return disagreement_views(law.graph, held, self.views, x0)

    def law_input(self, law, t, held, x0, dhat):
        """The law on the configured graph (each receiver's own copies on an imperfect
        channel: :meth:`ConsensusLaw.with_views`)."""
        if self.ideal:
            return law(t, held, x0, dhat)
        return law.with_views(t, held, self.views, x0, dhat)

    def advance_inplace(self, dt: float) -> None:
        """Carry every held value ``dt`` [s] on (the hold) and deliver the copies that have
        arrived by the new time, each propagated from its send time."""
        hold = self.hold
        if self._pull is not None:
            decay = hold.decay(self.t, dt)  # once for the senders' values and the views
            hold.propagate_pair_inplace(self._held, self._pull, self.t, dt, decay)
            if self._views is not None:
                hold.propagate_pair_inplace(self._views, self._views_pull, self.t, dt, decay)
        elif hold.moves:
            hold.propagate_inplace(self._held, dt)
            if self._views is not None:
                hold.propagate_inplace(self._views, dt)
        self.t = t = self.t + float(dt)
        if not self._pending:
            return
        due = [p for p in self._pending if p[0] <= t + 1e-9]
        if not due:
            return
        self._pending = [p for p in self._pending if p[0] > t + 1e-9]
        due.sort(key=lambda p: (p[0], p[1]))  # in arrival order: later sends win on a link
        for _, t_sent, i, j, value, pull in due:
            if pull is None:
                self._views[i, j] = hold.propagate(value, t - t_sent)
            else:
                self._views[i, j], self._views_pull[i, j] = hold.propagate_pair(
                    value, pull, j, t_sent, t - t_sent)
            self._received[i, j] += 1

    @property
    def received(self) -> np.ndarray:
        """(N, N) copies delivered after t = 0 per link ``[receiver, sender]``."""
        if self._views is None:  # ideal: every neighbour hears every broadcast
            return (self.graph.adjacency > 0) * self.counts[None, :]
        return self._received.copy()

