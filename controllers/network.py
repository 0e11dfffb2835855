"""The broadcast medium: the only thing the followers share.

It holds, for every follower, the value its neighbours hold of it: the estimate it broadcast
last, ``xhat_i(t_k^i)``, carried on by the hold (:mod:`controllers.hold`: constant for the
paper's zero-order hold, ``expm(A (t - t_k^i)) xhat_i(t_k^i)`` for the model hold). It counts
every transmission and remembers when each happened. An agent's controller reads its
neighbours' entries through :attr:`Network.held` (or :attr:`Network.views`); it never sees a
neighbour's live observer.

With an ideal channel (the paper's: no loss, no delay) every neighbour holds the same value
of agent i, so one (N, n1) array serves all: :attr:`held`, and :attr:`views` is None. With an
imperfect one (:mod:`controllers.channel`) each receiver keeps its own last *delivered* copy
of each neighbour, :attr:`views` (N, N, n1) with ``views[i, j]`` what receiver i holds of
sender j, and :attr:`held` is what each sender believes it holds of itself (what it sent:
it does not learn who missed it). Counts: :attr:`counts` (N,) sent after t = 0,
:attr:`received` (N, N) delivered copies per link ``[receiver, sender]``.
"""

from __future__ import annotations

import numpy as np

from .channel import Channel, ChannelConfig
from .errors import ConfigError
from .graph import Graph
from .hold import ZeroOrderHold


class Network:
    """Last broadcast estimates of N followers, held and (maybe imperfectly) delivered.

    Args:
        graph: who hears whom.
        xhat0: (N, n1) initial estimates: the broadcast at t = 0 (delivered to everyone,
            whatever the channel: it is the agreed starting point).
        hold: a :mod:`controllers.hold` object (default: zero-order, the paper's).
        channel: a :class:`ChannelConfig` (default: ideal).

    Attributes:
        counts: (N,) transmissions sent after t = 0.
        instants: per agent, the send times [s] (the first is 0).
    """

    def __init__(self, graph: Graph, xhat0: np.ndarray, hold=None,
                 channel: ChannelConfig | None = None):
        xhat0 = np.asarray(xhat0, dtype=float)
        if xhat0.ndim != 2 or xhat0.shape[0] != graph.n:
            raise ConfigError(
                f"initial estimates must have shape ({graph.n}, n1), got {xhat0.shape}"
            )
        self.graph = graph
        self.hold = ZeroOrderHold() if hold is None else hold
        self.channel_config = ChannelConfig() if channel is None else channel
        n = graph.n
        self._held = xhat0.copy()
        self.counts = np.zeros(n, dtype=int)
        self.instants: list[list[float]] = [[0.0] for _ in range(n)]
        self._received = np.zeros((n, n), dtype=int)
        self.t = 0.0
        self._neighbours = [graph.neighbours(j) for j in range(n)]
        if self.channel_config.ideal:
            self._channel = None
            self._views = None
        else:
            self._channel = Channel(self.channel_config, n)
            self._views = np.broadcast_to(xhat0, (n, n, xhat0.shape[1])).copy()
        self._pending: list[tuple[float, float, int, int, np.ndarray]] = []

    @property
    def ideal(self) -> bool:
        """True when every neighbour holds the same value of each sender (:attr:`views` None)."""
        return self._views is None

    @property
    def held(self) -> np.ndarray:
        """(N, n1) what each agent's neighbours hold of it, as the agent itself knows it
        (a read-only view: it shows later broadcasts)."""
        view = self._held.view()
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

    def broadcast_inplace(self, t: float, fire: np.ndarray, xhat: np.ndarray) -> None:
        """Agents with ``fire[i]`` publish ``xhat[i]`` at time ``t`` [s].

        A sender always updates its own held value (it believes it was heard); with an
        imperfect channel each copy is lost, delayed or delivered now (a copy due by ``t``
        is delivered at once)."""
        idx = np.asarray(fire, dtype=bool).reshape(-1).nonzero()[0]
        if not idx.size:
            return
        self._held[idx] = xhat[idx]
        t = float(t)
        ch = self._channel
        if ch is None:
            self.counts[idx] += 1
            for i in idx.tolist():
                self.instants[i].append(t)
            return
        for j in idx.tolist():
            if not ch.transmits(j, t):
                continue  # a failed radio: nothing goes on air
            self.counts[j] += 1
            self.instants[j].append(t)
            rx = self._neighbours[j]
            if not rx.size:
                continue
            ok, arrival = ch.deliveries(j, rx, t)
            value = xhat[j].copy()
            for i, a in zip(rx[ok].tolist(), arrival[ok].tolist(), strict=True):
                if a <= t + 1e-12:
                    self._views[i, j] = value
                    self._received[i, j] += 1
                else:
                    self._pending.append((a, t, i, j, value))

    def advance_inplace(self, dt: float) -> None:
        """Carry every held value ``dt`` [s] on (the hold) and deliver the copies that have
        arrived by the new time, each propagated from its send time."""
        hold = self.hold
        if hold.moves:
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
        for _, t_sent, i, j, value in due:
            self._views[i, j] = hold.propagate(value, t - t_sent)
            self._received[i, j] += 1

    @property
    def received(self) -> np.ndarray:
        """(N, N) copies delivered after t = 0 per link ``[receiver, sender]``."""
        if self._views is None:  # ideal: every neighbour hears every broadcast
            return (self.graph.adjacency > 0) * self.counts[None, :]
        return self._received.copy()

    def min_inter_event_times(self) -> np.ndarray:
        """(N,) shortest time between two broadcasts of each agent (inf with fewer than two)."""
        out = np.full(self.graph.n, np.inf)
        for i, ts in enumerate(self.instants):
            if len(ts) > 1:
                out[i] = float(np.min(np.diff(ts)))
        return out
