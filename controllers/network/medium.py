"""The broadcast medium's interface: what the sampled loop, the video and the viewer may ask of
either network, the one on the configured graph (:class:`controllers.network.fixed.Network`)
and the one on a graph that a radio switches
(:class:`controllers.network.switching.SwitchingNetwork`)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


def min_inter_event_times(instants) -> np.ndarray:
    """(N,) shortest time [s] between two of each agent's send times ``instants[i]`` (inf with
    fewer than two)."""
    out = np.full(len(instants), np.inf)
    for i, ts in enumerate(instants):
        if len(ts) > 1:
            out[i] = float(np.min(np.diff(ts)))
    return out


class Medium(ABC):
    """What the followers share, and the record of what they sent.

    Attributes every medium has:
        graph: the configured :class:`controllers.graphs.graph.Graph`.
        hold: the :class:`controllers.network.holds.Hold` of every broadcast.
        counts: (N,) transmissions sent after t = 0.
        instants: per agent, the send times [s] (the first is 0).
        links: the radio that switches the links (its ``radio`` and ``topology``), or None
            when the configured graph is always in force.
    """

    links = None

    @property
    @abstractmethod
    def ideal(self) -> bool:
        """True when every neighbour holds the same value of each sender (:attr:`views`
        None)."""

    @property
    @abstractmethod
    def held(self) -> np.ndarray:
        """(N, n1) read-only: what every agent's neighbours hold of it (its own copy)."""

    @property
    @abstractmethod
    def views(self) -> np.ndarray | None:
        """(N, N, n1) read-only ``views[i, j]``, what receiver i holds of sender j; None when
        :attr:`ideal`."""

    @property
    @abstractmethod
    def pull(self) -> np.ndarray | None:
        """(N, n1) the senders' pull points under a hold that carries them, else None."""

    @abstractmethod
    def broadcast_inplace(self, t: float, fire: np.ndarray, xhat: np.ndarray,
                          x0: np.ndarray | None = None) -> None:
        """The agents in ``fire`` (N,) send their estimates ``xhat`` (N, n1) at ``t`` [s]."""

    @abstractmethod
    def advance_inplace(self, dt: float) -> None:
        """The holds move on by ``dt`` [s]; copies in flight that are due land."""

    @property
    @abstractmethod
    def received(self) -> np.ndarray:
        """(N, N) copies delivered after t = 0 per link ``[receiver, sender]``."""

    def begin_step(self, t: float, links=None) -> np.ndarray | None:
        """A control period starts at ``t`` [s]: a medium whose links switch takes the
        period's ``links`` (:class:`controllers.network.radio.Links`) and returns the (N,)
        broadcasts its link rules force; None (the default): none."""
        return None

    @abstractmethod
    def local_disagreement(self, law, held: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(N, n1) each agent's ``z_i`` of the law ``law`` from what it holds now."""

    @abstractmethod
    def law_input(self, law, t: float, held: np.ndarray, x0: np.ndarray,
                  dhat: np.ndarray) -> np.ndarray:
        """(N, n1) the law's input at ``t`` [s] on what each receiver holds now."""

    def decided(self, fire: np.ndarray) -> None:
        """The rule decided who broadcasts (``fire``, (N,) bool) this period (a medium that
        counts the broadcasts its rules forced does so here; the default keeps no count)."""
        return None

    def min_inter_event_times(self) -> np.ndarray:
        """(N,) shortest time between two broadcasts of each agent (inf with fewer than two)."""
        return min_inter_event_times(self.instants)
