"""Theorem 3 (3.22)-(3.23) and the matrix of (3.27): the closed loop with the dynamic rule,
for the coupling gains' box of values, in the printed and the proof's reading, jointly with
Theorem 1 and the trigger's constraints (docs/theorems.md, "Theorem 3")."""

from __future__ import annotations

import itertools

import numpy as np
from scipy import optimize

from controllers.errors import BadValue
from controllers.model.system import LinearSystem
from controllers.theorems.checks import Check, lmax_sym
from controllers.triggers import DynamicTrigger

#: The most vertices of the gains' box the matrix reading enumerates (2^N for N gains that
#: vary); a larger team is refused rather than sampled.
MAX_VERTICES = 2**14


def box_vertices(box: np.ndarray) -> np.ndarray:
    """(V, N) the distinct vertices of the box ``box`` (N, 2) of ``[min, max]`` per gain
    (a gain whose range is one value contributes one coordinate)."""
    box = np.asarray(box, dtype=float)
    sides = [(lo,) if lo == hi else (lo, hi) for lo, hi in box]
    count = int(np.prod([len(s) for s in sides]))
    if count > MAX_VERTICES:
        raise BadValue(f"the gains' box has {count} vertices (more than {MAX_VERTICES}): "
                       "Theorem 3's matrix reading enumerates them; use fewer time-varying "
                       "gains")
    return np.array(list(itertools.product(*sides)), dtype=float).reshape(count, len(sides))


def node_matrix(hmat: np.ndarray, k: np.ndarray, c2: float) -> np.ndarray:
    """(N, N) ``-(K H + H K) + 2 c2 K H H^T K`` for ``K = diag(k)``, ``H = L + Gamma``: the
    coupling part of (3.27)'s first line (``H H^T = H^2`` for the undirected graph)."""
    KH = np.asarray(k, dtype=float)[:, None] * hmat
    return -(KH + KH.T) + 2.0 * c2 * (KH @ KH.T)


def coupling_matrix(system: LinearSystem, hmat, k, c1: float, c2: float) -> np.ndarray:
    """(N n1, N n1) the symmetric part of (3.27)'s first-line matrix at ``K = diag(k)``:
    ``I (x) (sym(2A) + c1 E1 E1^T) + (-(KH + HK) + 2 c2 K H^2 K) (x) I``."""
    n = len(hmat)
    S = (system.A + system.A.T) + c1 * (system.E1 @ system.E1.T)
    return np.kron(np.eye(n), S) + np.kron(node_matrix(hmat, k, c2), np.eye(system.n1))


def coupling_lmax(hmat: np.ndarray, box: np.ndarray, c2: float) -> tuple[float, np.ndarray]:
    """``max over K in the box of lmax(-(KH + HK) + 2 c2 K H^2 K)`` and a vertex attaining it.

    Exact, not sampled: for ``c2 >= 0`` the matrix is affine in ``K`` plus ``2 c2 X X^T``
    with ``X = K H`` linear in ``K``, which is convex in the Loewner order; ``lmax`` is
    convex and monotone, so the value is a convex function of ``k`` and its maximum over
    the box (the convex hull of its vertices) is attained at a vertex (docs/theorems.md).
    """
    if c2 < 0:
        raise BadValue(f"c2 must be >= 0 for the vertex check, got {c2}")
    best, arg = -np.inf, None
    for v in box_vertices(box):
        val = float(np.linalg.eigvalsh(node_matrix(hmat, v, c2))[-1])
        if val > best:
            best, arg = val, v
    return best, arg


def matrix_reading_value(system: LinearSystem, hmat, box, c1: float, c2: float) -> float:
    """``max over K in the box of lmax`` of (3.27)'s first-line matrix: the
    Kronecker terms commute, so it is ``lmax(sym(2A) + c1 E1 E1^T) +`` :func:`coupling_lmax`."""
    S = (system.A + system.A.T) + c1 * (system.E1 @ system.E1.T)
    return float(np.linalg.eigvalsh(S)[-1]) + coupling_lmax(hmat, box, c2)[0]


def _best_c(margins) -> tuple[float, float, float]:
    """``(joint, c1, c2)``: the largest ``min(margins(log c1, log c2))`` found by a grid over
    ``c = e^-12 .. e^12`` and a Nelder-Mead refinement (fixed settings: reproducible)."""
    grid = np.linspace(-12, 12, 41)
    best = max(((min(margins((a, b))), (a, b)) for a in grid for b in grid),
               key=lambda p: p[0])
    res = optimize.minimize(lambda p: -min(margins(p)), np.array(best[1]),
                            method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12})
    logc = res.x if -res.fun > best[0] else np.array(best[1])
    c1, c2 = np.exp(logc)
    return float(min(margins(logc))), float(c1), float(c2)


def _joint(margins, f_worst: float, both: str, trigger, reading: str, ok: bool = True,
           why_not: str = "") -> list[Check]:
    """The "Theorem 3, jointly" line of a reading (its conditions at one best (c1, c2)) and the
    trigger's r1 + 1/c2 < r4 line at that c2; impossible when Theorem 1 has no H_i > 0
    (``f_worst`` not finite). ``ok`` and ``why_not``: a reading's extra validity condition."""
    if not np.isfinite(f_worst):
        return [Check("Theorem 3, jointly", False, -np.inf,
                      f"{both} at one (c1, c2): impossible, Theorem 1 has no H_i > 0", reading)]
    joint, c1, c2 = _best_c(margins)
    return [Check("Theorem 3, jointly", joint > 0 and ok, joint,
                  f"{both} at the best single (c1, c2) = ({c1:.4g}, {c2:.4g})" + why_not,
                  reading), *_trigger_line(trigger, c2, reading)]


def _trigger_line(trigger, c2: float | None, reading: str) -> list[Check]:
    if not isinstance(trigger, DynamicTrigger) or c2 is None:
        return []
    m = trigger.r4 - trigger.r1 - 1.0 / c2
    return [Check("constraint under (3.16): r1 + 1/c2 < r4", m > 0, m,
                  f"at this reading's c2 = {c2:.4g}", reading)]


def printed_theorem3_checks(system, hmat, kbar, f_printed, unit, trigger) -> list[Check]:
    """(3.22), (3.23) as printed, each alone and jointly."""
    hnorm = float(np.linalg.norm(hmat, 2))
    E1E1 = system.E1 @ system.E1.T
    dyn = isinstance(trigger, DynamicTrigger)

    def margins(logc):
        c1, c2 = np.exp(logc)
        m1 = -(lmax_sym(2 * system.A + c1 * E1E1) + 2 * kbar * hnorm * (1 + c2 * kbar * hnorm))
        ms = [m1, -(f_printed + max(1 / c1, 1 / c2))]
        if dyn:
            ms.append(trigger.r4 - trigger.r1 - 1 / c2)
        return ms

    why_not = "" if unit or not np.isfinite(f_printed) else (
        "; some best H_i has ||H_i|| < 1, where the printed step (3.13) does not hold: not a "
        "certificate")
    out = []
    # each inequality on its own, at its own best (c1, c2): (3.22) is best as c1, c2 -> 0,
    # (3.23) as c1, c2 -> infinity
    alone22 = -(lmax_sym(2 * system.A) + 2 * kbar * hnorm)
    out.append(Check("Theorem 3 (3.22)", alone22 > 0, alone22,
                     f"on its own, sup over c1, c2 > 0 (c1, c2 -> 0); kbar = {kbar:.4g}, "
                     f"|L+Gamma| = {hnorm:.4g}", "printed"))
    out.append(Check("Theorem 3 (3.23)", -f_printed > 0 and unit, -f_printed,
                     "on its own, sup over c1, c2 > 0 (c1, c2 -> infinity): minus the worst "
                     "printed Theorem 1 value" + why_not, "printed"))
    both = "(3.22), (3.23)" + (" and r1 + 1/c2 < r4" if dyn else "")
    return out + _joint(margins, f_printed, both, trigger, "printed", unit, why_not)


def proof_theorem3_checks(system, hmat, box, f_proof, trigger) -> list[Check]:
    """(3.27)'s first-line matrix over the gains' box, (3.23) in the supported form, each
    alone and jointly."""
    dyn = isinstance(trigger, DynamicTrigger)
    name = "Theorem 3 (3.27) matrix, every K in the gains' box"
    S0 = system.A + system.A.T
    E1E1 = system.E1 @ system.E1.T
    nv = len(box_vertices(box))

    def margins(logc):
        c1, c2 = np.exp(logc)
        m1 = -(float(np.linalg.eigvalsh(S0 + c1 * E1E1)[-1]) + coupling_lmax(hmat, box, c2)[0])
        ms = [m1, -(f_proof + max(1 / c1, 1 / c2))]
        if dyn:
            ms.append(trigger.r4 - trigger.r1 - 1 / c2)
        return ms

    span = ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in box)
    alone, vertex = coupling_lmax(hmat, box, 0.0)
    alone = -(float(np.linalg.eigvalsh(S0)[-1]) + alone)
    out = [Check(name, alone > 0, alone,
                 f"on its own, sup over c1, c2 > 0 (c1, c2 -> 0); k_i in {span}: "
                 f"{nv} vertices, worst at k = {np.array2string(vertex, precision=4)}", "proof"),
           Check("Theorem 3 (3.23), supported form", -f_proof > 0, -f_proof,
                 "on its own, sup over c1, c2 > 0 (c1, c2 -> infinity): minus the worst "
                 "supported Theorem 1 value, H's scale fixed by P_i", "proof")]
    both = "(3.27) matrix, (3.23)" + (" and r1 + 1/c2 < r4" if dyn else "")
    return out + _joint(margins, f_proof, both, trigger, "proof")
