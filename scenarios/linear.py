"""Read a linear-plant scenario (``plant = "linear"``, e.g. the built-in ``paper``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.continuous_loop import ContinuousLoop
from controllers.errors import ConfigError
from controllers.events import SOLVERS
from controllers.gains import CouplingGains
from controllers.graph import Graph
from controllers.observer import ObserverGains
from controllers.system import LinearSystem, per_agent
from controllers.triggers import Trigger, make_trigger

from . import check_keys, check_seed, load, network_table, number, trigger_tables

TOP_KEYS = ("name", "description", "plant", "system", "graph", "observer", "disturbance",
            "coupling", "initial", "trigger", "run", "network", "_source")


@dataclass(frozen=True)
class RunSettings:
    """Integration settings: ``t_end``, ``dt_out`` [s], solver ``method``, tolerances, seed."""

    t_end: float
    dt_out: float
    method: str
    rtol: float
    atol: float
    seed: int


@dataclass(frozen=True)
class LinearScenario:
    """A validated linear scenario; :meth:`closed_loop` draws the initial state from a seed.

    ``hold`` is the ``[network]`` table's hold (:mod:`controllers.hold`, default ``"zoh"``).
    """

    name: str
    system: LinearSystem
    graph: Graph
    observer: ObserverGains
    coupling: CouplingGains
    D: np.ndarray
    initial: dict
    triggers: dict
    run: RunSettings
    compensate: bool
    raw: dict
    hold: str = "zoh"

    @property
    def n(self) -> int:
        return self.graph.n

    def closed_loop(self, seed: int | None = None, compensate: bool | None = None,
                    hold: str | None = None) -> ContinuousLoop:
        """The loop with ``x_i(0), d_i(0) ~ U[low, high]`` for i = 0..N drawn from ``seed``;
        ``compensate`` and ``hold`` (None: the scenario's) override the scenario's."""
        seed = self.run.seed if seed is None else check_seed(seed, "seed")
        rng = np.random.default_rng(seed)
        s, n = self.system, self.n
        lo, hi = self.initial["low"], self.initial["high"]
        x_all = rng.uniform(lo, hi, size=(n + 1, s.n1))
        d_all = rng.uniform(lo, hi, size=(n + 1, s.m))
        return ContinuousLoop(
            system=s, graph=self.graph, observer=self.observer, coupling=self.coupling,
            D=self.D, x_init=x_all[1:], d_init=d_all[1:], x0_init=x_all[0],
            xhat_init=np.full((n, s.n1), self.initial["xhat"]),
            dhat_init=np.full((n, s.m), self.initial["dhat"]),
            Dhat_init=np.full((n, s.m, s.m), self.initial["Dhat"]),
            compensate=self.compensate if compensate is None else compensate,
            hold=self.hold if hold is None else hold,
        )

    def trigger(self, name: str, **overrides) -> Trigger:
        """A fresh trigger ``name`` with the scenario's parameters, updated by ``overrides``."""
        params = dict(self.triggers.get(name, {}))
        params.update(overrides)
        return make_trigger(name, self.n, **params)


def parse(data: dict) -> LinearScenario:
    """Validate a scenario table and build the scenario. Errors name the key at fault.

    Raises:
        ConfigError: for anything that cannot be used, before anything runs (a value of the
            wrong type that numpy or a constructor rejects is re-raised as ConfigError).
    """
    try:
        return _parse(data)
    except ConfigError:
        raise
    except (ValueError, TypeError, KeyError) as exc:
        raise ConfigError(f"scenario {data.get('name')!r}: cannot use a value: {exc}") from None


def _parse(data: dict) -> LinearScenario:
    check_keys(data, TOP_KEYS, "scenario")
    if data.get("plant", "linear") != "linear":
        raise ConfigError(f"scenario {data.get('name')!r} is not a linear-plant scenario")
    sysd = data.get("system", {})
    check_keys(sysd, ("A", "C", "E1", "E2"), "system", required=("A", "C", "E1", "E2"))
    system = LinearSystem.from_values(sysd["A"], sysd["C"], sysd["E1"], sysd["E2"])
    g = data.get("graph", {})
    check_keys(g, ("laplacian", "adjacency", "edges", "weights", "n", "pinning"), "graph",
               required=("pinning",))
    if "laplacian" in g:
        graph = Graph.from_laplacian(g["laplacian"], g["pinning"])
    elif "adjacency" in g:
        graph = Graph(np.array(g["adjacency"], float), g["pinning"])
    elif "edges" in g:
        if "n" not in g:
            raise ConfigError("[graph] edges needs n, the number of followers")
        graph = Graph.from_edges(int(g["n"]), g["edges"], g["pinning"], g.get("weights"))
    else:
        raise ConfigError("[graph] needs one of laplacian, adjacency or edges (with n)")
    n = graph.n
    ob = data.get("observer", {})
    check_keys(ob, ("G1", "G2", "P"), "observer", required=("G1", "G2", "P"))
    observer = ObserverGains.from_values(system, n, ob["G1"], ob["G2"], ob["P"])
    dist = data.get("disturbance", {})
    check_keys(dist, ("D",), "disturbance", required=("D",))
    D = per_agent("disturbance.D", dist["D"], n, (system.m, system.m))
    co = data.get("coupling", {})
    check_keys(co, ("k", "compensate"), "coupling", required=("k",))
    ks = co["k"] if isinstance(co["k"], list) else [co["k"]] * n
    if len(ks) != n:
        raise ConfigError(f"[coupling] k lists {len(ks)} gains for {n} followers")
    coupling = CouplingGains(ks)
    ini = data.get("initial", {})
    check_keys(ini, ("low", "high", "xhat", "dhat", "Dhat"), "initial")
    initial = {k: number(ini, k, "initial", default=dv)
               for k, dv in (("low", -2.0), ("high", 2.0), ("xhat", 0.0), ("dhat", 0.0),
                             ("Dhat", 0.0))}
    if initial["high"] < initial["low"]:
        raise ConfigError(f"[initial] high = {initial['high']} < low = {initial['low']}")
    triggers = trigger_tables(data.get("trigger", {}), n)
    r = data.get("run", {})
    check_keys(r, ("t_end", "dt_out", "method", "rtol", "atol", "seed"), "run")
    method = r.get("method", "Radau")
    if method not in SOLVERS:
        raise ConfigError(f"[run] method {method!r} is unknown; valid: {', '.join(SOLVERS)}")
    run = RunSettings(
        t_end=number(r, "t_end", "run", 10.0, positive=True),
        dt_out=number(r, "dt_out", "run", 1e-3, positive=True),
        method=method,
        rtol=number(r, "rtol", "run", 1e-9, positive=True),
        atol=number(r, "atol", "run", 1e-11, positive=True),
        seed=check_seed(number(r, "seed", "run", 1, integer=True), "[run] seed"),
    )
    steps = run.t_end / run.dt_out
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ConfigError(f"[run] t_end = {run.t_end} must be a multiple of dt_out = {run.dt_out}")
    if not isinstance(co.get("compensate", True), bool):
        raise ConfigError(f"[coupling] compensate must be true or false, got "
                          f"{co['compensate']!r}")
    net = data.get("network", {})
    check_keys(net, ("hold",), "network")  # the continuous simulator's channel is ideal
    hold, _ = network_table(net, n, run.seed)
    return LinearScenario(
        name=str(data.get("name", "linear")), system=system, graph=graph, observer=observer,
        coupling=coupling, D=D, initial=initial, triggers=triggers, run=run,
        compensate=bool(co.get("compensate", True)), raw=data, hold=hold,
    )


def load_linear(name_or_path) -> LinearScenario:
    """Load and parse a linear scenario by built-in name or path."""
    return parse(load(name_or_path))
