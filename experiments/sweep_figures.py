"""Figures of a sweep (PNG), from the rows of ``results.csv`` (see :mod:`experiments.sweep`).

Each figure asks one question in its title and answers it with two strong marks and the rest
muted (:mod:`experiments.figure_style`): the *default*, the scenario's own rule
(:func:`default_variant`), in blue, and its *best rival* (:func:`rival_variant`), in vermilion;
every other variant in grey, with its mechanism's marker. Under the question: what the marks
are and the seeds behind each point. Per study:

* ``STUDY_pareto.png``, *which rule sends the fewest messages for the error it leaves?*:
  transmissions against the error, one panel per amplitude, each point a variant (the mean
  over seeds and the other grid values), the Pareto front (variants no other beats on both)
  dashed.
* ``STUDY_transmissions.png``, *how do the messages grow with the disturbance?*:
  transmissions per agent per second against the disturbance amplitude, the mean over seeds
  per point, a band from the minimum to the maximum over seeds for the default and the rival;
  one panel per (frequency, friction) of the grid (only for a study that swept more than
  one amplitude, as the next).
* ``STUDY_error.png``, *how does the error grow with the disturbance?*: the same layout for
  the RMS consensus error (and, for the linear plant, the deviation from continuous
  communication; for the robots, the RMS disturbance-estimation error).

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

from .figure_style import (  # noqa: E402
    DEFAULT_COLOUR,
    FAMILIES,
    FAMILY_MARKERS,
    MUTED_COLOUR,
    RIVAL_COLOUR,
    plain_ticks,
    role_style,
    seeds_text,
    title,
)

TX = "transmissions_per_agent_per_second"
#: the relative slack on the default's error within which a rival counts as matching it
RIVAL_TOLERANCE = 0.05
#: the rule a scenario runs when its ``[trigger]`` names none (the readers' default:
#: ``scenarios.robots.TRIGGER``; the linear plant's rule is the dynamic one too)
DEFAULT_MECHANISM = "dynamic"
LABELS = {
    TX: "transmissions per agent per second",
    "rms_consensus_error": "RMS consensus error",
    "deviation_from_continuous": "RMS deviation from continuous",
    "rms_disturbance_estimation_error": "RMS disturbance-estimate error",
}


def error_metric(plant: str, rows: list[dict]) -> str:
    """The error of the trade-off: the linear plant's deviation from continuous communication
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
    fam = list(FAMILIES)

    def key(r):
        m = r["mechanism"]
        params = [r.get(k) for k in ("threshold", "period", "sigma", "offset")]
        return (fam.index(m) if m in fam else len(fam), [p or 0 for p in params],
                r["variant"])

    seen = {}
    for r in sorted(rows, key=key):
        seen.setdefault(r["variant"], r["mechanism"])
    return list(seen)


def scenario_rule(name: str) -> tuple[str, dict, str] | None:
    """The rule a scenario runs: (mechanism, its ``[trigger.NAME]`` table, hold), from the
    scenario file (a built-in name or a path); None when it cannot be read."""
    import scenarios
    from controllers.errors import ConfigError
    try:
        raw = scenarios.load(name)
    except (ConfigError, OSError):
        return None
    trig = raw.get("trigger", {})
    mech = trig.get("mechanism", DEFAULT_MECHANISM)
    table = trig.get(mech, {})
    hold = scenarios.network_section().get(raw.get("network", {}), "hold")
    return mech, (table if isinstance(table, dict) else {}), hold


def _same(a, b) -> bool:
    """Whether a parameter set by a sweep equals the scenario's (a per-agent list whose
    entries are all that value counts as equal)."""
    try:
        return bool(np.all(np.isclose(np.asarray(a, float), np.asarray(b, float),
                                      rtol=1e-12, atol=0.0)))
    except (TypeError, ValueError):
        return a == b


def default_variant(rows: list[dict]) -> tuple[str | None, bool]:
    """The variant of these rows (one study) that is the scenario's own rule, and whether it
    is: the scenario's mechanism, with every parameter the sweep set equal to the scenario's
    value (its ``[trigger.NAME]`` table, else the rule's own default). Without one (the
    scenario cannot be read, or the sweep ran none of its rule's variants) the first variant
    of :func:`variant_order` stands in, and the flag is False; (None, False) without rows."""
    from dataclasses import MISSING, fields

    from controllers.triggers import RULES, parameter_names

    order = variant_order(rows)
    if not order:
        return None, False
    rule = scenario_rule(rows[0]["scenario"]) if rows[0].get("scenario") else None
    if rule is not None and rule[0] in RULES:
        mech, table, _hold = rule
        own = {f.name: f.default for f in fields(RULES[mech])
               if f.default is not MISSING}
        own.update(table)
        for v in order:
            r = next(r for r in rows if r["variant"] == v)
            if r["mechanism"] != mech:
                continue
            set_here = {k: r.get(k) for k in parameter_names(mech) if r.get(k) is not None}
            if all(k in own and _same(val, own[k]) for k, val in set_here.items()):
                return v, True
    return order[0], False


def rival_variant(ops: dict, default: str | None,
                  tolerance: float = RIVAL_TOLERANCE) -> str | None:
    """The default's best rival over the amplitudes of ``ops`` (see
    :func:`operating_points`): at each amplitude, the other variant with the fewest messages
    among those whose error is at most the default's (1 + ``tolerance``), or, where none
    matches it, the one closest to it in error; the rival is the variant picked at the most
    amplitudes (ties: the smaller mean ratio of its messages to the default's). Continuous
    communication is no rival (it counts no messages). None without another variant."""
    picks: dict = defaultdict(int)
    ratio: dict = defaultdict(list)
    for pts in ops.values():
        if default not in pts:
            continue
        tx0, e0 = pts[default][0], pts[default][1]
        others = {v: p for v, p in pts.items() if v != default and p[2] != "continuous"}
        if not others:
            continue
        ok = {v: p for v, p in others.items() if p[1] <= e0 * (1 + tolerance) + 1e-15}
        if ok:
            pick = min(ok, key=lambda v: (ok[v][0], ok[v][1], v))
        else:
            pick = min(others, key=lambda v: (others[v][1], others[v][0], v))
        picks[pick] += 1
        ratio[pick].append(others[pick][0] / tx0 if tx0 > 0 else np.inf)
    if not picks:
        return None
    return min(picks, key=lambda v: (-picks[v], float(np.mean(ratio[v])), v))


def roles(rows: list[dict], plant: str) -> dict:
    """``{"default", "is_default", "rival", "of": {variant: role}}`` for the rows of one
    study: role ``"default"``, ``"rival"`` or ``"other"`` (the rival at matched error, see
    :func:`rival_variant`, on the study's error metric)."""
    default, is_default = default_variant(usable(rows))
    rival = rival_variant(operating_points(rows, error_metric(plant, rows)), default)
    of = {v: ("default" if v == default else "rival" if v == rival else "other")
          for v in variant_order(rows)}
    return {"default": default, "is_default": is_default, "rival": rival, "of": of}


#: the grid axes besides amplitude and seed, and how a figure names them
POOLED_AXES = (("frequency", "frequency", "rad/s", 1.0), ("friction", "patch friction", "", 1.0),
               ("loss", "loss", "%", 100.0), ("delay", "delay", "ms", 1000.0),
               ("fail_robot", "failed radio of robot", "", 1.0))


def over_text(rows: list[dict], panels: tuple[str, ...] = ()) -> str:
    """What each point is a mean over: the seeds, and every other grid axis that varies in
    ``rows`` and is not drawn as its own panel (``panels``), e.g. ``"mean over seeds 0-1 (2)
    and loss 0, 20, 60 % per point"``."""
    text = seeds_text(rows)
    pooled = []
    for key, name, unit, scale in POOLED_AXES:
        if key in panels:
            continue
        vals = sorted({r.get(key) for r in rows}, key=lambda v: (v is None, v or 0))
        if len(vals) > 1:
            shown = ", ".join("none" if v is None else f"{v * scale:g}" for v in vals)
            pooled.append(f"{name} {shown}{' ' + unit if unit else ''}")
    if pooled:
        text = text.replace(" per point", " and " + "; ".join(pooled) + " per point")
    return text


def _mechanism_of(rows: list[dict]) -> dict:
    return {r["variant"]: r["mechanism"] for r in rows}


def roles_text(ro: dict, what: str = "variant") -> str:
    """The detail line's words for the two strong marks."""
    name = "the scenario's rule" if ro["is_default"] else "the reference (first variant)"
    text = f"blue: {name}, {ro['default']}"
    if ro["rival"] is not None:
        text += (f"; vermilion: its best rival, {ro['rival']} (fewest messages at the "
                 f"default's error + {RIVAL_TOLERANCE:.0%}, at most amplitudes)")
    return text + f"; grey: every other {what}"


def legend_handles(ro: dict, mech: dict) -> tuple[list, list]:
    """Legend entries: the default, the rival, and one muted entry per other family."""
    from matplotlib.lines import Line2D

    handles, labels = [], []
    for role, colour in (("default", DEFAULT_COLOUR), ("rival", RIVAL_COLOUR)):
        v = ro[role]
        if v is None:
            continue
        st = role_style(role, mech.get(v))
        handles.append(Line2D([], [], color=colour, lw=st["lw"], marker=st["marker"],
                              ms=st["ms"]))
        tag = ("default: the scenario's rule" if ro["is_default"] else "reference") \
            if role == "default" else "best rival"
        labels.append(f"{v} ({tag})")
    counts: dict = defaultdict(int)
    for v, role in ro["of"].items():
        if role == "other":
            counts[mech.get(v, "?")] += 1
    for fam in sorted(counts, key=lambda f: (FAMILIES.index(f) if f in FAMILIES else 9, f)):
        handles.append(Line2D([], [], color=MUTED_COLOUR, lw=0.9,
                              marker=FAMILY_MARKERS.get(fam, "o"), ms=4))
        labels.append(f"other {fam} variants ({counts[fam]})" if counts[fam] > 1
                      else f"other {fam} variant")
    return handles, labels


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


def _by_amplitude(ax, rows, metric, ro, plant) -> bool:
    """One line per variant of ``metric`` against the amplitude, the mean over seeds per
    point; the default and the rival strong, with a min-max band, the rest muted."""
    drawn = False
    values = []
    mech = _mechanism_of(rows)
    order = sorted(variant_order(rows), key=lambda v: {"other": 0, "rival": 1,
                                                       "default": 2}[ro["of"].get(v, "other")])
    for v in order:
        vr = [r for r in rows if r["variant"] == v]
        amps = sorted({r["amplitude"] for r in vr if r.get("amplitude") is not None})
        pts = [(a, stats(r.get(metric) for r in vr if r["amplitude"] == a)) for a in amps]
        pts = [(a, s) for a, s in pts if s is not None]
        if not pts:
            continue
        role = ro["of"].get(v, "other")
        a = np.array([p[0] for p in pts])
        mean = np.array([p[1]["mean"] for p in pts])
        ax.plot(a, mean, **role_style(role, mech.get(v)))
        values.extend(mean)
        if role != "other":
            lo = np.array([p[1]["min"] for p in pts])
            hi = np.array([p[1]["max"] for p in pts])
            ax.fill_between(a, lo, hi, color=role_style(role)["color"], alpha=0.15, lw=0,
                            zorder=1)
            values.extend([*lo, *hi])
        drawn = True
    ax.set_xlabel(_amplitude_label(plant))
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.grid(alpha=0.3)
    _scale(ax, values, "y")
    plain_ticks(ax, "y")
    return drawn


def _panels(n_rows: int, n_cols: int, w=5.2, h=3.8, extra_h=1.6):
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(max(w * n_cols, 8.0),
                                                      h * n_rows + extra_h), squeeze=False)
    return fig, axes


def _save(fig, path: Path, axes, ro: dict, rows: list[dict], top: float) -> Path:
    """The legend (default, rival, muted families) under the panels, and the file."""
    handles, labels = legend_handles(ro, _mechanism_of(rows))
    ncol = min(len(labels), 3)
    n_legend_rows = (len(labels) + ncol - 1) // max(ncol, 1)
    height = fig.get_size_inches()[1]
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8.5,
                   frameon=False)
    fig.tight_layout(rect=(0, (0.15 + 0.22 * n_legend_rows) / height, 1, top))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _study_title(fig, study: str, question: str, detail: str) -> float:
    return title(fig, f"{study}: {question}", detail)


def transmissions_figure(rows: list[dict], study: str, plant: str, path: Path,
                         ro: dict | None = None) -> Path | None:
    """Transmissions against amplitude per variant: the mean over seeds, the default and the
    rival strong with a min-max band; ``ro``: the study's :func:`roles` (computed if None)."""
    rows = [r for r in usable(rows) if r.get(TX) is not None]
    if not rows:
        return None
    ro = ro or roles(rows, plant)
    conds = _conditions(rows)
    fig, axes = _panels(1, len(conds))
    for ax, (freq, fric) in zip(axes[0], conds, strict=True):
        sub = [r for r in rows if (r.get("frequency"), r.get("friction")) == (freq, fric)]
        _by_amplitude(ax, sub, TX, ro, plant)
        ax.set_title(_condition_title(freq, fric), fontsize=10)
    top = _study_title(fig, study, "how do the messages grow with the disturbance?",
                       f"{LABELS[TX]} against the {_amplitude_label(plant)}; "
                       f"{over_text(rows, ('frequency', 'friction'))}, band min-max; "
                       f"{roles_text(ro)}")
    return _save(fig, path, axes, ro, rows, top)


def error_figure(rows: list[dict], study: str, plant: str, path: Path,
                 ro: dict | None = None) -> Path | None:
    """The study's error (:func:`error_metric`) and a second one against amplitude per
    variant (as :func:`transmissions_figure`)."""
    rows = usable(rows)
    second = ("deviation_from_continuous" if plant == "linear"
              else "rms_disturbance_estimation_error")
    metrics = ["rms_consensus_error"]
    if any(r.get(second) is not None for r in rows):
        metrics.append(second)
    if error_metric(plant, rows) == second:  # the study's error first (the linear plant's)
        metrics.reverse()
    rows = [r for r in rows if r.get("rms_consensus_error") is not None]
    if not rows:
        return None
    ro = ro or roles(rows, plant)
    conds = _conditions(rows)
    fig, axes = _panels(len(metrics), len(conds))
    for i, metric in enumerate(metrics):
        for ax, (freq, fric) in zip(axes[i], conds, strict=True):
            sub = [r for r in rows if (r.get("frequency"), r.get("friction")) == (freq, fric)]
            if metric == "deviation_from_continuous":  # continuous is 0 by definition
                sub = [r for r in sub if r["mechanism"] != "continuous"]
            _by_amplitude(ax, sub, metric, ro, plant)
            ax.set_title(_condition_title(freq, fric), fontsize=10)
    names = " and ".join(LABELS.get(m, m) for m in metrics)
    top = _study_title(fig, study, "how does the error grow with the disturbance?",
                       f"{names} against the {_amplitude_label(plant)}; "
                       f"{over_text(rows, ('frequency', 'friction'))}, band min-max; "
                       f"{roles_text(ro)}")
    return _save(fig, path, axes, ro, rows, top)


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


def _amplitude_title(amp, plant: str) -> str:
    if amp is None:
        return "the scenario's amplitude"
    return f"push amplitude {amp:g} N" if plant == "robots" else f"d_i(0) scaled by {amp:g}"


def pareto_figure(rows: list[dict], study: str, plant: str, path: Path,
                  ro: dict | None = None) -> Path | None:
    """Transmissions against error per amplitude, each point a variant, the default and the
    rival strong and named, the Pareto front of all variants dashed."""
    metric = error_metric(plant, rows)
    ops = operating_points(rows, metric)
    if not ops:
        return None
    ro = ro or roles(rows, plant)
    amps = sorted(ops, key=lambda a: -1 if a is None else a)
    n_cols = min(3, len(amps))
    n_rows = (len(amps) + n_cols - 1) // n_cols
    fig, axes = _panels(n_rows, n_cols, w=5.0, h=4.0)
    rank = {"other": 0, "rival": 1, "default": 2}
    for ax, amp in zip(axes.flat, amps, strict=False):
        pts = ops[amp]
        xs, ys = [], []
        for v in sorted(pts, key=lambda v: rank[ro["of"].get(v, "other")]):
            tx, err, m, _n = pts[v]
            role = ro["of"].get(v, "other")
            st = role_style(role, m)
            ax.plot(err, tx, ls="none", marker=st["marker"], ms=st["ms"] + 2,
                    color=st["color"], mec="k" if role != "other" else "none", mew=0.6,
                    alpha=st.get("alpha", 1.0), zorder=st["zorder"])
            if role != "other":
                ax.annotate(v, (err, tx), xytext=(7, 6 if role == "default" else -12),
                            textcoords="offset points", fontsize=8, color=st["color"],
                            zorder=3, bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                            "ec": "none", "alpha": 0.8})
            xs.append(err)
            ys.append(tx)
        names = [v for v in pts if pts[v][2] != "continuous"]
        front = pareto_front([(pts[v][0], pts[v][1]) for v in names])
        if len(front) > 1:
            ax.plot([pts[names[i]][1] for i in front], [pts[names[i]][0] for i in front],
                    ls="--", color="0.35", lw=0.9, zorder=1)
        ax.set_xlabel(LABELS.get(metric, metric))
        ax.set_ylabel(LABELS[TX])
        ax.set_title(_amplitude_title(amp, plant), fontsize=10)
        ax.grid(alpha=0.3)
        _scale(ax, xs, "x")
        _scale(ax, ys, "y")
        ax.margins(x=0.22, y=0.1)  # room for the names at the right
        plain_ticks(ax, "x")
        plain_ticks(ax, "y")
    for ax in list(axes.flat)[len(amps):]:
        ax.set_visible(False)
    over = over_text(usable(rows))
    top = _study_title(fig, study, "which rule sends the fewest messages for the error it "
                       "leaves?", f"each point a variant, {over}; one panel per amplitude; "
                       f"down-left is better; dashed: the Pareto front (no variant has both "
                       f"fewer messages and less error); {roles_text(ro)}")
    return _save(fig, path, axes, ro, rows, top)


def save_sweep_figures(rows: list[dict], out: Path) -> dict[str, list[Path]]:
    """All figures of every study in ``rows``; returns ``{study: [paths]}``, the Pareto
    figure (the study's answer) first; the two figures against the amplitude only for a
    study that swept more than one."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    for study in sorted({r["study"] for r in rows}):
        sr = [r for r in rows if r["study"] == study]
        plant = sr[0]["plant"]
        ro = roles(sr, plant)  # the same default and rival in the study's three figures
        paths = [pareto_figure(sr, study, plant, out / f"{study}_pareto.png", ro)]
        if len({r.get("amplitude") for r in usable(sr)}) > 1:  # else no growth to show
            paths += [
                transmissions_figure(sr, study, plant, out / f"{study}_transmissions.png", ro),
                error_figure(sr, study, plant, out / f"{study}_error.png", ro),
            ]
        done[study] = [p for p in paths if p is not None]
    return done
