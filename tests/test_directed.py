"""Directed graphs everywhere: the law against a plain per-agent loop (tests/reference_impl.py),
the sampled loop on an ideal and a lossy channel, the continuous loop's right-hand side and
Jacobian, the paper's example on a directed graph, a robot run, both readers' ``directed``
keys and their refusals."""

from __future__ import annotations

import copy
import dataclasses
import re

import numpy as np
import pytest
from linear_plant import LinearPlant
from reference_impl import agent_input, agent_input_views, flat_loop_rhs, plain_loop

import scenarios
from controllers.errors import BadGraph, BadValue, ConfigError, MissingKey, UnknownKey
from controllers.graphs.graph import Graph
from controllers.law.consensus import ConsensusLaw
from controllers.model.leader import Leader
from controllers.network.channel import ChannelConfig
from controllers.observer.adaptive import Observer
from controllers.sim.events import simulate
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.loop import SampledLoop, stack_records
from scenarios.linear import parse as parse_linear
from scenarios.robots import parse as parse_robots

# the paper's five followers on one-way links: 0 -> 2 -> 1 -> 4 -> 3 -> 2 and 4 -> 1's
# neighbour 0 hears 3; the leader pinned at 0 and 3 (as the paper pins 1, 3, 4 of five)
EDGES = [(0, 2), (2, 1), (1, 4), (4, 3), (3, 2), (3, 0)]
DIRECTED = Graph.from_edges(5, EDGES, [1.0, 0.0, 0.0, 1.0, 0.0], [1.0, 2.0, 0.5, 1.5, 1.0, 0.7],
                            directed=True)


def test_the_directed_graph_is_not_symmetric_and_rooted():
    a = DIRECTED.adjacency
    assert not np.allclose(a, a.T)
    assert a[2, 0] == 1.0 and a[0, 2] == 0.0  # 2 hears 0, 0 does not hear 2
    assert DIRECTED.unreachable == []


def test_law_on_a_directed_graph_equals_the_per_agent_loop(paper):
    law = ConsensusLaw(paper.system, DIRECTED, paper.coupling)
    rng = np.random.default_rng(3)
    n = DIRECTED.n
    for t in (0.0, 0.4, 2.1):
        held, x0, dhat = rng.normal(size=(n, 1)), rng.normal(size=1), rng.normal(size=(n, 1))
        want = np.array([agent_input(law, i, t, held, x0, dhat[i]) for i in range(n)])
        np.testing.assert_allclose(law(t, held, x0, dhat), want, rtol=0, atol=1e-13)
        views = rng.normal(size=(n, n, 1))
        want = np.array([agent_input_views(law, i, t, held, views, x0, dhat[i])
                         for i in range(n)])
        np.testing.assert_allclose(law.with_views(t, held, views, x0, dhat), want, rtol=0,
                                   atol=1e-13)
        # a view of a follower agent i does not hear changes nothing for i
        other = views.copy()
        other[0, 2] += 5.0  # 0 does not hear 2
        np.testing.assert_array_equal(law.with_views(t, held, other, x0, dhat)[0],
                                      law.with_views(t, held, views, x0, dhat)[0])


def _sampled(paper, trigger, channel=None, hold=None):
    cl = paper.continuous_loop()
    plant = LinearPlant(paper.system, paper.D, cl.x_init, cl.d_init)
    obs = Observer(paper.system, paper.observer, cl.xhat_init, cl.dhat_init, cl.Dhat_init)
    law = ConsensusLaw(paper.system, DIRECTED, paper.coupling)
    return SampledLoop(plant, obs, trigger, law, Leader(paper.system.A, cl.x0_init), 1e-3,
                       channel=channel, hold=hold)


def _run(loop, steps):
    recs, xs = [], []
    for _ in range(steps):
        xs.append(loop.plant.true_state())
        recs.append(loop.step())
    out = stack_records(recs)
    out["x"] = np.array(xs)
    return out


@pytest.mark.parametrize("lossy", [False, True])
@pytest.mark.slow
def test_sampled_loop_on_a_directed_graph_against_the_per_agent_loop(paper, lossy):
    """The fast loop against the same loop whose law is evaluated one agent at a time: the
    same broadcasts and trajectories equal to round-off, on an ideal channel and on a lossy
    one (each receiver its own copies, sent only to the followers that hear the sender)."""
    channel = ChannelConfig(loss=0.3, seed=5) if lossy else None

    def make():
        return _sampled(paper, paper.trigger("static", threshold=0.01), channel)

    fast, ref = make(), plain_loop(make(), per_agent=True)
    a, b = _run(fast, 1000), _run(ref, 1000)
    np.testing.assert_array_equal(a["fire"], b["fire"])
    assert a["fire"].sum() >= 10
    for key in ("xhat", "dhat", "u", "x"):
        scale = np.abs(b[key]).max()
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12 * scale, err_msg=key)
    net = fast.network
    got = net.received
    # copies travel only from a sender to the followers that hear it
    assert np.all(got[DIRECTED.adjacency == 0] == 0)
    hearing = DIRECTED.adjacency > 0
    assert np.all(got[hearing] <= net.counts[np.nonzero(hearing)[1]])
    if lossy:
        assert np.any(got[hearing] < net.counts[np.nonzero(hearing)[1]])  # some were lost
    else:
        np.testing.assert_array_equal(got, hearing * net.counts[None, :])


@pytest.mark.parametrize("hold", ["zoh", "model", "closed"])
def test_flat_loop_on_a_directed_graph_rhs_and_jacobian(paper, hold):
    loop = dataclasses.replace(paper.continuous_loop(), graph=DIRECTED, hold=hold)
    for mech in ("dynamic", "relative"):
        lp = FlatLoop(loop, paper.trigger(mech))
        rng = np.random.default_rng(1)
        y = lp.initial() + 0.1 * rng.normal(size=lp.layout.size)
        lp.set_held(lp.held + 0.2)
        t = 0.7
        np.testing.assert_allclose(lp.rhs(t, y), flat_loop_rhs(lp, t, y), rtol=1e-12,
                                   atol=1e-12)
        J = lp.jac(t, y)
        h = 1e-6
        fd = np.empty_like(J)
        for k in range(len(y)):
            e = np.zeros_like(y)
            e[k] = h
            fd[:, k] = (lp.rhs(t, y + e) - lp.rhs(t, y - e)) / (2 * h)
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


def _paper_directed() -> dict:
    data = copy.deepcopy(scenarios.load("paper"))
    data["graph"] = {"n": 5, "edges": [list(e) for e in EDGES], "directed": True,
                     "pinning": [1, 0, 0, 1, 0]}
    return data


def test_paper_example_on_a_directed_graph_runs(paper):
    sc = parse_linear(_paper_directed())
    assert sc.graph.directed
    np.testing.assert_array_equal(sc.graph.adjacency > 0, DIRECTED.adjacency > 0)
    tr = simulate(sc.continuous_loop(), sc.trigger("dynamic"), 4.0, dt_out=1e-2,
                  rtol=sc.run.rtol, atol=sc.run.atol)
    err = np.abs(tr.consensus_error).max(axis=(1, 2))
    assert np.all(np.isfinite(tr.x))
    assert tr.counts.sum() > 0
    # measured: the largest |x_i - x0| falls from 1.75 at t = 0 to 0.0055 at t = 4 s
    assert err[-1] < 0.05 * err[0]


def test_linear_reader_directed_keys_and_refusals():
    data = _paper_directed()
    data["graph"]["pinning"] = [0, 0, 0, 0, 1]  # pinned at 4: 4 -> 3 -> 0 -> 2 -> 1, rooted
    assert parse_linear(data).graph.unreachable == []
    data["graph"]["edges"] = [[0, 2], [2, 1], [4, 3], [3, 2], [3, 0]]  # nobody reaches 1 -> 4
    data["graph"]["pinning"] = [1, 0, 0, 0, 0]
    with pytest.raises(BadGraph, match=r"cannot reach followers \[3, 4\]"):
        parse_linear(data)
    data["graph"]["directed"] = "yes"
    with pytest.raises(BadValue, match=r"\[graph\] directed must be true or false"):
        parse_linear(data)
    # an asymmetric adjacency without directed = true is refused, and says what to write
    adj = (DIRECTED.adjacency > 0).astype(float).tolist()
    data["graph"] = {"adjacency": adj, "pinning": [1, 0, 0, 1, 0]}
    with pytest.raises(BadValue, match="directed = true"):
        parse_linear(data)
    data["graph"]["directed"] = True
    np.testing.assert_array_equal(parse_linear(data).graph.adjacency, adj)


def test_robot_reader_directed_key_and_refusals(transport_data):
    data = copy.deepcopy(transport_data)
    data.setdefault("team", {})["directed"] = True  # the ring 0 -> 1 -> 2 -> 3 -> 0, pinned 0, 2
    sc = parse_robots(data)
    np.testing.assert_array_equal(sc.graph.adjacency > 0, [[0, 0, 0, 1], [1, 0, 0, 0],
                                                           [0, 1, 0, 0], [0, 0, 1, 0]])
    data["team"]["graph"] = "path"  # 0 -> 1 -> 2 -> 3 pinned at 0, 2: rooted
    assert parse_robots(data).graph.directed
    data["team"]["pinned"] = [3]  # the end of the chain reaches nobody
    with pytest.raises(BadGraph, match=r"\[team\] graph \(directed\).*cannot reach followers "
                                       r"\[0, 1, 2\]"):
        parse_robots(data)
    data["team"]["graph"] = [[0, 1], [1, 9]]
    data["team"]["pinned"] = [0]
    with pytest.raises(BadValue, match=r"\[team\] graph \(directed\): edge \(1, 9\) names a "
                                       r"follower outside 0..3"):
        parse_robots(data)
    data["team"]["directed"] = 1
    with pytest.raises(BadValue, match=r"\[team\] directed must be true or false"):
        parse_robots(data)


def test_a_robot_run_on_a_directed_graph(transport_data):
    """A short robot run on the directed ring: it runs, copies go along the links only,
    and the team keeps the payload up and heads for the goal."""
    from robots.run import simulate_robots

    data = copy.deepcopy(transport_data)
    data.setdefault("team", {})["directed"] = True
    sc = parse_robots(data, seconds=3.0)
    run = simulate_robots(sc)
    assert run.result.stopped is None
    assert sum(r.transmissions for r in run.result.robots) > 0
    # who each robot hears: its predecessor on the ring only
    assert sc.graph.neighbours(0).tolist() == [3] and sc.graph.receivers(0).tolist() == [1]


# -- switching schedules in the linear reader ----------------------------------------------
def _schedule_data(entries) -> dict:
    data = copy.deepcopy(scenarios.load("paper"))
    data["graph"] = {"n": 5, "pinning": [1, 0, 1, 1, 0], "schedule": entries}
    return data


RING = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]]


def test_linear_reader_reads_a_schedule():
    sc = parse_linear(_schedule_data([
        {"t": 0, "edges": RING},
        {"t": 1.5, "edges": [[0, 1], [1, 2], [2, 3], [3, 4]], "pinning": [0, 0, 0, 0, 1],
         "directed": True, "rooted": False},
        {"t": 2.0, "laplacian": [[1, -1, 0, 0, 0], [-1, 2, -1, 0, 0], [0, -1, 2, -1, 0],
                                 [0, 0, -1, 2, -1], [0, 0, 0, -1, 1]]},
    ]))
    assert sc.schedule.times == (0.0, 1.5, 2.0)
    assert sc.graph is sc.schedule.graphs[0]
    g = sc.schedule.graphs[1]
    assert g.directed and g.unreachable == [0, 1, 2, 3]  # pinned at the end of 0 -> ... -> 4
    np.testing.assert_array_equal(sc.schedule.graphs[2].pinning, [1, 0, 1, 1, 0])
    loop = sc.continuous_loop()
    assert loop.schedule is sc.schedule
    # the preset extends the paper: its schedule replaces the paper's Laplacian
    preset = scenarios.linear.load_linear_scenario("paper_switching")
    assert preset.schedule.times == (0.0, 2.5, 5.0, 6.0)
    assert preset.schedule.facts(preset.run.t_end)["rooted_share"] == pytest.approx(0.9)
    from experiments.paper import _schedule_summary

    summary = _schedule_summary(preset)  # what detc paper writes to summary.json
    assert summary["times"] == [0.0, 2.5, 5.0, 6.0]
    assert summary["unrooted"] == [{"from": 5.0, "to": 6.0, "unreachable": [1, 4]}]
    assert summary["shortest_between_switches"] == 1.0


@pytest.mark.parametrize("entries, error, match", [
    ([{"t": 0.5, "edges": RING}], BadValue,
     r"\[graph\] schedule: the first graph must come into force at t = 0, got t = 0.5"),
    ([{"t": 0, "edges": RING}, {"t": 2, "edges": RING}, {"t": 1, "edges": RING}], BadValue,
     r"\[graph\] schedule: switch times must increase strictly; 1 after 2"),
    ([{"t": 0, "edges": RING, "graph": "ring"}], UnknownKey,
     r"unknown key 'graph' in \[graph.schedule entry 0\]; valid keys: adjacency, directed, "
     r"edges, laplacian, pinning, rooted, t, weights"),
    ([{"edges": RING}], MissingKey, r"\[graph.schedule entry 0\] is missing the key 't'"),
    ([{"t": 0, "edges": RING}, {"t": 1, "edges": [[0, 1], [1, 7]]}], BadValue,
     r"\[graph.schedule entry 1\] \(t = 1\): edge \(1, 7\) names a follower outside 0..4"),
    ([{"t": 0, "edges": RING}, {"t": 1, "edges": [[0, 1], [2, 3]]}], BadGraph,
     r"\[graph.schedule entry 1\] \(t = 1\): the follower graph is not connected"),
    ([{"t": 0, "edges": RING}, {"t": 1, "edges": RING, "rooted": "no"}], BadValue,
     r"\[graph.schedule entry 1\] rooted must be true or false"),
    ([{"t": 0}], MissingKey, r"\[graph.schedule entry 0\] needs one of laplacian"),
    ([], BadValue, r"\[graph\] schedule must be a non-empty list"),
])
def test_linear_reader_refuses_a_bad_schedule(entries, error, match):
    with pytest.raises(error, match=match):
        parse_linear(_schedule_data(entries))


def test_schedule_and_a_graph_at_once_and_the_closed_hold_are_refused():
    data = _schedule_data([{"t": 0, "edges": RING}])
    data["graph"]["edges"] = RING
    with pytest.raises(BadValue, match=r"\[graph\] gives schedule and edges"):
        parse_linear(data)
    data = _schedule_data([{"t": 0, "edges": RING}])
    data["network"] = {"hold": "closed"}
    with pytest.raises(BadValue, match="closed.*cannot follow a \\[graph\\] schedule"):
        parse_linear(data)
    with pytest.raises(ConfigError, match="closed hold cannot follow"):
        parse_linear(_schedule_data([{"t": 0, "edges": RING}])).continuous_loop(hold="closed")


# -- what detc check says -------------------------------------------------------------------
#: Three of the paper's followers with constant gains k_i = 0.5 (one vertex of the gains' box:
#: the check is cheap), as a variant of the preset.
THREE = """
extends = "paper"
name = "three"
[observer]
G1 = [1.2191, 0.0269, 0.0172]
G2 = [1.1819, 1.1721, 0.7539]
P = [0.5609, 0.0897, 0.2531]
[disturbance]
D = [0.803, 0.912, 0.7943]
[coupling]
k = [0.5, 0.5, 0.5]
[run]
t_end = 3.0
[graph]
n = 3
pinning = [1, 0, 0]
"""


def test_detc_check_on_a_schedule_with_a_directed_and_an_unrooted_graph(tmp_path, capsys):
    """Theorem 3's lines per graph; the directed graph's are 'not covered', never certified,
    and so is the certificate; the facts of the graphs visited are printed."""
    from detc.cli import main

    path = tmp_path / "sw.toml"
    path.write_text(THREE + """schedule = [
  { t = 0, edges = [[0, 1], [1, 2]] },
  { t = 1, edges = [[0, 1], [1, 2], [2, 0]], directed = true, pinning = [0, 0, 1] },
  { t = 2, edges = [[1, 2]], rooted = false },
]
""")
    assert main(["check", str(path)]) == 1  # not covered
    out = capsys.readouterr().out
    lines = out.splitlines()
    directed = [ln for ln in lines if "graph 1 (t = 1..2 s)" in ln]
    assert len(directed) == 8  # (3.22), (3.23), joint, r1 + 1/c2 < r4, in both readings
    assert all(ln.strip().startswith("not covered") for ln in directed)
    assert all("as evaluated" in ln for ln in directed)
    undirected = [ln for ln in lines if "graph 0 (t = 0..1 s)" in ln]
    assert len(undirected) == 8
    assert any(ln.strip().startswith("certified") for ln in undirected)
    assert "graph 2 (t = 2..3 s; followers [1, 2] out of the leader's reach" in out
    assert re.search(r"\n  not covered +a graph of the schedule is directed  \(not covered:", out)
    assert "certificate: the proof reading (the default): not covered" in out
    for fact in ("3 graphs over [0, 3] s, switches at 1, 2 s",
                 "shortest time between switches: 1 s",
                 "share of time with a spanning tree rooted at the leader: 66.67 %",
                 "from 2 to 3 s the leader does not reach followers [1, 2]",
                 "a visited graph is directed: not covered"):
        assert fact in out, fact


def test_a_directed_graph_is_never_certified(tmp_path, capsys):
    from detc.cli import main

    path = tmp_path / "dir.toml"
    path.write_text(THREE.replace("pinning = [1, 0, 0]", "pinning = [1, 0, 0]\n"
                                  "edges = [[0, 1], [1, 2], [2, 0]]\ndirected = true"))
    assert main(["check", str(path)]) == 1  # not covered
    out = capsys.readouterr().out
    theorem3 = [ln for ln in out.splitlines() if "] Theorem 3" in ln]
    assert len(theorem3) == 6 and all(ln.strip().startswith("not covered") for ln in theorem3)
    assert "certified" not in " ".join(theorem3).replace("NOT certified", "")
    assert re.search(r"\n  not covered +the graph is directed  \(not covered:", out)
    assert "no published result" in out and "arXiv:1502.03500" in out
    assert "certificate: the proof reading (the default): not covered" in out


@pytest.mark.slow
def test_a_schedule_is_certified_only_if_every_graph_is(tmp_path):
    from controllers.graphs.schedule import Schedule
    from controllers.theorems.conditions import check_all, check_schedule

    path = tmp_path / "three.toml"
    path.write_text(THREE + "edges = [[0, 1], [1, 2]]\n")
    sc = parse_linear(scenarios.load(path))
    d = max(float(np.linalg.norm(D, 2)) for D in sc.D)
    # k |L + Gamma| far beyond what A = -12 absorbs
    strong = Graph.from_edges(3, [(0, 1), (1, 2)], [1, 0, 0], [60.0, 60.0])
    rest = (sc.observer, sc.coupling, d, 3.0, sc.trigger("dynamic"))
    good = check_schedule(sc.system, Schedule((0.0, 2.0), (sc.graph, sc.graph)), *rest)
    mixed = check_schedule(sc.system, Schedule((0.0, 2.0), (sc.graph, strong)), *rest)
    alone = check_all(sc.system, strong, *rest)

    def line(checks, name, reading="proof"):
        return next(c for c in checks if c.name.startswith(name) and c.reading == reading)

    assert not line(alone, "Theorem 3, jointly").certified  # the strong graph fails alone
    assert line(good, "Theorem 3, jointly, graph 1").certified
    assert line(good, "Theorem 3 under the schedule").certified
    assert line(mixed, "Theorem 3, jointly, graph 0").certified
    assert not line(mixed, "Theorem 3, jointly, graph 1").certified
    assert not line(mixed, "Theorem 3 under the schedule").certified
    # the joint line's margin is the worst graph's
    assert line(mixed, "Theorem 3 under the schedule").margin == pytest.approx(
        line(mixed, "Theorem 3, jointly, graph 1").margin)
