"""PNG figures of a transport run from its log arrays."""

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
        title += " (symmetric log axis: some values <= 0)"
    else:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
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
    ax.set_title("Broadcasts (count at right) against the ground and the gust")


def triggers_figure(t, instants, path: Path, **context) -> Path:
    """triggers.png: :func:`draw_triggers` (``context``: its keyword arguments) saved to
    ``path``."""
    fig, ax = plt.subplots(figsize=(8, 0.5 * len(instants) + 1.8))
    draw_triggers(ax, t, instants, **context)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_run_figures(arr: dict, instants: list[list[float]], out: Path, patches=(),
                     base_friction: float = 1.0, gust_peaks=None) -> list[Path]:
    """consensus_error.png, disturbance.png, eta.png, triggers.png; returns the paths.

    ``patches``, ``base_friction`` and ``gust_peaks`` are for triggers.png (see
    :func:`triggers_figure`)."""
    out = Path(out)
    t = arr["t"]
    n = arr["xhat"].shape[1]
    paths = []

    e = consensus_error(arr["x_true"], arr["x0"])
    paths.append(_log_lines(t, e, "|x_i - x_0| [m]",
                            "Consensus error (distance of each robot from its slot on the leader)",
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
    fig.suptitle("Disturbance felt, p' - (A x + u), and its estimate"
                 + (f" (first {rows} of {n} robots)" if rows < n else ""))
    fig.tight_layout()
    paths.append(out / "disturbance.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    st = arr["trigger_state"]
    if st.size:
        paths.append(_log_lines(t, st[:, :, 0], "eta_i", "Dynamic trigger variables eta_i(t)",
                                out / "eta.png", (8, 3.5)))

    paths.append(triggers_figure(t, instants, out / "triggers.png", patches=patches,
                                 base_friction=base_friction,
                                 wheel_friction=arr.get("wheel_friction"),
                                 gust_peaks=gust_peaks))
    return paths
