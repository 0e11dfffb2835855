"""A scheduled switching sequence: the follower graph in force on each interval of time.

``times[k] <= t < times[k + 1]`` has ``graphs[k]`` in force (the last graph to the end of the
run); the first time is 0 and the times increase strictly. Each graph is a validated
:class:`controllers.graphs.graph.Graph` of the same followers; one that leaves followers out of the
leader's reach for a while is built with ``rooted=False`` and named by :meth:`Schedule.facts`.
A switch changes the law's graph only: the state (plants, observers, held values, trigger
states) is continuous across it. The continuous simulator of the linear plant integrates up
to each switch time and restarts there (:func:`controllers.sim.events.simulate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import BadShape, BadValue
from controllers.graphs.graph import Graph


@dataclass(frozen=True)
class Schedule:
    """Graphs and the times they come into force.

    Attributes:
        times: (K,) switch times [s]: ``times[0] = 0``, strictly increasing.
        graphs: K graphs of the same N followers.
        key: where the schedule was read (named in refusals), e.g. ``"[graph] schedule"``.
    """

    times: tuple[float, ...]
    graphs: tuple[Graph, ...]
    key: str = "schedule"

    def __post_init__(self):
        times = tuple(float(t) for t in self.times)
        graphs = tuple(self.graphs)
        if not graphs or len(times) != len(graphs):
            raise BadShape(f"{self.key}: {len(times)} switch times for {len(graphs)} graphs "
                           "(one time per graph, at least one)")
        if not all(np.isfinite(times)):
            raise BadValue(f"{self.key}: switch times must be finite, got {list(times)}")
        if times[0] != 0.0:
            raise BadValue(f"{self.key}: the first graph must come into force at t = 0, got "
                           f"t = {times[0]:g}")
        bad = [(a, b) for a, b in zip(times, times[1:], strict=False) if not b > a]
        if bad:
            raise BadValue(f"{self.key}: switch times must increase strictly; "
                           + ", ".join(f"{b:g} after {a:g}" for a, b in bad)
                           + f" (times {list(times)})")
        n = graphs[0].n
        other = [k for k, g in enumerate(graphs) if g.n != n]
        if other:
            raise BadShape(f"{self.key}: every graph must have the {n} followers of the first; "
                           f"entry {other[0]} has {graphs[other[0]].n}")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "graphs", graphs)

    @property
    def n(self) -> int:
        return self.graphs[0].n

    def index_at(self, t: float) -> int:
        """The entry in force at ``t`` [s] (right-continuous: a switch time has the new one)."""
        return int(np.searchsorted(self.times, float(t), side="right")) - 1 if t >= 0 else 0

    def graph_at(self, t: float) -> Graph:
        """The graph in force at ``t`` [s]."""
        return self.graphs[self.index_at(t)]

    def switches_before(self, t_end: float) -> tuple[float, ...]:
        """The switch times in ``(0, t_end)`` [s], where a run on ``[0, t_end]`` restarts."""
        return tuple(t for t in self.times[1:] if t < t_end)

    def facts(self, t_end: float) -> dict:
        """The facts of the graphs a run on ``[0, t_end]`` [s] visits.

        Returns a dict: ``switches`` (switch times inside the run), ``visited`` (entries in
        force at some time of the run), ``rooted_share`` (the share of ``[0, t_end]`` with a
        spanning tree rooted at the leader), ``unrooted`` (``[(t_from, t_to, followers the
        leader does not reach)]``), ``shortest_between_switches`` [s] (the shortest time a
        graph is in force before a switch inside the run, from t = 0 or the switch before;
        inf when nothing switches), ``directed`` (whether a visited graph is directed).
        """
        if not t_end > 0:
            raise BadValue(f"t_end must be > 0, got {t_end}")
        ends = [*self.times[1:], np.inf]
        rooted = 0.0
        unrooted, visited, spans = [], [], []
        for k, (t0, t1, g) in enumerate(zip(self.times, ends, self.graphs, strict=True)):
            if t0 >= t_end:
                break
            t1 = min(t1, t_end)
            visited.append(k)
            if t1 < t_end:  # ends at a switch inside the run
                spans.append(t1 - t0)
            lost = g.unreachable
            if lost:
                unrooted.append((t0, t1, lost))
            else:
                rooted += t1 - t0
        return {"switches": list(self.switches_before(t_end)), "visited": visited,
                "rooted_share": rooted / t_end, "unrooted": unrooted,
                "shortest_between_switches": float(min(spans, default=np.inf)),
                "directed": any(self.graphs[k].directed for k in visited)}
