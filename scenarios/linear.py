"""Read a linear-plant scenario (``plant = "linear"``, e.g. the built-in ``paper``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.continuous_loop import ContinuousLoop
from controllers.errors import BadShape, BadValue, ConfigError, MissingKey, UnknownName
from controllers.events import SOLVERS
from controllers.gains import CouplingGains
from controllers.graph import Graph
from controllers.observer import ObserverGains
from controllers.system import LinearSystem, per_agent
from controllers.triggers import Trigger, make_trigger

from . import check_keys, check_seed, load, network_table, number, trigger_tables
from .check import CHECK, check_reading
from .keys import REQUIRED, Key, Section

TOP_KEYS = ("name", "description", "plant", "system", "graph", "observer", "disturbance",
            "coupling", "initial", "trigger", "run", "network", "check", "_source")

SYSTEM = Section("system", "The agents' model (3.1)-(3.2), the same for every follower.", (
    Key("A", REQUIRED, "1/s", "n1 x n1"),
    Key("C", REQUIRED, "", "n2 x n1"),
    Key("E1", REQUIRED, "", "n1 x m"),
    Key("E2", REQUIRED, "", "n2 x m"),
))
GRAPH = Section("graph", "The followers' undirected graph; give one of laplacian, adjacency "
                "or edges (with n).", (
    Key("laplacian", None, "", "N x N Laplacian L"),
    Key("adjacency", None, "", "N x N weighted adjacency a_ij"),
    Key("edges", None, "", "[[i, j], ...] (0-based), with n"),
    Key("weights", None, "", "one weight per edge (absent: 1)"),
    Key("n", None, "", "number of followers, with edges"),
    Key("pinning", REQUIRED, "", "gamma_i, one per follower (>= 0, at least one > 0)"),
))
OBSERVER = Section("observer", "The observer gains (3.4)-(3.5): one per follower, or one for "
                   "all.", (
    Key("G1", REQUIRED, "", "n1 x n2 each"),
    Key("G2", REQUIRED, "", "m x n2 each"),
    Key("P", REQUIRED, "", "m x n2 each: the adaptive law's gain"),
))
DISTURBANCE = Section("disturbance", "The true exosystems d_i' = D_i d_i (3.3).", (
    Key("D", REQUIRED, "1/s", "m x m each, one per follower or one for all"),
))
COUPLING = Section("coupling", "The law (3.15).", (
    Key("k", REQUIRED, "-", "k_i(t): a number or an expression of t, one for all or a list"),
    Key("compensate", True, "", "keep the -E1 dhat term"),
))
INITIAL = Section("initial", "Initial states: x_i(0), d_i(0) uniform in [low, high] from the "
                  "seed; the estimates' initial values.", (
    Key("low", -2.0, "", "lower bound of x_i(0), d_i(0)"),
    Key("high", 2.0, "", "upper bound, >= low"),
    Key("xhat", 0.0, "", "xhat_i(0), every entry"),
    Key("dhat", 0.0, "", "dhat_i(0), every entry"),
    Key("Dhat", 0.0, "1/s", "Dhat_i(0), every entry"),
))
RUN = Section("run", "Integration.", (
    Key("t_end", 10.0, "s", "simulated time, a multiple of dt_out"),
    Key("dt_out", 1e-3, "s", "output step"),
    Key("method", "Radau", "", " | ".join(SOLVERS)),
    Key("rtol", 1e-9, "-", "relative tolerance"),
    Key("atol", 1e-11, "-", "absolute tolerance"),
    Key("seed", 1, "", "seed of the initial states"),
))

#: Every table of a linear scenario (besides [trigger.NAME] and [network]).
SECTIONS = (SYSTEM, GRAPH, OBSERVER, DISTURBANCE, COUPLING, INITIAL, RUN, CHECK)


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

    def continuous_loop(self, seed: int | None = None, compensate: bool | None = None,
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
        raise BadValue(f"scenario {data.get('name')!r}: cannot use a value: {exc}") from None


def _parse(data: dict) -> LinearScenario:
    check_keys(data, TOP_KEYS, "scenario")
    if data.get("plant", "linear") != "linear":
        raise BadValue(f"scenario {data.get('name')!r} is not a linear-plant scenario")
    check_reading(data)
    sysd = data.get("system", {})
    check_keys(sysd, SYSTEM, "system")
    system = LinearSystem.from_values(sysd["A"], sysd["C"], sysd["E1"], sysd["E2"])
    g = data.get("graph", {})
    check_keys(g, GRAPH, "graph")
    if "laplacian" in g:
        graph = Graph.from_laplacian(g["laplacian"], g["pinning"])
    elif "adjacency" in g:
        graph = Graph(np.array(g["adjacency"], float), g["pinning"])
    elif "edges" in g:
        if "n" not in g:
            raise MissingKey("[graph] edges needs n, the number of followers")
        graph = Graph.from_edges(int(g["n"]), g["edges"], g["pinning"], g.get("weights"))
    else:
        raise MissingKey("[graph] needs one of laplacian, adjacency or edges (with n)")
    n = graph.n
    ob = data.get("observer", {})
    check_keys(ob, OBSERVER, "observer")
    observer = ObserverGains.from_values(system, n, ob["G1"], ob["G2"], ob["P"])
    dist = data.get("disturbance", {})
    check_keys(dist, DISTURBANCE, "disturbance")
    D = per_agent("disturbance.D", dist["D"], n, (system.m, system.m))
    co = data.get("coupling", {})
    check_keys(co, COUPLING, "coupling")
    ks = co["k"] if isinstance(co["k"], list) else [co["k"]] * n
    if len(ks) != n:
        raise BadShape(f"[coupling] k lists {len(ks)} gains for {n} followers")
    coupling = CouplingGains(ks)
    ini = data.get("initial", {})
    check_keys(ini, INITIAL, "initial")
    initial = {k: number(ini, k, "initial", default=INITIAL.default(k)) for k in INITIAL.names}
    if initial["high"] < initial["low"]:
        raise BadValue(f"[initial] high = {initial['high']} < low = {initial['low']}")
    triggers = trigger_tables(data.get("trigger", {}), n)
    r = data.get("run", {})
    check_keys(r, RUN, "run")
    method = RUN.get(r, "method")
    if method not in SOLVERS:
        raise UnknownName(f"[run] method {method!r} is unknown; valid: {', '.join(SOLVERS)}",
                          name=method, valid=SOLVERS)
    run = RunSettings(
        t_end=number(r, "t_end", "run", RUN.default("t_end"), positive=True),
        dt_out=number(r, "dt_out", "run", RUN.default("dt_out"), positive=True),
        method=method,
        rtol=number(r, "rtol", "run", RUN.default("rtol"), positive=True),
        atol=number(r, "atol", "run", RUN.default("atol"), positive=True),
        seed=check_seed(number(r, "seed", "run", RUN.default("seed"), integer=True),
                        "[run] seed"),
    )
    steps = run.t_end / run.dt_out
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise BadValue(f"[run] t_end = {run.t_end} must be a multiple of dt_out = {run.dt_out}")
    if not isinstance(COUPLING.get(co, "compensate"), bool):
        raise BadValue(f"[coupling] compensate must be true or false, got "
                          f"{co['compensate']!r}")
    net = data.get("network", {})
    check_keys(net, ("hold",), "network")  # the continuous simulator's channel is ideal
    hold, _ = network_table(net, n, run.seed)
    return LinearScenario(
        name=str(data.get("name", "linear")), system=system, graph=graph, observer=observer,
        coupling=coupling, D=D, initial=initial, triggers=triggers, run=run,
        compensate=bool(COUPLING.get(co, "compensate")), raw=data, hold=hold,
    )


def load_linear_scenario(name_or_path) -> LinearScenario:
    """Load and parse a linear scenario by built-in name or path."""
    return parse(load(name_or_path))
