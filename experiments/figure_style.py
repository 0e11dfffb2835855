"""The look of the sweep, network and paper figures: one palette and one way to title them.

Every figure answers one question and says it in its title (:func:`title`); below the question,
in smaller type, what each mark is and the seeds behind each point (:func:`seeds_text`).

Colour carries a role, not a variant: the scenario's own rule (the *default*) and its *best
rival* in two strong colours (blue and vermilion from Okabe and Ito's colour-blind-safe set),
every other variant muted in grey. A mechanism keeps its marker shape whatever its role
(:data:`FAMILY_MARKERS`), and a hold its line style (:data:`HOLD_STYLE`), so a muted mark can
still be told apart.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

#: the mechanism families in the order figures and tables list them
FAMILIES = ("dynamic", "static", "relative", "periodic", "continuous")
#: the scenario's own rule
DEFAULT_COLOUR = "#0072B2"
#: the variant that comes closest to beating it
RIVAL_COLOUR = "#D55E00"
#: every other variant
MUTED_COLOUR = "0.62"
MUTED_ALPHA = 0.8
#: a marker per mechanism family (a family not listed: "o")
FAMILY_MARKERS = {"dynamic": "o", "static": "s", "relative": "D", "periodic": "^",
                  "continuous": "X"}
#: line style per hold (a hold not listed is dotted)
HOLD_STYLE = {"closed": "-", "model": "-.", "zoh": "--"}
#: a point at which some seed failed to deliver the payload
FAILURE_COLOUR = "#CC0000"


def role_style(role: str, family: str | None = None, hold: str | None = None) -> dict:
    """Matplotlib keywords of a line with markers for ``role`` ("default", "rival" or
    "other"): colour, width, marker size and z-order; marker by family, line style by hold."""
    marker = FAMILY_MARKERS.get(family or "", "o")
    ls = HOLD_STYLE.get(hold, ":") if hold is not None else "-"
    if role == "default":
        return {"color": DEFAULT_COLOUR, "lw": 2.4, "ms": 7, "marker": marker, "ls": ls,
                "zorder": 5}
    if role == "rival":
        return {"color": RIVAL_COLOUR, "lw": 2.0, "ms": 6.5, "marker": marker, "ls": ls,
                "zorder": 4}
    return {"color": MUTED_COLOUR, "lw": 0.9, "ms": 4, "marker": marker, "ls": ls,
            "alpha": MUTED_ALPHA, "zorder": 2}


def _ranges(values: list[int]) -> str:
    """``[0, 1, 2, 3, 7]`` as ``"0-3, 7"``."""
    parts, start = [], None
    for k, v in enumerate(values):
        if start is None:
            start = v
        if k + 1 == len(values) or values[k + 1] != v + 1:
            parts.append(f"{start}" if start == v else f"{start}-{v}")
            start = None
    return ", ".join(parts)


def seeds_text(rows: list[dict], per: str = "point") -> str:
    """Which seeds stand behind each point: ``"mean over seeds 0-3 per point"``, with the
    count when a point has fewer (a failed run is left out)."""
    seeds = sorted({int(r["seed"]) for r in rows if r.get("seed") is not None})
    if not seeds:
        return "one run per point"
    word = "seed" if len(seeds) == 1 else "seeds"
    return f"mean over {word} {_ranges(seeds)} ({len(seeds)}) per {per}"


def title(fig, question: str, detail: str = "") -> float:
    """Write the figure's title: the question (what it draws is the answer), and under it,
    smaller, what the marks are (``detail``), each wrapped to the figure's width.

    Returns the top of the room left for the axes, as a share of the figure's height (the
    ``rect`` top for ``tight_layout``)."""
    width, height = (float(v) for v in fig.get_size_inches())
    height = max(height, 1.0)
    q = textwrap.wrap(question, max(30, int(width * 8.5)))
    d = textwrap.wrap(detail, max(40, int(width * 13.5))) if detail else []
    y = 1.0 - 0.06 / height
    fig.text(0.5, y, "\n".join(q), ha="center", va="top", fontsize=11.5, fontweight="bold")
    y -= 0.215 * len(q) / height
    if d:
        fig.text(0.5, y - 0.03 / height, "\n".join(d), ha="center", va="top", fontsize=8.5,
                 color="0.25")
        y -= (0.03 + 0.16 * len(d)) / height
    return y - 0.05 / height


def legend_and_save(fig, handles: list, labels: list, ncol: int, top: float, path,
                    base: float) -> Path:
    """The figure's legend under the axes in ``ncol`` columns, the axes laid out between it
    and the title's ``top`` (:func:`title`), ``base`` [in] of margin under the legend's rows
    (0.22 in each), saved to ``path`` at 110 dpi and closed. Returns the path."""
    import matplotlib.pyplot as plt

    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8.5, frameon=False)
    rows = (len(labels) + ncol - 1) // ncol
    fig.tight_layout(rect=(0, (base + 0.22 * rows) / fig.get_size_inches()[1], 1, top))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plain_ticks(ax, axis: str = "y") -> None:
    """Tick labels as plain numbers (0.5, 2, 1e-05 via ``%g``) on a linear or log ``axis``;
    on a log axis, ticks at 1, 2 and 5 times the powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    target = ax.yaxis if axis == "y" else ax.xaxis
    scale = ax.get_yscale() if axis == "y" else ax.get_xscale()
    fmt = FuncFormatter(lambda v, _pos: f"{v:g}")
    if scale == "log":
        lo, hi = sorted(ax.get_ylim() if axis == "y" else ax.get_xlim())
        decades = np.log10(hi / lo) if lo > 0 else np.inf
        subs = (1.0, 2.0, 5.0) if decades <= 1.6 else (1.0, 3.0) if decades <= 2.6 else (1.0,)
        target.set_major_locator(LogLocator(subs=subs))
        target.set_major_formatter(fmt)
        target.set_minor_formatter(NullFormatter())
    elif scale == "linear":
        target.set_major_locator(MaxNLocator(6))
        target.set_major_formatter(fmt)
    elif scale == "symlog":
        target.set_major_formatter(fmt)
