"""Figures of a sweep (PNG), from the rows of ``results.csv`` (see :mod:`experiments.sweep`).

Per study:

* ``STUDY_transmissions.png``: transmissions per agent per second against the disturbance
  amplitude, one line per trigger variant: the mean over seeds, and a band from the minimum to
  the maximum over seeds; one panel per (frequency, friction) of the grid.
* ``STUDY_error.png``: the same layout for the RMS consensus error (and, for the paper plant,
  the deviation from continuous communication; for the robots, the RMS disturbance-estimation
  error) against the amplitude.
* ``STUDY_pareto.png``: transmissions against the error they cost, one panel per amplitude,
  each point a variant (mean over seeds and the other grid values); the line of each mechanism
  joins its Pareto-optimal points (no other variant of the mechanism has fewer messages at an
  error as small).

Rows with status ``failed`` are left out; ``stopped`` rows count with the metrics they have.
Continuous communication has no transmission count: it is drawn in the error figure only.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TX = "transmissions_per_agent_per_second"
FAMILY_CMAPS = {"dynamic": "Blues", "static": "Oranges", "periodic": "Greens",
                "relative": "Purples", "continuous": "Greys"}
LABELS = {
    TX: "transmissions per agent per second",
    "rms_consensus_error": "RMS consensus error",
    "deviation_from_continuous": "RMS deviation from continuous",
    "rms_disturbance_estimation_error": "RMS disturbance-estimate error",
}


def error_metric(plant: str, rows: list[dict]) -> str:
    """The error of the trade-off: the paper plant's deviation from continuous communication
    (its consensus error is the same for every mechanism: docs/paper.md, reading 8), else the
    RMS consensus error."""
    if plant == "linear" and any(r.get("deviation_from_continuous") is not None for r in rows):
        return "deviation_from_continuous"
    return "rms_consensus_error"


def split_holds(rows: list[dict]) -> list[dict]:
    """Rows of a study that ran several holds, as one study per hold (``transport-model``), so
    that each figure and table compares mechanisms with the same information; rows of a
    study with one hold are returned as they are. A split row keeps the sweep file's study
    name in ``sweep_study``. The cross-hold comparison is `detc claims`'s (and the network
    section's) job."""
    holds = defaultdict(set)
    for r in rows:
        holds[r["study"]].add(r.get("hold"))
    return [{**r, "study": f"{r['study']}-{r['hold']}", "sweep_study": r["study"]}
            if len(holds[r["study"]]) > 1 else r for r in rows]


def usable(rows: list[dict]) -> list[dict]:
    """Rows with metrics (status ok or stopped)."""
    return [r for r in rows if r.get("status") in ("ok", "stopped")]


def variant_order(rows: list[dict]) -> list[str]:
    """Variants in a stable order: by mechanism family, then by their parameters."""
    fam = list(FAMILY_CMAPS)

    def key(r):
        m = r["mechanism"]
        params = [r.get(k) for k in ("threshold", "period", "sigma", "offset")]
        return (fam.index(m) if m in fam else len(fam), [p or 0 for p in params],
                r["variant"])

    seen = {}
    for r in sorted(rows, key=key):
        seen.setdefault(r["variant"], r["mechanism"])
    return list(seen)


def colours(rows: list[dict]) -> dict:
    """A colour per variant: a hue per mechanism, darker for later parameter values."""
    by_family = defaultdict(list)
    mech = {r["variant"]: r["mechanism"] for r in rows}
    for v in variant_order(rows):
        by_family[mech[v]].append(v)
    out = {}
    for fam, vs in by_family.items():
        cmap = plt.get_cmap(FAMILY_CMAPS.get(fam, "Greys"))
        shades = np.linspace(0.85, 0.5, len(vs)) if len(vs) > 1 else [0.75]
        for v, s in zip(vs, shades, strict=True):
            out[v] = cmap(s)
    return out


def stats(values) -> dict | None:
    """Mean, std, min, max and count of the finite values, or None when there are none."""
    a = np.array([v for v in values if isinstance(v, int | float) and not isinstance(v, bool)],
                 dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return None
    return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()),
            "max": float(a.max()), "n": int(a.size)}


def _conditions(rows: list[dict]) -> list[tuple]:
    keys = sorted({(r.get("frequency"), r.get("friction")) for r in rows},
                  key=lambda k: tuple(-1 if v is None else v for v in k))
    return keys


def _condition_title(freq, fric) -> str:
    parts = []
    if freq is not None:
        parts.append(f"push {freq:g} rad/s")
    if fric is not None:
        parts.append(f"patch friction {fric:g}")
    return ", ".join(parts)


def _scale(ax, values, axis: str) -> None:
    """Log scale when the values span more than a decade; symlog when some are 0."""
    vals = np.array([v for v in values if v is not None and np.isfinite(v)], float)
    pos = vals[vals > 0]
    if pos.size < 2 or pos.max() / pos.min() <= 10:
        return
    from matplotlib.ticker import NullFormatter

    setter = ax.set_yscale if axis == "y" else ax.set_xscale
    if np.all(vals > 0):
        setter("log")
    elif np.all(vals >= 0):
        lin = float(10 ** np.floor(np.log10(pos.min())))
        setter("symlog", linthresh=lin, linscale=0.5)
        (ax.set_ylim if axis == "y" else ax.set_xlim)(-0.3 * lin, None)  # 0 fully in view
    else:
        return
    (ax.yaxis if axis == "y" else ax.xaxis).set_minor_formatter(NullFormatter())


def _amplitude_label(plant: str) -> str:
    return "scale of d_i(0)" if plant == "linear" else "push amplitude [N]"


def _by_amplitude(ax, rows, metric, cols, plant) -> bool:
    drawn = False
    values = []
    for v in variant_order(rows):
        vr = [r for r in rows if r["variant"] == v]
        amps = sorted({r["amplitude"] for r in vr if r.get("amplitude") is not None})
        pts = [(a, stats(r.get(metric) for r in vr if r["amplitude"] == a)) for a in amps]
        pts = [(a, s) for a, s in pts if s is not None]
        if not pts:
            continue
        a = np.array([p[0] for p in pts])
        mean = np.array([p[1]["mean"] for p in pts])
        lo = np.array([p[1]["min"] for p in pts])
        hi = np.array([p[1]["max"] for p in pts])
        ax.plot(a, mean, "o-", color=cols[v], lw=1.6, ms=4, label=v)
        ax.fill_between(a, lo, hi, color=cols[v], alpha=0.15, lw=0)
        values.extend([*lo, *hi])
        drawn = True
    ax.set_xlabel(_amplitude_label(plant))
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.grid(alpha=0.3)
    _scale(ax, values, "y")
    return drawn


def _panels(n_rows: int, n_cols: int, w=5.2, h=3.8):
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(w * n_cols, h * n_rows), squeeze=False)
    return fig, axes


def _legend(fig, axes) -> None:
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        ncol = min(len(labels), 5) if axes.shape[1] > 1 else 2
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)


def _title(fig, text: str, n_cols: int) -> None:
    """A figure title, wrapped to the figure's width."""
    import textwrap

    fig.suptitle("\n".join(textwrap.wrap(text, 55 * n_cols)), fontsize=10.5)


def _save(fig, path: Path, axes) -> Path:
    _legend(fig, axes)
    n_legend = len({lab for ax in axes.flat for lab in ax.get_legend_handles_labels()[1]})
    n_cols = axes.shape[1]
    per_row = min(n_legend, 5) if n_cols > 1 else 2
    rows = (n_legend + per_row - 1) // max(per_row, 1)
    height = fig.get_size_inches()[1]
    fig.tight_layout(rect=(0, (0.3 + 0.22 * rows) / height, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def transmissions_figure(rows: list[dict], study: str, plant: str, path: Path) -> Path | None:
    """Transmissions against amplitude, mean and min-max band over seeds, per variant."""
    rows = [r for r in usable(rows) if r.get(TX) is not None]
    if not rows:
        return None
    conds = _conditions(rows)
    cols = colours(rows)
    fig, axes = _panels(1, len(conds))
    for ax, (freq, fric) in zip(axes[0], conds, strict=True):
        sub = [r for r in rows if (r.get("frequency"), r.get("friction")) == (freq, fric)]
        _by_amplitude(ax, sub, TX, cols, plant)
        ax.set_title(_condition_title(freq, fric) or study, fontsize=10)
    _title(fig, f"{study}: transmissions against disturbance amplitude (mean over seeds, "
           "band: min-max)", len(conds))
    return _save(fig, path, axes)


def error_figure(rows: list[dict], study: str, plant: str, path: Path) -> Path | None:
    """Consensus error (and a second error) against amplitude, per variant."""
    rows = usable(rows)
    second = ("deviation_from_continuous" if plant == "linear"
              else "rms_disturbance_estimation_error")
    metrics = ["rms_consensus_error"]
    if any(r.get(second) is not None for r in rows):
        metrics.append(second)
    rows = [r for r in rows if r.get("rms_consensus_error") is not None]
    if not rows:
        return None
    conds = _conditions(rows)
    cols = colours(rows)
    fig, axes = _panels(len(metrics), len(conds))
    for i, metric in enumerate(metrics):
        for ax, (freq, fric) in zip(axes[i], conds, strict=True):
            sub = [r for r in rows if (r.get("frequency"), r.get("friction")) == (freq, fric)]
            if metric == "deviation_from_continuous":  # continuous is 0 by definition
                sub = [r for r in sub if r["mechanism"] != "continuous"]
            _by_amplitude(ax, sub, metric, cols, plant)
            ax.set_title(_condition_title(freq, fric) or study, fontsize=10)
    _title(fig, f"{study}: error against disturbance amplitude (mean over seeds, band: "
           "min-max)", len(conds))
    return _save(fig, path, axes)


def operating_points(rows: list[dict], metric: str) -> dict:
    """``{amplitude: {variant: (mean transmissions, mean error, mechanism, n)}}``, each mean
    over seeds and the other grid values (rows with both numbers only)."""
    out: dict = defaultdict(dict)
    groups = defaultdict(list)
    for r in usable(rows):
        if r.get(TX) is None or r.get(metric) is None:
            continue
        groups[(r["amplitude"], r["variant"])].append(r)
    for (amp, v), rs in groups.items():
        tx, err = stats(r[TX] for r in rs), stats(r[metric] for r in rs)
        if tx and err:
            out[amp][v] = (tx["mean"], err["mean"], rs[0]["mechanism"], len(rs))
    return dict(out)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (transmissions, error) that no other point dominates (fewer or
    equal messages and smaller or equal error, one of them strictly), by increasing error."""
    idx = []
    for i, (t, e) in enumerate(points):
        dominated = any((t2 <= t and e2 <= e) and (t2 < t or e2 < e)
                        for j, (t2, e2) in enumerate(points) if j != i)
        if not dominated:
            idx.append(i)
    return sorted(idx, key=lambda i: (points[i][1], points[i][0]))


def pareto_figure(rows: list[dict], study: str, plant: str, path: Path) -> Path | None:
    """Transmissions against error per amplitude, with each mechanism's Pareto front."""
    metric = error_metric(plant, rows)
    ops = operating_points(rows, metric)
    if not ops:
        return None
    cols = colours(usable(rows))
    amps = sorted(ops, key=lambda a: -1 if a is None else a)
    n_cols = min(3, len(amps))
    n_rows = (len(amps) + n_cols - 1) // n_cols
    fig, axes = _panels(n_rows, n_cols, w=5.0, h=4.0)
    for ax, amp in zip(axes.flat, amps, strict=False):
        pts = ops[amp]
        xs, ys = [], []
        for v, (tx, err, _mech, _n) in pts.items():
            ax.plot(err, tx, "o", color=cols.get(v, "k"), ms=7, mec="k", mew=0.5, label=v)
            xs.append(err)
            ys.append(tx)
        for mech in sorted({p[2] for p in pts.values()}):
            vs = [v for v, p in pts.items() if p[2] == mech]
            pp = [(pts[v][0], pts[v][1]) for v in vs]
            front = pareto_front(pp)
            if len(front) > 1:
                ax.plot([pp[i][1] for i in front], [pp[i][0] for i in front], "-",
                        color=cols.get(vs[front[-1]], "k"), lw=1.5, alpha=0.8)
        ax.set_xlabel(LABELS.get(metric, metric) + " (mean over seeds)")
        ax.set_ylabel(LABELS[TX])
        ax.set_title(f"amplitude {amp:g} ({_amplitude_label(plant)})" if amp is not None
                     else "amplitude: scenario's", fontsize=10)
        ax.grid(alpha=0.3)
        _scale(ax, xs, "x")
        _scale(ax, ys, "y")
    for ax in list(axes.flat)[len(amps):]:
        ax.set_visible(False)
    _title(fig, f"{study}: messages against the error they cost (mean over seeds); lines "
           "join each mechanism's Pareto-optimal variants; down-left is better", n_cols)
    return _save(fig, path, axes)


def save_sweep_figures(rows: list[dict], out: Path) -> dict[str, list[Path]]:
    """All figures of every study in ``rows``; returns ``{study: [paths]}``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    for study in sorted({r["study"] for r in rows}):
        sr = [r for r in rows if r["study"] == study]
        plant = sr[0]["plant"]
        paths = [
            transmissions_figure(sr, study, plant, out / f"{study}_transmissions.png"),
            error_figure(sr, study, plant, out / f"{study}_error.png"),
            pareto_figure(sr, study, plant, out / f"{study}_pareto.png"),
        ]
        done[study] = [p for p in paths if p is not None]
    return done
