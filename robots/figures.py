"""PNG figures of a robot run from its log arrays; each title asks the question it answers.

* ``consensus_error.png``: how far is each robot from its slot on the leader?
* ``disturbance.png``: does each observer's estimate follow the disturbance its robot feels?
* ``eta.png``: does each robot's dynamic variable eta_i stay positive?
* ``triggers.png``: when does each robot broadcast, against the ground and the gust? (on a
  radio, with a strip: how many links are up, and when the leader did not reach everyone)
* ``inter_event.png``: how long does each robot stay silent between broadcasts? The empirical
  CDF of its inter-event times on a log time axis, with the dwell, the control period and the
  proven lower bound (none on the robots) marked, each robot's minimum, 5th percentile and
  median, and the share of its broadcasts that the dwell delayed.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .result import consensus_error  # noqa: E402


def _log_lines(t, values, ylabel: str, title: str, path: Path, size) -> Path:
    """One line per robot of ``values (K, N)`` on a log axis, saved to ``path``; a symmetric
    log axis (linear within 1 % of the largest magnitude) when some value is not positive,
    which a log axis would silently drop (the dynamic rule's eta inside a dwell)."""
    fig, ax = plt.subplots(figsize=size)
    for i in range(values.shape[1]):
        ax.plot(t, values[:, i], color=f"C{i % 10}", lw=1.2, label=f"robot {i}")
    finite = values[np.isfinite(values)]
    if finite.size and finite.min() <= 0:
        ax.set_yscale("symlog", linthresh=max(1e-2 * float(np.abs(finite).max()), 1e-300))
        ax.axhline(0.0, color="0.4", lw=0.8)
        title += "\n(symmetric log axis, linear near 0: some values <= 0)"
    else:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in the (K,) bool ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def draw_triggers(ax, t, instants, patches=(), base_friction: float = 1.0,
                  wheel_friction=None, gust_peaks=None) -> None:
    """Per robot, its broadcasts as ticks (count at right), the time it spends on a patch
    shaded in the patch's colour (a ``broken_barh`` labelled ``"on KIND ..."``), and the
    gust's peaks (times of largest |push|) as marks at the top of its row, so the messages
    can be read against the disturbance.

    Args:
        ax: the matplotlib axes to draw on.
        t: (K,) step start times [s]; instants: per robot its broadcast times [s] (t = 0
            first, not drawn).
        patches: the terrain's patches (``kind``, ``friction``, ``rgba``), in its order.
        base_friction: the ground's friction coefficient.
        wheel_friction: (K, N, 2) the log's wheel frictions; None draws no shading.
        gust_peaks: per robot, the peak times of its push [s] (see
            :func:`robots.disturbances.push_peaks`); None draws none.
    """
    from .disturbances import patch_under

    n = len(instants)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    if wheel_friction is not None and len(patches):
        under = patch_under(wheel_friction, [p.friction for p in patches], base_friction)
        for k, p in enumerate(patches):
            for i in range(n):
                spans = [(t[a], t[b - 1] + dt - t[a]) for a, b in _runs(under[:, i] == k)]
                if spans:
                    ax.broken_barh(spans, (i - 0.45, 0.9), facecolors=[(*p.rgba[:3], 0.45)],
                                   edgecolors="0.55", linewidths=0.4, zorder=0,
                                   label=f"on {p.kind} (friction {p.friction:g})")
    for i, ev in enumerate(instants):
        ax.vlines(ev[1:], i - 0.4, i + 0.4, color=f"C{i % 10}", lw=0.8, zorder=2)
        ax.text(t[-1] * 1.01, i, str(len(ev) - 1), va="center", fontsize=8)
        if gust_peaks is not None and len(gust_peaks[i]):
            ax.plot(gust_peaks[i], np.full(len(gust_peaks[i]), i + 0.42), "v", ms=4,
                    color="0.15", ls="none", zorder=3, label="gust peak (largest |push|)")
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        keep = dict(zip(labels, handles, strict=True))  # one entry per patch kind and for the gust
        ax.legend(keep.values(), keep.keys(), fontsize=7, loc="upper center",
                  bbox_to_anchor=(0.5, -0.25 if n > 2 else -0.4), ncol=len(keep), frameon=False)
    ax.set_yticks(range(n))
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_ylabel("robot")
    ax.set_xlabel("t [s]")
    ax.set_xlim(0, t[-1] * 1.06)
    ax.set_title("When does each robot broadcast, against the ground and the gust?\n"
                 "(a tick per broadcast, count at right)", fontsize=10)


def draw_links(ax, t, hears, rooted) -> None:
    """The radio's strip under triggers.png: the number of directed links up (``hears``
    (K, N, N) bool) against time ``t`` (K,) [s], shaded red where the leader did not reach
    every robot (``rooted`` (K,) bool False: no spanning tree rooted at the leader)."""
    n_links = np.asarray(hears).sum(axis=(1, 2))
    ax.step(t, n_links, where="post", color="C0", lw=1.2)
    ax.set_ylabel("links up")
    ax.set_ylim(0, max(1, int(n_links.max())) * 1.15)
    for a, b in _runs(~np.asarray(rooted, dtype=bool)):
        end = t[b] if b < len(t) else t[-1]
        ax.axvspan(t[a], end, color="C3", alpha=0.25, lw=0)
    unrooted = float((~np.asarray(rooted)).mean())
    switches = int(np.count_nonzero(hears[1:] != hears[:-1]))
    ax.set_title(f"How many links are up? (red: no spanning tree from the leader, "
                 f"{100 * unrooted:.0f} % of the run; {switches} switches)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.set_xlabel("t [s]")


def triggers_figure(t, instants, path: Path, links=None, **context) -> Path:
    """triggers.png: :func:`draw_triggers` (``context``: its keyword arguments) saved to
    ``path``; with ``links`` = (hears (K, N, N), rooted (K,)) of a run on a radio, the strip of
    :func:`draw_links` under it."""
    if links is None:
        fig, ax = plt.subplots(figsize=(8, 0.5 * len(instants) + 1.8))
        draw_triggers(ax, t, instants, **context)
    else:
        h = 0.5 * len(instants) + 1.8
        fig, (ax, lax) = plt.subplots(2, 1, figsize=(8, h + 1.6), sharex=True,
                                      gridspec_kw={"height_ratios": [h, 1.6]})
        draw_triggers(ax, t, instants, **context)
        ax.set_xlabel("")
        draw_links(lax, t, *links)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


#: the percentile of the inter-event times stated beside the minimum and the median
LOW_PERCENTILE = 5


def inter_event_stats(instants) -> list[dict | None]:
    """Per robot, its inter-event times (the gaps between consecutive broadcasts, the one at
    t = 0 included) as ``{"gaps": sorted array [s], "n", "min", "low", "median"}`` (``low``:
    the :data:`LOW_PERCENTILE` th percentile), or None when it never broadcast after t = 0."""
    out = []
    for ev in instants:
        gaps = np.sort(np.diff(np.asarray(ev, float)))
        out.append(None if gaps.size == 0 else {
            "gaps": gaps, "n": int(gaps.size), "min": float(gaps[0]),
            "low": float(np.percentile(gaps, LOW_PERCENTILE)),
            "median": float(np.median(gaps))})
    return out


def _seconds(v: float) -> str:
    return f"{v:.3g} s"


def inter_event_figure(instants, path: Path, dwell: float = 0.0, ctrl_dt: float | None = None,
                       dwell_delayed=None, dwell_delayed_share=None,
                       team_delayed_share: float | None = None,
                       lower_bound: float | None = None) -> Path:
    """inter_event.png: per robot the empirical CDF of its inter-event times on a log axis.

    Args:
        instants: per robot its broadcast instants [s] (t = 0 first).
        path: where to write the PNG.
        dwell: the rule's dwell [s] (0: none; marked when set).
        ctrl_dt: the control period [s], the shortest gap the sampled loop can make (marked).
        dwell_delayed, dwell_delayed_share: per robot, the broadcasts the dwell delayed and
            their share of its broadcasts (``summary.json``); None leaves them out.
        team_delayed_share: the team's share of broadcasts the dwell delayed.
        lower_bound: a proven lower bound on the inter-event time [s] (Theorem 4's, where one
            is computed), drawn when given; None says "no proven bound" in the legend.
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    stats = inter_event_stats(instants)
    fig, ax = plt.subplots(figsize=(8, 4.2 + 0.22 * len(instants)))
    every = np.concatenate([s["gaps"] for s in stats if s is not None] or [np.zeros(0)])
    for i, s in enumerate(stats):
        label = f"robot {i}: "
        if s is None:
            label += "no broadcast after t = 0"
            ax.plot([], [], color=f"C{i % 10}", lw=1.6, label=label)
            continue
        label += (f"{s['n']} gaps, min {_seconds(s['min'])}, p{LOW_PERCENTILE} "
                  f"{_seconds(s['low'])}, median {_seconds(s['median'])}")
        if dwell_delayed is not None:
            share = None if dwell_delayed_share is None else dwell_delayed_share[i]
            label += f"; dwell delayed {int(dwell_delayed[i])}" + (
                "" if share is None else f" ({share:.0%})")
        x = np.concatenate([[s["gaps"][0]], s["gaps"]])
        y = np.concatenate([[0.0], np.arange(1, s["n"] + 1) / s["n"]])
        ax.step(x, y, where="post", color=f"C{i % 10}", lw=1.6, label=label)
    if dwell:
        ax.axvline(dwell, color="0.15", lw=1.4, ls="--", label=f"dwell {_seconds(dwell)}")
    if lower_bound is not None:
        ax.axvline(lower_bound, color="red", lw=1.4,
                   label=f"proven lower bound {_seconds(lower_bound)}")
    # the axis spans the gaps, the dwell and the bound; the control period (the shortest gap
    # the sampled loop can make) is drawn when it lies within a decade of them, else named
    marks = [v for v in (dwell, lower_bound) if v]
    lo = min([*every, *marks]) if every.size or marks else (ctrl_dt or 1e-2)
    hi = max([*every, *marks]) if every.size or marks else 10 * lo
    if ctrl_dt and ctrl_dt >= lo / 10:
        lo = min(lo, ctrl_dt)
        ax.axvline(ctrl_dt, color="0.45", lw=1.0, ls=":",
                   label=f"control period {_seconds(ctrl_dt)} (the shortest possible gap)")
    handles, labels = ax.get_legend_handles_labels()
    if ctrl_dt and ctrl_dt < lo:
        handles.append(Line2D([], [], alpha=0.0))
        labels.append(f"control period {_seconds(ctrl_dt)} (the shortest possible gap; left "
                      "of the axis)")
    if lower_bound is None:
        handles.append(Line2D([], [], alpha=0.0))
        labels.append("no proven lower bound on the robots' inter-event times")
    ax.set_xscale("log")
    ax.set_xlim(lo / 1.6, hi * 1.6)
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("time between two broadcasts of one robot [s] (log axis)")
    ax.set_ylabel("share of its gaps <= t")
    ax.grid(alpha=0.3, which="both")
    title = "How long does each robot stay silent between broadcasts?"
    sub = "empirical CDF of each robot's inter-event times, the gap from t = 0 included"
    if dwell_delayed is not None and dwell:
        sub += f"\nthe dwell delayed {int(np.sum(dwell_delayed))} of the team's broadcasts"
        if team_delayed_share is not None:
            sub += f", {team_delayed_share:.0%}"
    ax.set_title(f"{title}\n{sub}", fontsize=10)
    ax.legend(handles, labels, fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.16),
              ncol=1, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_run_figures(arr: dict, instants: list[list[float]], out: Path, patches=(),
                     base_friction: float = 1.0, gust_peaks=None, *, dwell: float = 0.0,
                     ctrl_dt: float | None = None, dwell_delayed=None,
                     dwell_delayed_share=None, team_delayed_share=None) -> list[Path]:
    """consensus_error.png, disturbance.png, eta.png, triggers.png, inter_event.png; returns
    the paths.

    ``patches``, ``base_friction`` and ``gust_peaks`` are for triggers.png (see
    :func:`triggers_figure`); ``dwell``, ``ctrl_dt`` and the dwell's delays for
    inter_event.png (see :func:`inter_event_figure`)."""
    out = Path(out)
    t = arr["t"]
    n = arr["xhat"].shape[1]
    paths = []

    e = consensus_error(arr["x_true"], arr["x0"])
    paths.append(_log_lines(t, e, "|x_i - x_0| [m]",
                            "How far is each robot from its slot on the leader?",
                            out / "consensus_error.png", (8, 4)))

    rows = min(n, 4)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.2 * rows), sharex=True, squeeze=False)
    for i in range(rows):
        for c, name in enumerate(("x", "y")):
            ax = axes[i, c]
            ax.plot(t, arr["d_true"][:, i, c], color="0.6", lw=1.0, label="ground truth")
            ax.plot(t, arr["dhat"][:, i, c], color=f"C{i}", lw=1.2, label="estimate dhat")
            ax.set_ylabel(f"robot {i}: d_{name} [m/s]")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Does each observer's estimate dhat follow the disturbance its robot feels, "
                 "p' - (A x + u)?" + (f" (first {rows} of {n} robots)" if rows < n else ""),
                 fontsize=10)
    fig.tight_layout()
    paths.append(out / "disturbance.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    st = arr["trigger_state"]
    if st.size:
        question = "Does each robot's dynamic variable eta_i(t) stay positive?"
        if dwell:
            question += f" (a {dwell:g} s dwell lets it fall below zero)"
        paths.append(_log_lines(t, st[:, :, 0], "eta_i", question, out / "eta.png", (8, 3.5)))

    paths.append(triggers_figure(t, instants, out / "triggers.png", patches=patches,
                                 base_friction=base_friction,
                                 wheel_friction=arr.get("wheel_friction"),
                                 gust_peaks=gust_peaks,
                                 links=(arr["radio_hears"], arr["radio_rooted"])
                                 if "radio_hears" in arr else None))
    paths.append(inter_event_figure(instants, out / "inter_event.png", dwell=dwell,
                                    ctrl_dt=ctrl_dt, dwell_delayed=dwell_delayed,
                                    dwell_delayed_share=dwell_delayed_share,
                                    team_delayed_share=team_delayed_share))
    return paths
