"""The linear plant's loop in continuous time: what defines a run (:class:`ContinuousLoop`)
and what a run records (:class:`Trajectory`); the simulators are :mod:`controllers.sim.events`
(fast, exact event location) and :mod:`controllers.sim.reference` (plain fixed-step RK4), both on
the flat ODE of :mod:`controllers.sim.flat_loop`.

(The sampled loop, for either plant, is :class:`controllers.sim.loop.SampledLoop`.)"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph
from controllers.graphs.schedule import Schedule
from controllers.law.consensus import ConsensusLaw
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem, as_matrix
from controllers.network.holds import make_hold
from controllers.observer.adaptive import ObserverGains


@dataclass(frozen=True)
class ContinuousLoop:
    """Everything that defines a continuous-time run of the linear plant except the trigger.

    Shapes: ``D (N, m, m)``, ``x_init (N, n1)``, ``d_init (N, m)``, ``x0_init (n1,)``,
    ``xhat_init (N, n1)``, ``dhat_init (N, m)``, ``Dhat_init (N, m, m)``.

    ``hold`` is what a broadcast stands for until the next one (:mod:`controllers.network.holds`):
    ``"zoh"``, the paper's (3.15), ``"model"``, ``expm(A (t - t_k)) xhat_j(t_k)``, or
    ``"closed"``, which also predicts the sender's return to its pull point.

    ``schedule`` (:class:`controllers.graphs.schedule.Schedule`, or None for a fixed graph) switches
    the law's graph at its times; ``graph`` is then its first graph. Every agent holds the
    last broadcast of every other (the ideal channel), so a newly heard neighbour's held
    value is its true last broadcast. The closed hold is refused with a schedule: its pull
    point is computed from the sender's neighbourhood at the broadcast, which a switch
    changes (the robot runs' switching decides what it does then).
    """

    system: LinearSystem
    graph: Graph
    observer: ObserverGains
    coupling: CouplingGains
    D: np.ndarray
    x_init: np.ndarray
    d_init: np.ndarray
    x0_init: np.ndarray
    xhat_init: np.ndarray
    dhat_init: np.ndarray
    Dhat_init: np.ndarray
    compensate: bool = True
    hold: str = "zoh"
    schedule: Schedule | None = None

    def __post_init__(self):
        n, s = self.graph.n, self.system
        for name, shape in (
            ("D", (n, s.m, s.m)), ("x_init", (n, s.n1)), ("d_init", (n, s.m)),
            ("x0_init", (s.n1,)), ("xhat_init", (n, s.n1)), ("dhat_init", (n, s.m)),
            ("Dhat_init", (n, s.m, s.m)),
        ):
            object.__setattr__(self, name, as_matrix(name, getattr(self, name), shape))
        if self.observer.n != n:
            raise BadShape(f"observer gains for {self.observer.n} agents, graph has {n}")
        if self.coupling.n != n:
            raise BadShape(f"{self.coupling.n} coupling gains for {n} followers")
        # an unknown name: UnknownName naming the valid holds
        make_hold(self.hold, s.A, self.graph, self.coupling)
        sch = self.schedule
        if sch is not None:
            if sch.graphs[0] is not self.graph:
                raise BadValue(f"{sch.key}: the loop's graph must be the schedule's first")
            if self.hold == "closed":
                raise BadValue(f"{sch.key}: the closed hold cannot follow a switching "
                               "schedule (its pull point is the sender's neighbourhood at "
                               "the broadcast, which a switch changes); valid: zoh, model")

    @property
    def n(self) -> int:
        return self.graph.n

    @property
    def graphs(self) -> tuple[Graph, ...]:
        """The graphs the loop uses: the schedule's, or the one graph."""
        return (self.graph,) if self.schedule is None else self.schedule.graphs

    def law(self, graph: Graph | None = None) -> ConsensusLaw:
        """The law (3.15) on ``graph`` (None: :attr:`graph`, the first)."""
        return ConsensusLaw(self.system, self.graph if graph is None else graph,
                            self.coupling, self.compensate)


@dataclass
class Trajectory:
    """A run sampled on a uniform grid, plus its exact event times.

    Shapes (K samples): ``t (K,)``, ``x, xhat, held, u (K, N, n1)``, ``x0 (K, n1)``,
    ``d, dhat (K, N, m)``, ``Dhat (K, N, m, m)``, ``trigger_state (K, N, n_state)``.
    ``events[i]`` holds agent i's broadcast times, the first being 0.
    """

    mechanism: str
    t: np.ndarray
    x: np.ndarray
    x0: np.ndarray
    d: np.ndarray
    xhat: np.ndarray
    dhat: np.ndarray
    Dhat: np.ndarray
    trigger_state: np.ndarray
    held: np.ndarray
    u: np.ndarray
    events: list[np.ndarray]
    stats: dict = field(default_factory=dict)

    @property
    def counts(self) -> np.ndarray:
        """(N,) broadcasts after t = 0."""
        return np.array([len(e) - 1 for e in self.events])

    @property
    def consensus_error(self) -> np.ndarray:
        """(K, N, n1) ``x_i - x0``."""
        return self.x - self.x0[:, None, :]

    @property
    def state_error(self) -> np.ndarray:
        """(K, N, n1) ``x_i - xhat_i``."""
        return self.x - self.xhat

    @property
    def disturbance_error(self) -> np.ndarray:
        """(K, N, m) ``d_i - dhat_i``."""
        return self.d - self.dhat

    def min_inter_event_times(self) -> np.ndarray:
        """(N,) shortest time between two broadcasts (inf with fewer than two)."""
        return np.array([np.min(np.diff(e)) if len(e) > 1 else np.inf for e in self.events])
