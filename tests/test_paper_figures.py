"""The paper's figures (experiments/paper_figures.py) from short runs: every figure of the
paper's Section 4 that the runs allow, each with its curves, written as PNG and one PDF."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from controllers.sim.events import simulate


def test_the_figures_of_a_short_run_are_drawn_and_written(paper, tmp_path):
    from experiments.paper_figures import paper_figures, save_figures

    dyn = simulate(paper.continuous_loop(), paper.trigger("dynamic"), 0.2, dt_out=1e-2)
    static = simulate(paper.continuous_loop(), paper.trigger("static"), 0.2, dt_out=1e-2)
    curve = [{"mechanism": m, "hold": "zoh", "deviation": 1e-3 * (k + 1),
              "transmissions": 3 + k, "x": k} for m in ("static", "periodic", "dynamic")
             for k in (0, 1)]
    D_true = np.stack([np.asarray(D, float) for D in paper.D])
    figs = paper_figures(dyn, [(static, "static, c = 0.1")], D_true, curve)
    try:
        # figures 2-8 of the paper and the trade-off figure 9
        assert sorted(figs) == sorted(k for k in figs if k.startswith("fig"))
        assert {k.split("_")[0] for k in figs} == {f"fig{k}" for k in range(2, 10)}
        for stem, fig in figs.items():
            lines = [ln for ax in fig.axes for ln in ax.get_lines()]
            collections = [c for ax in fig.axes for c in ax.collections]
            assert lines or collections, stem  # every figure draws something
        # one curve per follower on a figure over time (figure 2: the state estimation error)
        fig2 = next(f for k, f in figs.items() if k.startswith("fig2"))
        assert len(fig2.axes[0].get_lines()) >= paper.n
        paths = save_figures(figs, tmp_path)
        assert [p.suffix for p in paths].count(".png") == len(figs)
        assert (tmp_path / "figures.pdf").stat().st_size > 10_000
        assert all(p.stat().st_size > 5_000 for p in paths if p.suffix == ".png")
    finally:
        for f in figs.values():
            plt.close(f)
