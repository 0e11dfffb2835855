"""The model hold in the linear plant's continuous simulator (its right-hand side and Jacobian
are checked in test_continuous_loop): the reset at a broadcast, exact propagation between
events, Radau against the RK4 reference, no message from a team in consensus, and where the
hold is set."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from controllers.errors import ConfigError
from controllers.sim.continuous import Trajectory
from controllers.sim.events import simulate
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.reference import simulate_reference
from controllers.triggers import make_trigger
from scenarios import load
from scenarios.linear import parse


def test_a_broadcast_resets_only_the_firing_agents_hold(paper):
    lp = FlatLoop(dataclasses.replace(paper.continuous_loop(), hold="model"),
                  make_trigger("static", paper.n))
    y = np.random.default_rng(3).normal(size=lp.layout.size)
    fire = np.array([True, False, False, True, False])
    y2 = lp.broadcast(y, fire)
    np.testing.assert_array_equal(lp.layout.view(y2, "h")[fire], lp.layout.view(y, "xhat")[fire])
    np.testing.assert_array_equal(lp.layout.view(y2, "h")[~fire], lp.layout.view(y, "h")[~fire])
    mask = np.ones(lp.layout.size, bool)
    mask[lp.layout.slices["h"][0]] = False
    np.testing.assert_array_equal(y2[mask], y[mask])
    assert not np.shares_memory(y, y2)


def _worst_propagation_error(tr: Trajectory, A: np.ndarray) -> float:
    """Largest relative gap between the recorded hold and ``expm(A (t - t1)) h(t1)``, t1 the
    first output sample after each event, over every agent's inter-event intervals."""
    worst, checked = 0.0, 0
    for j, ev in enumerate(tr.events):
        bounds = [*ev, np.inf]
        for ta, tb in zip(bounds[:-1], bounds[1:], strict=True):
            idx = np.flatnonzero((tr.t > ta + 1e-9) & (tr.t < tb - 1e-9))
            for k in idx[1:]:
                want = expm(A * (tr.t[k] - tr.t[idx[0]])) @ tr.held[idx[0], j]
                scale = max(float(np.abs(tr.held[idx[0], j]).max()), 1e-300)  # 0: never sent
                worst = max(worst, float(np.abs(tr.held[k, j] - want).max()) / scale)
                checked += 1
    assert checked > 100
    return worst


@pytest.mark.slow
def test_model_hold_radau_agrees_with_rk4_reference_and_propagates_exactly(paper):
    loop = paper.continuous_loop(hold="model")
    fast = simulate(loop, paper.trigger("static", threshold=0.005), 1.0, dt_out=1e-2)
    ref = simulate_reference(loop, paper.trigger("static", threshold=0.005), 1.0, h=1e-4,
                             dt_out=1e-2)
    # measured: [21, 0, 0, 11, 0] for both (the zero-order hold sends [20, 0, 0, 9, 0])
    assert fast.counts.tolist() == ref.counts.tolist() == [21, 0, 0, 11, 0]
    # measured: event times 1.0e-10 apart, states (held included) 4.1e-10: Radau's rtol 1e-9
    # against RK4 h = 1e-4; the bounds leave a factor ~250, as in test_continuous_loop
    for ea, eb in zip(fast.events, ref.events, strict=True):
        np.testing.assert_allclose(ea, eb, rtol=0, atol=1e-7)
    for name in ("x", "xhat", "dhat", "Dhat", "held", "u"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-7,
                                   err_msg=name)
    # between events the hold is expm(A (t - t_k)) xhat(t_k): to round-off in the RK4
    # reference (measured 7e-15; RK4's own error (|A| h)^5 / 120 ~ 2e-17 per step), and to
    # the solver's tolerance in Radau, which integrates h' = A h with the rest (measured 3.6e-10
    # for rtol 1e-9)
    A = loop.system.A
    assert _worst_propagation_error(ref, A) < 1e-13
    assert _worst_propagation_error(fast, A) < 1e-8


@pytest.mark.parametrize("predictive", ["model", "closed"])
@pytest.mark.parametrize("mechanism", ["static", "dynamic", "relative"])
@pytest.mark.slow
def test_a_team_in_consensus_sends_nothing_under_a_predictive_hold(paper, mechanism,
                                                                 predictive):
    """x_i(0) = x0(0), exact estimates, no disturbance: the team moves as x' = A x (A = -12:
    from 1 to 0 within a second), which the model and closed holds predict (every pull point
    is the leader) and the zero-order hold does not."""
    n = paper.n
    ones, zeros = np.ones((n, 1)), np.zeros((n, 1))
    base = dataclasses.replace(paper.continuous_loop(), x_init=ones, x0_init=np.ones(1),
                               xhat_init=ones, d_init=zeros, dhat_init=zeros,
                               Dhat_init=np.zeros((n, 1, 1)))
    sent = {}
    for hold in ("zoh", predictive):
        tr = simulate(dataclasses.replace(base, hold=hold), paper.trigger(mechanism), 10.0,
                      dt_out=1e-2)
        sent[hold] = int(tr.counts.sum())
    # measured: zoh static 50, dynamic 20, relative 472
    assert sent[predictive] == 0 < sent["zoh"]


def test_hold_is_read_from_the_network_table_and_checked(paper):
    data = load("paper")
    assert parse(data).hold == "zoh" and paper.continuous_loop().hold == "zoh"
    sc = parse({**data, "network": {"hold": "model"}})
    assert sc.continuous_loop().hold == "model" and sc.continuous_loop(hold="zoh").hold == "zoh"
    with pytest.raises(ConfigError, match=r"\[network\] unknown hold 'foh'; valid holds: "
                                          r"zoh, model, closed$"):
        parse({**data, "network": {"hold": "foh"}})
    with pytest.raises(ConfigError, match=r"unknown key 'loss' in \[network\]; valid keys: hold"):
        parse({**data, "network": {"hold": "model", "loss": 0.1}})
    with pytest.raises(ConfigError, match="unknown hold 'foh'; valid holds: zoh, model, closed$"):
        paper.continuous_loop(hold="foh")


def test_the_sweeps_linear_task_takes_the_hold():
    from experiments.sweep.tasks import _run_linear

    def task(**extra):
        p = {"seed": 1, "amplitude": 1.0, "mechanism": "static", "threshold": 0.005,
             "seconds": 1.0, "dt_out": 1e-2, **extra}
        return {"params": p, "scenario_data": load("paper"), "options": {"reference": False}}

    runs = {h: _run_linear(task(hold=h))["transmissions_total"] for h in ("zoh", "model")}
    assert _run_linear(task())["transmissions_total"] == runs["zoh"]  # the default
    assert runs == {"zoh": 29, "model": 32}  # measured (as in the Radau/RK4 test above)


@pytest.mark.parametrize("pair", [("zoh", "closed"), ("model", "closed"), ("zoh", "model")])
@pytest.mark.slow
def test_the_tradeoff_figure_draws_every_hold_it_is_given(paper, pair):
    """fig9 draws the curves and the dynamic star of each hold in the summary's curve points,
    the closed hold included (it was left out when only zoh and model existed)."""
    import matplotlib.pyplot as plt

    from experiments.paper_figures import paper_figures

    dyn = simulate(paper.continuous_loop(), paper.trigger("dynamic"), 0.2, dt_out=1e-2)
    curve = [{"mechanism": m, "hold": h, "deviation": 1e-3 * (k + 1), "transmissions": 3 + k,
              "x": k} for h in pair for m in ("static", "periodic", "dynamic") for k in (0, 1)]
    figs = paper_figures(dyn, [], np.zeros((paper.n, 1, 1)), curve)
    try:
        labels = figs["fig9_tradeoff"].axes[0].get_legend_handles_labels()[1]
        for hold in pair:
            tag = "zero-order hold" if hold == "zoh" else f"{hold} hold"
            assert f"dynamic (3.16), {tag}" in labels, labels
            assert f"static over its parameter, {tag}" in labels, labels
    finally:
        for f in figs.values():
            plt.close(f)
