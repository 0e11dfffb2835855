"""The imperfect network, measured: a figure and tables from a sweep's robot rows.

From the rows of ``results.csv`` (robot plant, see :mod:`experiments.sweep`) with the network
columns ``hold``, ``loss``, ``delay`` [s], ``fail_robot``, ``fail_time``:

* :func:`network_figure`, *which rule and hold stay accurate when packets are lost or
  late?*: the RMS consensus error [m] (top) and the messages it costs (transmissions per robot
  per second, bottom) against loss (at delay 0, left) and against delay (at loss 0, right).
  One line per (mechanism variant, hold), the mean over seeds per point. The default, the
  scenario's rule with its hold, in blue and its best rival (:func:`network_rival`) in
  vermilion, each with bars from the minimum to the maximum over seeds; the other lines
  muted, in the line style of their hold (:data:`HOLD_STYLE`). A red cross marks a point at
  which some seed did not deliver the payload. Rows with a radio failure are left out.
* :func:`first_failures`: per line, the first loss and the first delay at which some seed
  fails to deliver (None: none did up to the largest value swept).
* :func:`network_report`: both, and the radio-failure runs against the perfect network, as
  Markdown lines for ``detc report`` (empty when no row has an imperfect network).

Rows with status ``failed`` are left out; ``stopped`` runs count as not delivered.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .figure_style import (  # noqa: E402
    FAILURE_COLOUR,
    HOLD_STYLE,
    MUTED_COLOUR,
    legend_and_save,
    plain_ticks,
    role_style,
    seeds_text,
    title,
)
from .sweep_figures import (  # noqa: E402
    TX,
    default_variant,
    scenario_rule,
    stats,
    usable,
    variant_order,
)

METRICS = (("rms_consensus_error", "RMS consensus error [m]"),
           (TX, "transmissions per robot per second"))
AXES = (("loss", "packet loss [%]", 100.0), ("delay", "delay [ms]", 1000.0))
__all__ = ["HOLD_STYLE", "first_failures", "has_network_axes", "network_figure",
           "network_rival", "network_report"]


def _robot_rows(rows: list[dict]) -> list[dict]:
    return [r for r in usable(rows) if r.get("plant") == "robots" and r.get("hold")]


def _failed_radio(r: dict) -> bool:
    return r.get("fail_robot") is not None


def _delivered(r: dict) -> bool:
    return r.get("status") == "ok" and r.get("payload_delivered") is True


def line_key(r: dict) -> tuple[str, str]:
    """(variant, hold): one line of the figure and one row of the tables."""
    return r["variant"], r["hold"]


def _lines(rows: list[dict]) -> list[tuple[str, str]]:
    holds = sorted({r["hold"] for r in rows},
                   key=lambda h: (list(HOLD_STYLE).index(h) if h in HOLD_STYLE else 9, h))
    return [(v, h) for v in variant_order(rows) for h in holds
            if any(line_key(r) == (v, h) for r in rows)]


def _sweep_of(rows: list[dict], axis: str) -> list[dict]:
    """The rows of one axis: loss at delay 0, or delay at loss 0 (no radio failure)."""
    other = "delay" if axis == "loss" else "loss"
    return [r for r in rows if not _failed_radio(r) and (r.get(other) or 0.0) == 0.0
            and r.get(axis) is not None]


def has_network_axes(rows: list[dict]) -> bool:
    """Whether some robot row ran on an imperfect network (loss, delay or a failed radio)."""
    return any((r.get("loss") or 0) > 0 or (r.get("delay") or 0) > 0 or _failed_radio(r)
               for r in _robot_rows(rows))


def default_line(rows: list[dict]) -> tuple[str, str] | None:
    """(variant, hold) of the scenario's own rule with its own hold, when the rows have it;
    else the first line (:func:`_lines`)."""
    lines = _lines(rows)
    if not lines:
        return None
    variant, _is_default = default_variant(rows)
    rule = scenario_rule(rows[0]["scenario"]) if rows[0].get("scenario") else None
    hold = rule[2] if rule is not None else None
    if (variant, hold) in lines:
        return variant, hold
    same = [line for line in lines if line[0] == variant]
    return same[0] if same else lines[0]


def network_rival(rows: list[dict], default: tuple[str, str] | None) -> tuple[str, str] | None:
    """The default line's best rival under the imperfect network: of the other lines, the one
    with the fewest runs that did not deliver at loss > 0 or delay > 0 (no radio failure),
    then the smallest mean of log RMS error over those points."""
    scores = {}
    for key in _lines(rows):
        if key == default:
            continue
        sub = [r for axis, _, _ in AXES for r in _sweep_of(rows, axis)
               if line_key(r) == key and (r.get(axis) or 0) > 0]
        if not sub:
            continue
        errors = [r["rms_consensus_error"] for r in sub
                  if isinstance(r.get("rms_consensus_error"), float | int)
                  and r["rms_consensus_error"] > 0]
        scores[key] = (sum(not _delivered(r) for r in sub),
                       float(np.mean(np.log(errors))) if errors else np.inf)
    return min(scores, key=lambda k: (scores[k], k)) if scores else None


def _line_points(lr: list[dict], axis: str, metric: str, scale: float):
    """(x, mean, min, max) per swept value of one line, and the x of the points at which
    some seed did not deliver."""
    pts, fails = [], []
    for x in sorted({r[axis] for r in lr}):
        at = [r for r in lr if r[axis] == x]
        s = stats(r.get(metric) for r in at)
        if s is None:
            continue
        pts.append((x * scale, s["mean"], s["min"], s["max"]))
        if not all(_delivered(r) for r in at):
            fails.append((x * scale, s["mean"]))
    return np.array(pts).reshape(-1, 4), np.array(fails).reshape(-1, 2)


def _label(key: tuple[str, str]) -> str:
    return f"{key[0]}, {key[1]} hold"


def network_figure(rows: list[dict], path: Path) -> Path | None:
    """The figure of the module docstring at ``path`` (PNG), or None without robot rows."""
    from matplotlib.lines import Line2D

    rows = _robot_rows(rows)
    if not rows:
        return None
    default = default_line(rows)
    rival = network_rival(rows, default)
    fig, axes = plt.subplots(len(METRICS), len(AXES), figsize=(11, 8.6), squeeze=False,
                             gridspec_kw={"height_ratios": [1.6, 1.0]})
    for c, (axis, xlabel, scale) in enumerate(AXES):
        sub = _sweep_of(rows, axis)
        xs_all = sorted({r[axis] * scale for r in sub})
        span = (xs_all[-1] - xs_all[0]) if len(xs_all) > 1 else 1.0
        lines = sorted(_lines(sub), key=lambda k: (k == default, k == rival))  # strong on top
        for key in lines:
            role = "default" if key == default else "rival" if key == rival else "other"
            lr = [r for r in sub if line_key(r) == key]
            mech = lr[0]["mechanism"] if lr else None
            st = role_style(role, mech, key[1])
            for k, (metric, ylabel) in enumerate(METRICS):
                ax = axes[k, c]
                p, f = _line_points(lr, axis, metric, scale)
                if not len(p):
                    continue
                shift = {"default": -0.012, "rival": 0.012}.get(role, 0.0) * span
                ax.plot(p[:, 0] + shift, p[:, 1], **st)
                if role != "other":
                    ax.errorbar(p[:, 0] + shift, p[:, 1],
                                yerr=[p[:, 1] - p[:, 2], p[:, 3] - p[:, 1]], fmt="none",
                                color=st["color"], ecolor=st["color"], elinewidth=1.2,
                                capsize=3,
                                zorder=st["zorder"])
                    if k == 0:
                        ax.annotate(_label(key), (p[-1, 0] + shift, p[-1, 1]),
                                    xytext=(-4, 8 if role == "default" else -14),
                                    textcoords="offset points", ha="right", fontsize=8,
                                    color=st["color"], zorder=7,
                                    bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                          "ec": "none", "alpha": 0.8})
                if len(f) and k == 0:
                    ax.plot(f[:, 0] + shift, f[:, 1], "x", color=FAILURE_COLOUR,
                            ms=9 if role != "other" else 6, mew=2, zorder=8)
                ax.set_xlabel(xlabel)
                ax.set_ylabel(ylabel)
                ax.grid(alpha=0.3, which="both")
    for ax in axes[0]:
        ax.set_yscale("log")
    for ax in axes.flat:
        plain_ticks(ax, "y")
    axes[0, 0].set_title("packet loss (no delay)", fontsize=10)
    axes[0, 1].set_title("delay (no loss)", fontsize=10)
    handles, labels = [], []
    for role, key, tag in (("default", default, "default: the scenario's rule and hold"),
                           ("rival", rival, "best rival")):
        if key is None:
            continue
        st = role_style(role, key[0].split("(")[0], key[1])
        handles.append(Line2D([], [], **{k: v for k, v in st.items() if k != "zorder"}))
        labels.append(f"{_label(key)} ({tag})")
    n_other = len(_lines(rows)) - len(handles)
    for hold, ls in HOLD_STYLE.items():
        if any(k[1] == hold and k not in (default, rival) for k in _lines(rows)):
            handles.append(Line2D([], [], color=MUTED_COLOUR, lw=0.9, ls=ls))
            labels.append(f"another line, {hold} hold")
    handles.append(Line2D([], [], ls="", marker="x", color=FAILURE_COLOUR, ms=8, mew=2))
    labels.append("some seed did not deliver the payload")
    top = title(fig, "Which rule and hold stay accurate when packets are lost or late?",
                f"the transport's RMS consensus error (top) and the messages it costs "
                f"(bottom); {seeds_text(rows)}, bars min-max over seeds; blue: the "
                f"scenario's rule and hold; vermilion: its best rival (of the other lines, "
                f"the fewest runs not delivered, then the smallest error under loss or "
                f"delay); grey: the other {n_other} lines (mechanism x hold)")
    return legend_and_save(fig, handles, labels, 3, top, path, base=0.15)


def first_failures(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """Per (variant, hold): ``loss`` / ``delay``, the first value at which some seed does not
    deliver (None if none did), and ``loss_max`` / ``delay_max``, the largest value swept."""
    rows = _robot_rows(rows)
    out: dict = defaultdict(dict)
    for axis, _, _ in AXES:
        sub = _sweep_of(rows, axis)
        for key in _lines(sub):
            lr = [r for r in sub if line_key(r) == key]
            xs = sorted({r[axis] for r in lr})
            bad = [x for x in xs if not all(_delivered(r) for r in lr if r[axis] == x)]
            out[key][axis] = bad[0] if bad else None
            out[key][f"{axis}_max"] = xs[-1] if xs else None
    return dict(out)


def _f(v, digits=3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def _first(v, vmax, scale: float, unit: str) -> str:
    if v is not None:
        return f"{v * scale:g} {unit}"
    return f"none up to {vmax * scale:g} {unit}" if vmax is not None else "-"


def _mean(rows: list[dict], key: str):
    s = stats(r.get(key) for r in rows)
    return None if s is None else s["mean"]


def network_report(rows: list[dict], figure: Path | None) -> list[str]:
    """Markdown lines: the figure, the first failures, the perfect network against 20 % loss
    with 50 ms delay and against the radio failure (empty without an imperfect network)."""
    if not has_network_axes(rows):
        return []
    rows = _robot_rows(rows)
    lines = ["## Imperfect network", ""]
    if figure is not None:
        lines += [f"![network]({figure.name})", ""]
    ff = first_failures(rows)
    lines += ["First loss (at delay 0) and first delay (at loss 0) at which some seed does "
              "not deliver:", "", "| mechanism | hold | first loss | first delay |",
              "|---|---|---|---|"]
    for (variant, hold), f in ff.items():
        lines.append(f"| {variant} | {hold} | {_first(f.get('loss'), f.get('loss_max'), 100, '%')}"
                     f" | {_first(f.get('delay'), f.get('delay_max'), 1000, 'ms')} |")
    perfect = [r for r in rows if not _failed_radio(r) and not r.get("loss")
               and not r.get("delay")]
    cases = [("20 % loss + 50 ms", lambda r: not _failed_radio(r) and r.get("loss") == 0.2
              and r.get("delay") == 0.05), ("radio failure", _failed_radio)]
    for label, pick in cases:
        sel = [r for r in rows if pick(r)]
        if not sel:
            continue
        lines += ["", f"Perfect network against {label} (means over seeds; delivered: seeds):",
                  "", "| mechanism | hold | RMS perfect [m] | RMS | ratio | msgs perfect | msgs "
                  "| delivered |", "|---|---|---|---|---|---|---|---|"]
        for key in _lines(sel):
            a = [r for r in perfect if line_key(r) == key]
            b = [r for r in sel if line_key(r) == key]
            ea, eb = _mean(a, "rms_consensus_error"), _mean(b, "rms_consensus_error")
            ratio = eb / ea if ea and eb is not None else None
            lines.append(f"| {key[0]} | {key[1]} | {_f(ea)} | {_f(eb)} | {_f(ratio, 2)} | "
                         f"{_f(_mean(a, 'transmissions_total'))} | "
                         f"{_f(_mean(b, 'transmissions_total'))} | "
                         f"{sum(_delivered(r) for r in b)}/{len(b)} |")
    return lines + [""]
