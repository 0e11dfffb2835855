"""What the figures draw: a run's inter-event times, a sweep's default and rival, on made data.

Checked through the figure objects (titles, lines, their colours), not pixels: each figure is
caught as it is closed.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_hex  # noqa: E402

from experiments.figure_style import DEFAULT_COLOUR, RIVAL_COLOUR, seeds_text  # noqa: E402
from experiments.sweep_figures import (  # noqa: E402
    default_variant,
    pareto_figure,
    rival_variant,
    roles,
    save_sweep_figures,
    transmissions_figure,
)
from robots.figures import inter_event_figure, inter_event_stats  # noqa: E402


@pytest.fixture
def caught(monkeypatch):
    """The figures closed during the test, in order (then really closed)."""
    figs = []
    real = plt.close

    def close(fig=None):
        if isinstance(fig, matplotlib.figure.Figure):
            figs.append(fig)
        else:
            real(fig)

    monkeypatch.setattr(plt, "close", close)
    yield figs
    for f in figs:
        real(f)


def _texts(fig) -> str:
    """Every text of a figure: its own, its axes' titles and its legends' entries."""
    parts = [t.get_text() for t in fig.texts]
    if fig._suptitle is not None:
        parts.append(fig._suptitle.get_text())
    for ax in fig.axes:
        parts.append(ax.get_title())
        legend = ax.get_legend()
        if legend is not None:
            parts += [t.get_text() for t in legend.get_texts()]
    for legend in fig.legends:
        parts += [t.get_text() for t in legend.get_texts()]
    return "\n".join(parts)


def _colours(ax) -> list[str]:
    return [to_hex(line.get_color()) for line in ax.get_lines()]


# -- a run's inter-event times -----------------------------------------------------------


def test_inter_event_stats_are_the_gaps_between_broadcasts_from_t0():
    st = inter_event_stats([[0.0, 0.5, 1.0, 3.0], [0.0]])
    assert st[0]["gaps"].tolist() == [0.5, 0.5, 2.0]
    assert (st[0]["n"], st[0]["min"], st[0]["median"]) == (3, 0.5, 0.5)
    assert st[0]["low"] == pytest.approx(0.5)
    assert st[1] is None  # never broadcast after t = 0


def test_inter_event_figure_draws_a_cdf_per_robot_and_marks_the_dwell(tmp_path, caught):
    instants = [[0.0, 0.5, 1.0, 1.5, 4.0], [0.0, 0.52, 2.0], [0.0]]
    path = inter_event_figure(instants, tmp_path / "inter_event.png", dwell=0.5, ctrl_dt=0.1,
                              dwell_delayed=[2, 0, 0], dwell_delayed_share=[0.5, 0.0, None],
                              team_delayed_share=2 / 6)
    assert path.stat().st_size > 5_000
    (fig,) = caught
    (ax,) = fig.axes
    assert ax.get_xscale() == "log"
    text = _texts(fig)
    assert "How long does each robot stay silent between broadcasts?" in text
    assert "the dwell delayed 2 of the team's broadcasts, 33%" in text
    assert "robot 0: 4 gaps, min 0.5 s, p5 0.5 s, median 0.5 s; dwell delayed 2 (50%)" in text
    assert "robot 2: no broadcast after t = 0" in text
    assert "no proven lower bound" in text
    assert "dwell 0.5 s" in text and "control period 0.1 s" in text
    # a step line per robot that sent (robot 2: an empty legend line), the dwell and the period
    lines = ax.get_lines()
    xs = [line.get_xdata() for line in lines]
    assert len(lines) == 5
    assert sorted(np.asarray(xs[0], float))[0] == 0.5 and len(xs[2]) == 0
    dwell_line = [x for x in xs if len(x) == 2 and np.allclose(np.asarray(x, float), 0.5)]
    assert dwell_line


def test_inter_event_figure_without_a_dwell_marks_none_and_names_a_far_period(tmp_path,
                                                                               caught):
    inter_event_figure([[0.0, 2.0, 5.0]], tmp_path / "ie.png", dwell=0.0, ctrl_dt=0.01)
    (fig,) = caught
    text = _texts(fig)
    assert "dwell" not in text.replace("dwell delayed", "")
    assert "left of the axis" in text  # the 0.01 s period is two decades below the gaps
    assert len(fig.axes[0].get_lines()) == 1


# -- a sweep: the default and its rival ----------------------------------------------------


def _row(variant, amp, seed, tx, err, **params):
    mech = variant.split("(")[0]
    return {"study": "transport", "plant": "robots", "scenario": "transport", "status": "ok",
            "variant": variant, "mechanism": mech, "amplitude": amp, "seed": seed,
            "frequency": 0.6, "friction": None, "hold": "closed",
            "transmissions_per_agent_per_second": tx, "rms_consensus_error": err,
            "rms_disturbance_estimation_error": 0.1, **params}


def _sweep_rows():
    rows = []
    for seed in (0, 1, 2):
        for amp in (5.0, 20.0):
            k = 1.0 + 0.01 * seed
            rows += [
                _row("dynamic(dwell=0.5)", amp, seed, 1.0 * k, 0.05 * k, dwell=0.5),
                _row("dynamic(dwell=0)", amp, seed, 2.0 * k, 0.045 * k, dwell=0.0),
                # the rival: fewer messages at the default's error
                _row("static(threshold=0.0004)", amp, seed, 0.8 * k, 0.051 * k,
                     threshold=0.0004),
                _row("static(threshold=0.004)", amp, seed, 0.3 * k, 0.09 * k, threshold=0.004),
                _row("periodic(period=0.1)", amp, seed, 10.0, 0.03 * k, period=0.1),
                _row("periodic(period=0.5)", amp, seed, 2.0, 0.08 * k, period=0.5),
            ]
    return rows


def test_the_default_is_the_scenarios_rule_and_the_rival_matches_its_error():
    rows = _sweep_rows()
    assert default_variant(rows) == ("dynamic(dwell=0.5)", True)  # transport's dwell is 0.5
    ro = roles(rows, "robots")
    assert ro["rival"] == "static(threshold=0.0004)"
    assert list(ro["of"].values()).count("other") == 4
    # a scenario that cannot be read: the first variant stands in, flagged
    other = [{**r, "scenario": "no-such-scenario"} for r in rows]
    assert default_variant(other) == ("dynamic(dwell=0)", False)  # first by its parameters
    # without a variant at the default's error, the closest in error is the rival
    ops = {5.0: {"d": (1.0, 0.05, "dynamic", 3), "a": (0.5, 0.07, "static", 3),
                 "b": (0.4, 0.09, "static", 3)}}
    assert rival_variant(ops, "d") == "a"
    assert rival_variant({5.0: {"d": (1.0, 0.05, "dynamic", 3)}}, "d") is None


def test_seeds_text_names_the_seeds_behind_each_point():
    assert seeds_text([{"seed": s} for s in (0, 1, 2, 3, 7)]) == \
        "mean over seeds 0-3, 7 (5) per point"
    assert seeds_text([{"seed": 4}]) == "mean over seed 4 (1) per point"


def test_pareto_figure_shows_the_default_and_rival_strong_and_the_rest_muted(tmp_path,
                                                                             caught):
    rows = _sweep_rows()
    pareto_figure(rows, "transport", "robots", tmp_path / "p.png")
    (fig,) = caught
    text = _texts(fig)
    assert "transport: which rule sends the fewest messages for the error it leaves?" in text
    assert "mean over seeds 0-2 (3) per point" in text
    assert "dynamic(dwell=0.5) (default: the scenario's rule)" in text
    assert "static(threshold=0.0004) (best rival)" in text
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 2  # one per amplitude
    for ax in panels:
        colours = _colours(ax)
        assert colours.count(to_hex(DEFAULT_COLOUR)) == 1
        assert colours.count(to_hex(RIVAL_COLOUR)) == 1
        assert sum(c not in (to_hex(DEFAULT_COLOUR), to_hex(RIVAL_COLOUR)) for c in colours) \
            >= 4  # the four others, and the dashed front
        names = {t.get_text() for t in ax.texts}
        assert names == {"dynamic(dwell=0.5)", "static(threshold=0.0004)"}


def test_amplitude_figures_draw_one_line_per_variant_with_two_bands(tmp_path, caught):
    rows = _sweep_rows()
    transmissions_figure(rows, "transport", "robots", tmp_path / "t.png")
    (fig,) = caught
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 6
    assert len(ax.collections) == 2  # min-max bands: the default's and the rival's only
    assert "how do the messages grow with the disturbance?" in _texts(fig)


@pytest.mark.slow
def test_a_study_of_one_amplitude_gets_the_pareto_figure_only(tmp_path):
    rows = [r for r in _sweep_rows() if r["amplitude"] == 5.0]
    done = save_sweep_figures(rows, tmp_path)
    assert [p.name for p in done["transport"]] == ["transport_pareto.png"]
    done = save_sweep_figures(_sweep_rows(), tmp_path)
    assert [p.name for p in done["transport"]] == [
        "transport_pareto.png", "transport_transmissions.png", "transport_error.png"]


@pytest.mark.slow
def test_every_run_figure_asks_its_question(tmp_path, caught):
    from robots.figures import save_run_figures

    k, n = 40, 2
    t = np.arange(k) * 0.05
    rng = np.random.default_rng(0)
    arr = {"t": t, "xhat": rng.normal(size=(k, n, 2)), "x_true": rng.normal(size=(k, n, 2)),
           "x0": np.zeros((k, 2)), "d_true": rng.normal(size=(k, n, 2)),
           "dhat": rng.normal(size=(k, n, 4)),
           "trigger_state": np.linspace(1e-3, -1e-3, k)[:, None, None] * np.ones((1, n, 1))}
    instants = [[0.0, 0.5, 1.0, 1.6], [0.0, 0.7]]
    paths = save_run_figures(arr, instants, tmp_path, dwell=0.5, ctrl_dt=0.05,
                             dwell_delayed=[1, 0], dwell_delayed_share=[1 / 3, 0.0],
                             team_delayed_share=0.25)
    assert [p.name for p in paths] == ["consensus_error.png", "disturbance.png", "eta.png",
                                       "triggers.png", "inter_event.png"]
    questions = ["How far is each robot from its slot on the leader?",
                 "Does each observer's estimate dhat follow the disturbance its robot feels",
                 "Does each robot's dynamic variable eta_i(t) stay positive? (a 0.5 s dwell "
                 "lets it fall below zero)",
                 "When does each robot broadcast, against the ground and the gust?",
                 "How long does each robot stay silent between broadcasts?"]
    for fig, question in zip(caught, questions, strict=True):
        assert question in _texts(fig)
