"""The switching radio, measured: messages, error and delivery against the range, with line of
sight on and off, against the perfect radio.

From the robot rows of a sweep's ``results.csv`` (:mod:`experiments.sweep`) with the radio
columns ``range`` [m] and ``line_of_sight`` and the ``radio_*`` metrics:

* a *range study* is a study whose rows ran more than one finite range (:func:`range_studies`);
* the *perfect radio* of a range study is the rows of the same scenario, horizon and hold, with
  no radio at all (``range`` empty or ``inf``, no line of sight: every configured link up, so
  the ``radio_*`` columns are empty), no loss, delay or failed radio (:func:`perfect_rows`);
  a sweep gets it from a study with ``range = [inf]`` and ``line_of_sight = [false]``
  (``experiments/sweeps/radio.toml``);
* :func:`radio_figure`, *what does a shorter range cost in messages, accuracy and delivery,
  with and without line of sight?*: the messages (left), the RMS consensus error (middle) and
  the share of runs that delivered every payload (right) against the range, the mean over seeds
  per point; one line per (mechanism variant, line of sight), solid with line of sight, dashed
  without; the scenario's rule in blue and its best rival (:func:`radio_rival`) in vermilion,
  the other variants grey; the perfect radio as a dotted horizontal line in the variant's
  colour; a red cross where some seed did not deliver;
* :func:`smallest_delivering` and :func:`smallest_range_sentence`: the smallest range of the
  grid from which on every range delivered on every seed, said in a sentence made from the
  rows;
* :func:`radio_section`: all of it as Markdown lines for ``detc report`` (empty without a
  range study).

Rows with status ``failed`` are left out; ``stopped`` runs count as not delivered.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .figure_style import (  # noqa: E402
    FAILURE_COLOUR,
    MUTED_COLOUR,
    _ranges,
    legend_and_save,
    plain_ticks,
    role_style,
    seeds_text,
    title,
)
from .sweep_figures import default_variant, stats, usable, variant_order  # noqa: E402

#: the three panels: column, axis label
METRICS = (("transmissions_total", "messages (team, whole run)"),
           ("rms_consensus_error", "RMS consensus error [m]"),
           ("delivered_share", "runs that delivered every payload [%]"))
LOS_STYLE = {True: "-", False: "--"}
__all__ = ["has_range_study", "perfect_rows", "radio_figure", "radio_rival", "radio_section",
           "radio_table", "range_studies", "smallest_delivering", "smallest_range_sentence"]


def _finite_range(r: dict) -> bool:
    v = r.get("range")
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _robot_rows(rows: list[dict]) -> list[dict]:
    return [r for r in usable(rows) if r.get("plant") == "robots"]


def _delivered(r: dict) -> bool:
    return r.get("status") == "ok" and r.get("payload_delivered") is True


def range_studies(rows: list[dict]) -> list[str]:
    """The studies whose robot rows ran more than one finite range, sorted."""
    ranges = defaultdict(set)
    for r in _robot_rows(rows):
        if _finite_range(r):
            ranges[r["study"]].add(float(r["range"]))
    return sorted(s for s, v in ranges.items() if len(v) > 1)


def has_range_study(rows: list[dict]) -> bool:
    """Whether some study of ``rows`` swept the range (:func:`range_studies`)."""
    return bool(range_studies(rows))


def _ideal_channel(r: dict) -> bool:
    return not r.get("loss") and not r.get("delay") and r.get("fail_robot") is None


def perfect_rows(rows: list[dict], study_rows: list[dict]) -> list[dict]:
    """The perfect radio of a range study (module docstring): the rows of the same scenario,
    horizon and hold as ``study_rows`` with no radio (no range limit, no line of sight, every
    ``radio_*`` column empty) on an ideal channel."""
    if not study_rows:
        return []
    keys = {(r.get("scenario"), r.get("seconds"), r.get("hold")) for r in study_rows}
    return [r for r in _robot_rows(rows)
            if (r.get("scenario"), r.get("seconds"), r.get("hold")) in keys
            and not _finite_range(r) and not r.get("line_of_sight")
            and r.get("radio_switches") is None and _ideal_channel(r)]


def _lines(rows: list[dict]) -> list[tuple[str, bool]]:
    """(variant, line of sight) of the rows with a finite range, line of sight on first."""
    los = sorted({bool(r.get("line_of_sight")) for r in rows if _finite_range(r)},
                 reverse=True)
    return [(v, s) for v in variant_order(rows) for s in los
            if any(r["variant"] == v and bool(r.get("line_of_sight")) == s
                   and _finite_range(r) for r in rows)]


def _log_error(rs: list[dict]) -> float:
    e = [r["rms_consensus_error"] for r in rs
         if isinstance(r.get("rms_consensus_error"), float | int) and r["rms_consensus_error"] > 0]
    return float(np.mean(np.log(e))) if e else np.inf


def radio_rival(rows: list[dict], default: str | None) -> str | None:
    """The default variant's best rival on the radio: of the other variants, the one that
    delivered on the most runs at a finite range, then with the smallest mean of log RMS
    error over them."""
    scores = {}
    for v in variant_order(rows):
        if v == default:
            continue
        rs = [r for r in rows if r["variant"] == v and _finite_range(r)]
        if rs:
            scores[v] = (-sum(_delivered(r) for r in rs), _log_error(rs))
    return min(scores, key=lambda v: (scores[v], v)) if scores else None


def _metric(rs: list[dict], metric: str) -> dict | None:
    if metric == "delivered_share":
        return None if not rs else {"mean": 100.0 * sum(_delivered(r) for r in rs) / len(rs),
                                    "min": None, "max": None}
    return stats(r.get(metric) for r in rs)


def _points(lr: list[dict], metric: str):
    """(range, mean, min, max) per range of one line, and the (range, mean) where some seed
    did not deliver."""
    pts, fails = [], []
    for x in sorted({float(r["range"]) for r in lr}):
        at = [r for r in lr if float(r["range"]) == x]
        s = _metric(at, metric)
        if s is None:
            continue
        lo = s["mean"] if s["min"] is None else s["min"]
        hi = s["mean"] if s["max"] is None else s["max"]
        pts.append((x, s["mean"], lo, hi))
        if not all(_delivered(r) for r in at):
            fails.append((x, s["mean"]))
    return np.array(pts).reshape(-1, 4), np.array(fails).reshape(-1, 2)


def _los_text(on: bool) -> str:
    return "line of sight on" if on else "line of sight off"


def radio_figure(rows: list[dict], study: str, path: Path) -> Path | None:
    """The figure of the module docstring for ``study`` at ``path`` (PNG); None when the
    study has no rows with a finite range."""
    from matplotlib.lines import Line2D

    robot = _robot_rows(rows)
    sr = [r for r in robot if r["study"] == study and _finite_range(r)]
    if not sr:
        return None
    ref = perfect_rows(robot, sr)
    default, _own = default_variant(sr)
    rival = radio_rival(sr, default)
    role_of = {v: "default" if v == default else "rival" if v == rival else "other"
               for v in variant_order(sr)}
    mech = {r["variant"]: r["mechanism"] for r in sr}
    xs = sorted({float(r["range"]) for r in sr})
    span = (xs[-1] - xs[0]) or 1.0
    fig, axes = plt.subplots(1, len(METRICS), figsize=(13, 5.4), squeeze=False)
    lines = sorted(_lines(sr), key=lambda k: (role_of[k[0]] != "other", role_of[k[0]] ==
                                              "default"))  # the strong ones on top
    for key in lines:
        v, los = key
        role = role_of[v]
        st = role_style(role, mech.get(v))
        st["ls"] = LOS_STYLE[los]
        lr = [r for r in sr if r["variant"] == v and bool(r.get("line_of_sight")) == los]
        shift = {"default": -0.008, "rival": 0.008}.get(role, 0.0) * span
        for k, (metric, _label) in enumerate(METRICS):
            ax = axes[0, k]
            p, f = _points(lr, metric)
            if not len(p):
                continue
            ax.plot(p[:, 0] + shift, p[:, 1], **st)
            if role != "other" and metric != "delivered_share":
                yerr = np.maximum(0.0, [p[:, 1] - p[:, 2], p[:, 3] - p[:, 1]])  # rounding
                ax.errorbar(p[:, 0] + shift, p[:, 1], yerr=yerr,
                            fmt="none", ecolor=st["color"], elinewidth=1.0, capsize=2.5,
                            zorder=st["zorder"])
            if len(f) and metric == "rms_consensus_error":
                ax.plot(f[:, 0] + shift, f[:, 1], "x", color=FAILURE_COLOUR,
                        ms=9 if role != "other" else 6, mew=2, zorder=8)
    for v in variant_order(sr):
        rr = [r for r in ref if r["variant"] == v]
        if not rr:
            continue
        st = role_style(role_of[v], mech.get(v))
        for k, (metric, _label) in enumerate(METRICS):
            s = _metric(rr, metric)
            if s is not None:
                axes[0, k].axhline(s["mean"], color=st["color"], ls=":",
                                   lw=max(1.0, st["lw"] - 0.6), alpha=st.get("alpha", 1.0),
                                   zorder=1)
    for k, (metric, label) in enumerate(METRICS):
        ax = axes[0, k]
        ax.set_xlabel("radio range, every robot [m]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        if metric == "rms_consensus_error":
            ax.set_yscale("log")
        if metric == "delivered_share":
            ax.set_ylim(-5, 105)
        plain_ticks(ax, "y")
    handles, labels = [], []
    for role, v, tag in (("default", default, "the scenario's rule"),
                         ("rival", rival, "best rival")):
        if v is None:
            continue
        st = role_style(role, mech.get(v))
        handles.append(Line2D([], [], **{k: x for k, x in st.items() if k != "zorder"}))
        labels.append(f"{v} ({tag})")
    n_other = sum(role == "other" for role in role_of.values())
    if n_other:
        handles.append(Line2D([], [], color=MUTED_COLOUR, lw=0.9, marker="o", ms=4))
        labels.append(f"the other {n_other} variant(s)")
    for los, ls in LOS_STYLE.items():
        if any(k[1] == los for k in lines):
            handles.append(Line2D([], [], color="0.2", lw=1.2, ls=ls))
            labels.append(_los_text(los))
    if ref:
        handles.append(Line2D([], [], color="0.2", lw=1.2, ls=":"))
        labels.append("perfect radio (every configured link up)")
    handles.append(Line2D([], [], ls="", marker="x", color=FAILURE_COLOUR, ms=8, mew=2))
    labels.append("some seed did not deliver")
    scen = sr[0].get("scenario")
    top = title(fig, "What does a shorter radio range cost in messages, accuracy and delivery, "
                "with and without line of sight?",
                f"{scen}, study {study}: {seeds_text(sr)}, bars min-max over seeds; blue: "
                f"the scenario's rule; vermilion: its best rival (of the other variants, the "
                f"most runs delivered, then the smallest error); solid: line of sight on, "
                f"dashed: off; dotted: the same variant on the perfect radio"
                + (f" ({seeds_text(ref)})" if ref else " (not run)"))
    return legend_and_save(fig, handles, labels, 4, top, path, base=0.12)


def smallest_delivering(rows: list[dict]) -> dict[tuple[str, bool], dict]:
    """Per (variant, line of sight) of rows with a finite range: ``seeds`` (every seed run),
    ``ranges`` (sorted), ``failed`` (range -> the seeds that did not deliver, or that have no
    row there), ``smallest`` (the smallest range at which every seed delivered; None: none did)
    and ``from`` (the smallest range from which on every range of the grid delivered on every
    seed; None: the largest did not)."""
    out = {}
    for key in _lines(rows):
        v, los = key
        lr = [r for r in rows if r["variant"] == v and bool(r.get("line_of_sight")) == los
              and _finite_range(r)]
        seeds = sorted({int(r["seed"]) for r in lr})
        ranges = sorted({float(r["range"]) for r in lr})
        failed = {}
        for x in ranges:
            at = {int(r["seed"]): r for r in lr if float(r["range"]) == x}
            bad = [s for s in seeds if s not in at or not _delivered(at[s])]
            if bad:
                failed[x] = bad
        ok = [x for x in ranges if x not in failed]
        start = None
        for x in reversed(ranges):
            if x in failed:
                break
            start = x
        out[key] = {"seeds": seeds, "ranges": ranges, "failed": failed,
                    "smallest": ok[0] if ok else None, "from": start}
    return out


def _m(x: float) -> str:
    return f"{x:g} m"


def _seed_list(seeds: list[int]) -> str:
    return ("seed " if len(seeds) == 1 else "seeds ") + _ranges(seeds)


def smallest_range_sentence(rows: list[dict], variant: str, los: bool) -> str | None:
    """The smallest range that delivers on every seed, for one (variant, line of sight), as a
    sentence made from ``rows`` (None: no such rows)."""
    s = smallest_delivering(rows).get((variant, los))
    if s is None:
        return None
    seeds, ranges, failed = s["seeds"], s["ranges"], s["failed"]
    who = (f"With `{variant}` and {_los_text(los)}, over {len(seeds)} "
           f"{'seed' if len(seeds) == 1 else 'seeds'} ({_ranges(seeds)}) and the ranges "
           f"{', '.join(_m(x) for x in ranges)}")
    if s["from"] is None:
        return (f"{who}, even the largest range did not deliver every payload on every seed "
                f"(at {_m(ranges[-1])}: {_seed_list(failed[ranges[-1]])} did not); "
                + ("no range of the grid delivered on every seed." if s["smallest"] is None
                   else f"the smallest range that did is {_m(s['smallest'])}, below ranges "
                   "that did not."))
    text = f"{who}: the smallest range at which every payload was delivered on every seed is "
    if s["from"] == ranges[0]:
        return (text + f"{_m(ranges[0])}, the smallest of the grid (every range delivered on "
                "every seed: the grid does not reach a range at which delivery fails).")
    below = max(x for x in ranges if x < s["from"])
    above = ("the largest of the grid" if s["from"] == ranges[-1]
             else "and every larger range of the grid delivered too")
    text += (f"{_m(s['from'])}, {above}; at {_m(below)}, {_seed_list(failed[below])} did not "
             "deliver")
    lower_ok = [x for x in ranges if x < below and x not in failed]
    if lower_ok:
        text += (f" (though every seed delivered at {', '.join(_m(x) for x in lower_ok)}, "
                 "below that failure)")
    return text + "."


def _f(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}"


def _mean(rs: list[dict], key: str):
    s = stats(r.get(key) for r in rs)
    return None if s is None else s["mean"]


def _table_row(label: str, los: str, v: str, rs: list[dict]) -> str:
    lon = stats(r.get("radio_longest_unrooted_s") for r in rs)
    return (f"| {label} | {los} | `{v}` | {len(rs)} | {_f(_mean(rs, 'transmissions_total'))} | "
            f"{_f(_mean(rs, 'rms_consensus_error'))} | "
            f"{sum(_delivered(r) for r in rs)}/{len(rs)} | "
            f"{_f(_mean(rs, 'payload_distance_to_goal_m'))} | "
            f"{_f(_mean(rs, 'radio_switches'))} | {_f(_mean(rs, 'radio_rooted_share'))} | "
            f"{'-' if lon is None else _f(lon['max'])} | "
            f"{_f(_mean(rs, 'radio_copies_lost_range'))} | "
            f"{_f(_mean(rs, 'radio_copies_lost_sight'))} | "
            f"{_f(_mean(rs, 'radio_broadcasts_forced'))} |")


def radio_table(rows: list[dict], study: str) -> list[str]:
    """Markdown lines: per range, line of sight and variant of ``study``, the means over seeds,
    then the perfect radio's rows."""
    robot = _robot_rows(rows)
    sr = [r for r in robot if r["study"] == study and _finite_range(r)]
    lines = ["| range [m] | line of sight | variant | runs | messages | RMS error [m] | "
             "delivered | worst payload's distance [m] | link switches | share rooted | "
             "longest unrooted, worst seed [s] | copies lost to range | to line of sight | "
             "broadcasts forced |", "|---" * 14 + "|"]
    order = {v: k for k, v in enumerate(variant_order(sr))}
    groups = defaultdict(list)
    for r in sr:
        groups[(order[r["variant"]], not r.get("line_of_sight"), float(r["range"]),
                r["variant"])].append(r)
    for k in sorted(groups):
        _o, los_off, x, v = k
        lines.append(_table_row(_f(x), "off" if los_off else "on", v, groups[k]))
    ref = perfect_rows(robot, sr)
    for v in variant_order(ref):
        lines.append(_table_row("perfect radio", "-", v, [r for r in ref if r["variant"] == v]))
    return lines


def radio_section(rows: list[dict], out: Path) -> list[str]:
    """Markdown lines for ``detc report``: per range study its figure (``radio_STUDY.png`` in
    ``out``), the smallest-range sentences and the table (empty without a range study)."""
    studies = range_studies(rows)
    if not studies:
        return []
    robot = _robot_rows(rows)
    lines = ["## The radio: range and line of sight", "",
             "Messages, error and delivery against every robot's radio range, with line of "
             "sight on and off, against the perfect radio (no range limit, no line of sight: "
             "every configured link up; `experiments/radio_figures.py`). Delivered: every "
             "payload within its tolerance of its goal at the end; a stopped run is not "
             "delivered.", ""]
    for study in studies:
        sr = [r for r in robot if r["study"] == study and _finite_range(r)]
        fig = radio_figure(rows, study, Path(out) / f"radio_{study}.png")
        lines += [f"### {study}: `{sr[0].get('scenario')}`, T = {_f(sr[0].get('seconds'))} s",
                  ""]
        if fig is not None:
            lines += [f"![radio_{study}]({fig.name})", ""]
        for v, los in _lines(sr):
            sentence = smallest_range_sentence(sr, v, los)
            if sentence:
                lines.append(f"- {sentence}")
        lines += ["", *radio_table(rows, study), ""]
    return lines
