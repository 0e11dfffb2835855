"""Figures 2-8 of the paper (and a trade-off figure) from linear-plant trajectories.

Each title keeps the paper's figure number and asks the question the figure answers
(:mod:`experiments.figure_style`); fig. 9 draws the dynamic rule in the default's strong
colour, the static rule (the paper's comparison, fig. 8) in the rival's, the clocks muted."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_pdf import PdfPages  # noqa: E402

from controllers.network.holds import DEFAULT_HOLD  # noqa: E402
from controllers.sim.continuous import Trajectory  # noqa: E402

from .figure_style import DEFAULT_COLOUR, MUTED_COLOUR, RIVAL_COLOUR, plain_ticks  # noqa: E402

MAX_POINTS = 2500  # per line: enough for the figures' width, and 4x faster to draw



#: fig9's line style and dynamic-star fill per hold (any hold the summary's curves carry)
HOLD_LINES = (("zoh", "-", "r"), ("model", "--", "none"), ("closed", ":", "none"))

def _agents(ax, t, values, ylabel, title, log=False):
    """Plot (K, N, c) values, one colour per follower, one line style per component.

    Long series are thinned to about MAX_POINTS samples, keeping the first and last.
    """
    values = values.reshape(values.shape[0], values.shape[1], -1)
    stride = max(1, len(t) // MAX_POINTS)
    t, values = t[::stride], values[::stride]
    styles = ["-", "--", ":", "-."]
    for i in range(values.shape[1]):
        for c in range(values.shape[2]):
            y = np.abs(values[:, i, c]) if log else values[:, i, c]
            label = f"follower {i + 1}" + (f" [{c}]" if values.shape[2] > 1 else "")
            ax.plot(t, y, styles[c % 4], color=f"C{i}", lw=1.3, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t (nondimensional time)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)


def _mark_switches(ax, switching: dict | None) -> None:
    """Draw a graph switching sequence on a time axis: a dotted grey line at each switch and
    a grey band over each stretch in which the leader does not reach every follower (with the
    followers it misses, numbered from 1 as in the legends). ``switching`` is the run
    summary's ``schedule`` (``switches``: times [s]; ``unrooted``: dicts ``from``, ``to`` [s],
    ``unreachable``: 0-based followers), or None (one fixed graph: nothing drawn)."""
    if not switching:
        return
    for k, ts in enumerate(switching["switches"]):
        ax.axvline(ts, color="0.45", ls=":", lw=1.0, zorder=0,
                   label="graph switch" if k == 0 else None)
    for k, span in enumerate(switching["unrooted"]):
        a, b, lost = span["from"], span["to"], span["unreachable"]
        who = ", ".join(str(i + 1) for i in lost)
        ax.axvspan(a, b, color="0.85", zorder=0,
                   label=f"no path from the leader to {who}" if k == 0 else None)


def _two_panel(t, values, ylabel, title, switching=None):
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for ax in (a, b):
        _mark_switches(ax, switching)
    _agents(a, t, values, ylabel, "linear scale")
    _agents(b, t, values, f"|{ylabel}|", "magnitude, log scale", log=True)
    fig.suptitle(title, fontsize=11.5, fontweight="bold")
    fig.tight_layout()
    return fig


def _raster(ax, traj: Trajectory, title: str, switching=None):
    _mark_switches(ax, switching)
    for i, ev in enumerate(traj.events):
        ax.vlines(ev, i + 0.6, i + 1.4, color=f"C{i}", lw=1.2)
        ax.text(traj.t[-1] * 1.01, i + 1, f"{len(ev) - 1}", va="center", fontsize=8)
    ax.set_yticks(range(1, len(traj.events) + 1))
    ax.set_ylabel("follower")
    ax.set_xlabel("t (nondimensional time)")
    ax.set_xlim(-0.02 * traj.t[-1], traj.t[-1] * 1.06)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="x")
    if switching:  # below the axis: the raster fills the panel up to the counts
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=2,
                  frameon=False)


def paper_figures(dyn: Trajectory, statics: list[tuple[Trajectory, str]], D_true: np.ndarray,
                  curve: list[dict] | None = None, switching: dict | None = None
                  ) -> dict[str, plt.Figure]:
    """Build the figures; keys are file stems (``fig2_state_estimation_error`` ...).

    ``switching``: the facts of a graph switching sequence (the summary's ``schedule``), drawn
    on every figure over time (:func:`_mark_switches`); None for the one fixed graph.

    ``statics`` lists the static-rule runs for figure 8, one panel each, with their labels
    (none: no figure 8). ``curve`` holds the trade-off points (``mechanism``, ``hold``,
    ``deviation``, ``transmissions``); each hold present is drawn in its style of
    :data:`HOLD_LINES` (zero-order solid, model dashed, closed dotted).
    """
    t = dyn.t
    figs = {}
    figs["fig2_state_estimation_error"] = _two_panel(
        t, dyn.state_error, "x_i - xhat_i",
        "Fig. 2: do the observers' state errors x_i - xhat_i vanish?", switching)
    figs["fig3_disturbance_estimation_error"] = _two_panel(
        t, dyn.disturbance_error, "d_i - dhat_i",
        "Fig. 3: do the disturbance-estimate errors d_i - dhat_i vanish?", switching)
    fig, ax = plt.subplots(figsize=(7, 4))
    _mark_switches(ax, switching)
    _agents(ax, t, dyn.Dhat, "Dhat_i(t)",
            "Fig. 4: does each adaptive estimate Dhat_i(t) reach the true D_i (dashed)?")
    for i in range(D_true.shape[0]):
        for v in np.ravel(D_true[i]):
            ax.axhline(v, color=f"C{i}", ls="--", lw=0.8, alpha=0.7)
    fig.tight_layout()
    figs["fig4_Dhat"] = fig
    figs["fig5_consensus_error"] = _two_panel(
        t, dyn.consensus_error, "x_i - x_0",
        "Fig. 5: do the followers reach consensus with the leader, x_i - x_0 -> 0?", switching)
    fig, ax = plt.subplots(figsize=(7, 4))
    _mark_switches(ax, switching)
    _agents(ax, t, dyn.trigger_state, "eta_i(t)",
            "Fig. 6: do the dynamic variables eta_i(t) stay positive?", log=True)
    fig.tight_layout()
    figs["fig6_eta"] = fig
    fig, ax = plt.subplots(figsize=(8, 3.2))
    _raster(ax, dyn, f"Fig. 7: when does each follower broadcast under the dynamic rule "
                     f"(3.16)?\n{int(dyn.counts.sum())} broadcasts after t = 0 (counts at "
                     "right)", switching)
    fig.tight_layout()
    figs["fig7_triggers_dynamic"] = fig
    if statics:
        fig, axes = plt.subplots(len(statics), 1, figsize=(8, 3.0 * len(statics)),
                                 squeeze=False)
        for ax, (tr, label) in zip(axes[:, 0], statics, strict=True):
            _raster(ax, tr, f"Fig. 8: when does each follower broadcast under the static "
                            f"rule {label}?\n{int(tr.counts.sum())} broadcasts after t = 0",
                    switching)
        fig.tight_layout()
        figs["fig8_triggers_static"] = fig
    if curve:
        fig, ax = plt.subplots(figsize=(7, 5.6))
        present = {p.get("hold", DEFAULT_HOLD) for p in curve}
        for hold, line, fill in HOLD_LINES:
            if hold not in present:
                continue
            tag = "zero-order hold" if hold == "zoh" else f"{hold} hold"
            for mech, marker, colour in (("static", "s", RIVAL_COLOUR),
                                         ("periodic", "^", MUTED_COLOUR)):
                pts = sorted((p for p in curve if p["mechanism"] == mech
                              and p.get("hold", DEFAULT_HOLD) == hold), key=lambda p: p["x"])
                if pts:  # no message at all still shows, at 0.5 on the log axis
                    ax.plot([p["deviation"] for p in pts],
                            [max(p["transmissions"], 0.5) for p in pts], marker + line,
                            color=colour, ms=4, label=f"{mech} over its parameter, {tag}")
            for p in curve:
                if p["mechanism"] == "dynamic" and p.get("hold", DEFAULT_HOLD) == hold:
                    ax.plot(p["deviation"], max(p["transmissions"], 0.5), "*", ms=15,
                            color=DEFAULT_COLOUR,
                            markerfacecolor=DEFAULT_COLOUR if fill != "none" else "none",
                            label=f"dynamic (3.16), {tag}", zorder=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("RMS deviation from continuous communication")
        ax.set_ylabel("transmissions (all followers, after t = 0; none at 0.5)")
        ax.set_title("Fig. 9: which rule sends the fewest messages for the deviation it "
                     "costs?\neach point one run of the paper's example; down-left is better",
                     fontsize=10)
        ax.grid(alpha=0.3, which="both")
        plain_ticks(ax, "x")
        plain_ticks(ax, "y")
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                  frameon=False)
        fig.tight_layout()
        figs["fig9_tradeoff"] = fig
    return figs


def save_figures(figs: dict, out: Path) -> list[Path]:
    """Write each figure as PNG, and ``figures.pdf`` with one page per PNG.

    The PDF pages are the PNG images (drawing every figure a second time as vectors doubled
    the job's figure time).
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, fig in figs.items():
        p = out / f"{stem}.png"
        fig.savefig(p, dpi=110)
        paths.append(p)
        plt.close(fig)
    with PdfPages(out / "figures.pdf") as pdf:
        for p in paths:
            img = plt.imread(p)
            h, w = img.shape[:2]
            page = plt.figure(figsize=(w / 110, h / 110), dpi=110)
            page.figimage(img, 0, 0)
            pdf.savefig(page, dpi=110)
            plt.close(page)
    return paths
