"""The imperfect network's figure and tables (experiments/network_figures.py) on made rows."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.colors import to_hex

from experiments.figure_style import DEFAULT_COLOUR, FAILURE_COLOUR, RIVAL_COLOUR
from experiments.network_figures import (
    default_line,
    first_failures,
    network_figure,
    network_report,
    network_rival,
)


def _row(variant, hold, loss=0.0, delay=0.0, seed=0, delivered=True, rms=0.03, fail=None):
    return {"plant": "robots", "scenario": "transport", "status": "ok", "variant": variant,
            "mechanism": variant.split("(")[0], "hold": hold, "loss": loss, "delay": delay,
            "seed": seed,
            "payload_delivered": delivered, "rms_consensus_error": rms,
            "transmissions_total": 100, "transmissions_per_agent_per_second": 1.25,
            "fail_robot": fail, "fail_time": None if fail is None else 8.0}


def _rows():
    rows = []
    for seed in (0, 1):
        for loss in (0.0, 0.2, 0.6):
            # the clock fails on seed 1 from 60 % loss; the dynamic rule never does
            rows.append(_row("periodic(period=0.1)", "zoh", loss=loss, seed=seed,
                             delivered=not (loss == 0.6 and seed == 1)))
            rows.append(_row("dynamic", "model", loss=loss, seed=seed))
        for delay in (0.05, 0.2):
            rows.append(_row("periodic(period=0.1)", "zoh", delay=delay, seed=seed))
            rows.append(_row("dynamic", "model", delay=delay, seed=seed,
                             delivered=delay < 0.1))
        rows.append(_row("dynamic", "model", loss=0.2, delay=0.05, seed=seed, rms=0.06))
        rows.append(_row("dynamic", "model", fail=1, seed=seed, delivered=False))
    return rows


def test_first_failures_per_mechanism_and_hold():
    ff = first_failures(_rows())
    assert ff[("periodic(period=0.1)", "zoh")]["loss"] == 0.6
    assert ff[("periodic(period=0.1)", "zoh")]["delay"] is None
    assert ff[("dynamic", "model")]["loss"] is None
    assert ff[("dynamic", "model")]["loss_max"] == 0.6
    assert ff[("dynamic", "model")]["delay"] == 0.2  # the failed-radio rows do not count


def test_network_figure_and_section(tmp_path):
    path = network_figure(_rows(), tmp_path / "network.png")
    assert path.stat().st_size > 10_000
    text = "\n".join(network_report(_rows(), path))
    assert "![network](network.png)" in text
    assert "| periodic(period=0.1) | zoh | 60 % | none up to 200 ms |" in text
    assert "| dynamic | model | none up to 60 % | 200 ms |" in text
    assert "| dynamic | model | 0.03 | 0.06 | 2 | 100 | 100 | 2/2 |" in text
    assert "against radio failure" in text and "| 0/2 |" in text
    assert network_report([r for r in _rows() if not r["loss"] and not r["delay"]
                            and r["fail_robot"] is None], None) == []


def test_network_figure_draws_the_default_and_its_rival_strong(tmp_path, monkeypatch):
    rows = _rows() + [_row("periodic(period=0.26)", "model", loss=loss, seed=seed, rms=0.08)
                      for seed in (0, 1) for loss in (0.0, 0.2, 0.6)]
    # transport's rule is the dynamic one (no parameter set) with its closed hold; the rows
    # have it with the model hold only, which stands in
    assert default_line(rows) == ("dynamic", "model")
    # the rival delivers in every run (the 0.1 s clock does not at 60 % loss), at more error
    assert network_rival(rows, ("dynamic", "model")) == ("periodic(period=0.26)", "model")
    figs = []
    real = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    network_figure(rows, tmp_path / "network.png")
    (fig,) = figs
    try:
        text = "\n".join([t.get_text() for t in fig.texts]
                         + [t.get_text() for lg in fig.legends for t in lg.get_texts()])
        assert "Which rule and hold stay accurate when packets are lost or late?" in text
        assert "mean over seeds 0-1 (2) per point, bars min-max over seeds" in text
        assert "dynamic, model hold (default: the scenario's rule and hold)" in text
        assert "periodic(period=0.26), model hold (best rival)" in text
        error_vs_loss = fig.axes[0]
        colours = [to_hex(line.get_color()) for line in error_vs_loss.get_lines()
                   if line.get_marker() != "_"]  # not the caps of the min-max bars
        assert colours.count(to_hex(DEFAULT_COLOUR)) == 1
        assert colours.count(to_hex(RIVAL_COLOUR)) == 1
        assert colours.count(to_hex(FAILURE_COLOUR)) == 1  # the 0.1 s clock's 60 % loss
        assert len(colours) == 4  # and that clock's line, muted
    finally:
        real(fig)
