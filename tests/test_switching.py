"""A scheduled switching sequence in the continuous simulator of the linear plant
(controllers.graphs.schedule, controllers.sim.events): the schedule's checks and facts, and the
linear plant under switching against its plain RK4 reference (tests/reference_impl.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from reference_impl import simulate_switching_reference

from controllers.errors import BadShape, BadValue, ConfigError
from controllers.graphs.graph import Graph
from controllers.graphs.schedule import Schedule
from controllers.sim.events import simulate
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.reference import simulate_reference

PATH = Graph.from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)], [1, 0, 0, 0, 0])
# a directed ring 0 -> 1 -> 2 -> 3 -> 4 -> 0, the leader pinned at 2
CYCLE = Graph.from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)], [0, 0, 1, 0, 0],
                         directed=True)


def _switching(paper, times, graphs, **kw):
    sch = Schedule(times, graphs)
    return dataclasses.replace(paper.continuous_loop(), graph=graphs[0], schedule=sch, **kw)


def test_schedule_refuses_bad_times_naming_them():
    g = PATH
    with pytest.raises(BadValue, match=r"come into force at t = 0, got t = 0\.5"):
        Schedule((0.5, 1.0), (g, g), key="[graph] schedule")
    with pytest.raises(BadValue, match=r"\[graph\] schedule: .*increase strictly; 1 after 2"):
        Schedule((0.0, 2.0, 1.0), (g, g, g), key="[graph] schedule")
    with pytest.raises(BadValue, match="increase strictly; 1 after 1"):
        Schedule((0.0, 1.0, 1.0), (g, g, g))
    with pytest.raises(BadValue, match="finite"):
        Schedule((0.0, float("nan")), (g, g))
    with pytest.raises(BadShape, match="2 switch times for 1 graphs"):
        Schedule((0.0, 1.0), (g,))
    with pytest.raises(BadShape, match="entry 1 has 3"):
        Schedule((0.0, 1.0), (g, Graph.ring(3)))
    with pytest.raises(ConfigError, match="at least one"):
        Schedule((), ())


def test_schedule_lookup_and_facts():
    split = Graph.from_edges(5, [(0, 1), (2, 3), (3, 4)], [1, 0, 0, 0, 0], rooted=False)
    sch = Schedule((0.0, 1.0, 1.5, 4.0), (PATH, split, CYCLE, PATH))
    assert [sch.index_at(t) for t in (0.0, 0.99, 1.0, 1.2, 1.5, 3.9, 4.0, 9.0)] == [
        0, 0, 1, 1, 2, 2, 3, 3]
    assert sch.graph_at(1.0) is split
    facts = sch.facts(3.0)  # the run ends before the last switch
    assert facts["switches"] == [1.0, 1.5]
    assert facts["visited"] == [0, 1, 2]
    assert facts["unrooted"] == [(1.0, 1.5, [2, 3, 4])]
    assert facts["rooted_share"] == pytest.approx(2.5 / 3.0)
    assert facts["shortest_between_switches"] == pytest.approx(0.5)
    assert facts["directed"]
    still = Schedule((0.0,), (PATH,)).facts(2.0)
    assert still["switches"] == [] and still["rooted_share"] == 1.0
    assert still["shortest_between_switches"] == np.inf and not still["directed"]


def test_closed_hold_and_the_fixed_step_reference_refuse_a_schedule(paper):
    with pytest.raises(BadValue, match="closed hold cannot follow a switching schedule"):
        _switching(paper, (0.0, 0.5), (paper.graph, PATH), hold="closed")
    loop = _switching(paper, (0.0, 0.5), (paper.graph, PATH))
    with pytest.raises(BadValue, match="fixed graph"):
        simulate_reference(loop, paper.trigger("static"), 1.0)
    with pytest.raises(BadValue, match="schedule's first"):
        dataclasses.replace(loop, graph=PATH)


@pytest.mark.parametrize("hold", ["zoh", "model"])
@pytest.mark.slow
def test_paper_plant_under_switching_against_rk4_reference(paper, hold):
    # the paper's graph, then a directed ring pinned elsewhere, then a path: the relative rule
    # reads the disagreement z, which jumps at a switch, so agents fire at the switch itself
    loop = _switching(paper, (0.0, 0.1, 0.6), (paper.graph, CYCLE, PATH), hold=hold)
    trig = paper.trigger("relative")
    fast = simulate(loop, trig, 0.8, dt_out=1e-2)
    ts, ys, events = simulate_switching_reference(loop, paper.trigger("relative"), 0.8,
                                                  h=2e-4, dt_out=1e-2)
    assert fast.stats["switches"] == 2
    assert fast.counts.tolist() == [len(e) - 1 for e in events]
    assert fast.counts.sum() > 20
    at_switch = [t for e in fast.events for t in e if t == 0.1]
    assert at_switch  # broadcasts exactly at the switch time
    # measured: events at most 1.0e-9 apart, states 3.0e-10 (Radau rtol 1e-8 vs RK4
    # h = 2e-4, whose error ~h^4 is of that order); the bounds leave a factor of 100
    for ea, eb in zip(fast.events, events, strict=True):
        np.testing.assert_allclose(ea, eb, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fast.t, ts, rtol=0, atol=1e-12)
    lay = FlatLoop(loop, trig).layout
    for name in ("x", "x0", "d", "xhat", "dhat", "Dhat"):
        np.testing.assert_allclose(getattr(fast, name), lay.view_all(ys.T, name), rtol=0,
                                   atol=1e-7, err_msg=name)
    # the recorded input is the law of the graph in force at each sample
    for k in (5, 10, 30, 60, 79):
        g = loop.schedule.graph_at(fast.t[k])
        want = dataclasses.replace(loop, graph=g, schedule=None).law()(
            fast.t[k], fast.held[k], fast.x0[k], fast.dhat[k])
        np.testing.assert_allclose(fast.u[k], want, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_switch_changes_the_run_and_a_schedule_of_one_graph_does_not(paper):
    trig = "relative"
    plain = simulate(paper.continuous_loop(), paper.trigger(trig), 1.0, dt_out=1e-2)
    same = simulate(_switching(paper, (0.0, 0.5), (paper.graph, paper.graph)),
                    paper.trigger(trig), 1.0, dt_out=1e-2)
    # the same graph after a restart at 0.5 s: the run within the solver's tolerance
    np.testing.assert_allclose(same.x, plain.x, rtol=0, atol=1e-6)
    assert same.counts.tolist() == plain.counts.tolist()
    other = simulate(_switching(paper, (0.0, 0.5), (paper.graph, PATH)),
                     paper.trigger(trig), 1.0, dt_out=1e-2)
    k = int(np.searchsorted(other.t, 0.5))
    np.testing.assert_allclose(other.x[: k + 1], plain.x[: k + 1], rtol=0, atol=1e-6)
    assert np.max(np.abs(other.x[-1] - plain.x[-1])) > 1e-3



@pytest.mark.slow
def test_the_paper_figures_mark_every_switch_and_each_stretch_the_leader_misses(paper):
    """Under a schedule every figure over time draws a line at each switch inside the run and
    a band over each stretch without a rooted spanning tree (named by its followers); for the
    one fixed graph none of it."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    from experiments.paper import _schedule_summary
    from experiments.paper_figures import paper_figures
    from scenarios.linear import load_linear_scenario

    sc = load_linear_scenario("paper_switching")
    facts = _schedule_summary(sc)  # over the scenario's 10 s; the figures' run is shorter
    dyn = simulate(sc.continuous_loop(), sc.trigger("dynamic"), 0.2, dt_out=1e-2)
    timed = ("fig2_state_estimation_error", "fig3_disturbance_estimation_error", "fig4_Dhat",
             "fig5_consensus_error", "fig6_eta", "fig7_triggers_dynamic")
    for switching in (facts, None):
        figs = paper_figures(dyn, [], np.zeros((sc.n, 1, 1)), None, switching)
        try:
            for name in timed:
                for ax in figs[name].axes:
                    xs = sorted(float(line.get_xdata()[0]) for line in ax.get_lines()
                                if line.get_label() == "graph switch"
                                or (line.get_linestyle() == ":" and line.get_color() == "0.45"))
                    bands = [p for p in ax.patches if isinstance(p, (Polygon, Rectangle))
                             and p.get_facecolor()[:3] == plt.matplotlib.colors.to_rgb("0.85")]
                    if switching is None:
                        assert xs == [] and bands == [], name
                    else:
                        assert xs == [2.5, 5.0, 6.0], (name, xs)
                        assert len(bands) == 1, name
            if switching is not None:
                labels = figs["fig7_triggers_dynamic"].axes[0].get_legend_handles_labels()[1]
                assert "no path from the leader to 2, 5" in labels, labels
        finally:
            for f in figs.values():
                plt.close(f)
