"""PNG figures of a transport run from its log arrays."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _log_lines(t, values, ylabel: str, title: str, path: Path, size) -> Path:
    """One line per robot of ``values (K, N)`` on a log axis, saved to ``path``."""
    fig, ax = plt.subplots(figsize=size)
    for i in range(values.shape[1]):
        ax.plot(t, values[:, i], color=f"C{i % 10}", lw=1.2, label=f"robot {i}")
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


def save_run_figures(arr: dict, instants: list[list[float]], out: Path) -> list[Path]:
    """consensus_error.png, disturbance.png, eta.png, triggers.png; returns the paths."""
    out = Path(out)
    t = arr["t"]
    n = arr["xhat"].shape[1]
    paths = []

    e = np.linalg.norm(arr["x_true"] - arr["x0"][:, None, :], axis=-1)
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

    fig, ax = plt.subplots(figsize=(8, 0.5 * n + 1.5))
    for i, ev in enumerate(instants):
        ax.vlines(ev[1:], i - 0.4, i + 0.4, color=f"C{i % 10}", lw=0.8)
        ax.text(t[-1] * 1.01, i, str(len(ev) - 1), va="center", fontsize=8)
    ax.set_yticks(range(n))
    ax.set_ylabel("robot")
    ax.set_xlabel("t [s]")
    ax.set_xlim(0, t[-1] * 1.06)
    ax.set_title("Broadcasts (count at right)")
    fig.tight_layout()
    paths.append(out / "triggers.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
