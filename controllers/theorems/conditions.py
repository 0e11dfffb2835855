"""The sufficient conditions of the paper, checked numerically, in two readings.

docs/theorems.md derives each line below from the paper's proofs; in short:

* **printed**: the conditions as the theorems print them.

  - Theorem 1 (3.8), per follower: ``H_i > 0`` of the form
    ``[[H_i1, (P_i C)^T], [P_i C, P_i E2]]`` with
    ``lmax(H_i U_i + U_i^T H_i) + 2 d lmax(H_i^T H_i) < 0``, where
    ``U_i = [[A - G_i1 C, E1 - G_i1 E2], [-G_i2 C, -G_i2 E2]]``. Only ``H_i1`` is free: we
    search it (a Schur-complement parametrisation keeps ``H_i > 0``). The step (3.13) bounds
    ``2 z^T H Q D Q^T z`` by ``2 d ||H||^2 |z|^2``, which holds only when ``||H_i|| >= 1``: a
    line whose best ``H_i`` has ``||H_i|| < 1`` is not certified, whatever its sign.
  - Theorem 3 (3.22)-(3.23): for some ``c1, c2 > 0``,
    ``lmax(2A + c1 E1 E1^T) + 2 kbar |L+Gamma| (1 + c2 kbar |L+Gamma|) < 0`` and
    ``lmax(H_i U_i + U_i^T H_i) + 2 d lmax(H_i^T H_i) + max(1/c1, 1/c2) < 0``, jointly with
    ``r1 + 1/c2 < r4``.

* **proof**: what the proofs' steps give.

  - Theorem 1, the form the step (3.13) supports: ``lmax(H U + U^T H) + 2 d ||H|| < 0``
    (``||Q|| = 1``). It is homogeneous of degree one in ``H``: scaling ``H`` does not change
    its sign, and the margin reported is the scale-free decay rate
    ``-(lmax(H U + U^T H) + 2 d ||H||) / ||H||`` [1/s].
  - Theorem 3, the matrix of (3.27)'s first line, for every ``K = diag(k_i)`` in the box of
    the gains' ranges over the horizon: ``I (x) (2A + c1 E1 E1^T) - 2 K(L+Gamma) (x) I +
    2 c2 K(L+Gamma)^2 K (x) I < 0`` (as a quadratic form: its symmetric part). It splits
    exactly into ``lmax(sym(2A) + c1 E1 E1^T) + lmax(-(KH + HK) + 2 c2 K H^2 K)`` with
    ``H = L + Gamma``; the second term is convex in ``K``, so its maximum over the box is at a
    vertex (:func:`coupling_lmax`). Jointly with (3.23) in the supported form and
    ``r1 + 1/c2 < r4``. Needs ``L + Gamma`` symmetric (undirected graph).

* Both: ``k_i(t) >= 0`` (3.15), the constraints stated with (3.16), ``alpha > 0`` (the bound
  (3.28) divides by it) and a trigger's dwell (never certified: the theorems do not cover a
  gated rule; the line says so rather than staying silent).

Every check is answered *certified* or *not certified* with its margin (positive when the
inequality holds, by how much). A failed search is reported, never forced to pass.
:func:`certificate` says whether every line of one reading holds.

What the theorems cover (docs/paper.md, "Switching and directed graphs"): they are proved
for a fixed undirected graph. On a directed graph the lines that involve the graph are
evaluated on ``L + Gamma`` as it is (the proof's algebra does not use its symmetry) but
answered *not covered*, never certified: no published result we know covers this law with its
observer on a directed graph. Under a switching schedule of undirected graphs
(:func:`check_schedule`) the Lyapunov function of Theorem 3 does not depend on the graph, so
the conditions are evaluated for each graph the run visits and certified jointly only if each
holds, with every robot holding its neighbours' true last broadcasts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from controllers.errors import BadValue, UnknownName
from controllers.graphs.graph import Graph
from controllers.graphs.schedule import Schedule
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains
from controllers.triggers import DynamicTrigger, Trigger

#: The two readings of the conditions (docs/theorems.md), and the one a certificate uses
#: unless the scenario's ``[check] reading`` says otherwise.
READINGS = ("printed", "proof")
DEFAULT_READING = "proof"

#: The most vertices of the gains' box the matrix reading enumerates (2^N for N gains that
#: vary); a larger team is refused rather than sampled.
MAX_VERTICES = 2**14


@dataclass(frozen=True)
class Check:
    """One condition: ``certified`` when it holds (``margin > 0``, and for the printed
    Theorem 1 lines also ``||H_i|| >= 1``); ``detail`` says what was found; ``reading`` is
    ``"printed"``, ``"proof"`` or ``""`` (a line both readings share).

    ``covered`` False: a line outside what the theorems cover (a directed graph): never
    certified, whatever its margin, and shown as *not covered*."""

    name: str
    certified: bool
    margin: float
    detail: str = ""
    reading: str = ""
    covered: bool = True

    def __post_init__(self):
        object.__setattr__(self, "certified", bool(self.certified) and bool(self.covered))
        object.__setattr__(self, "margin", float(self.margin))

    @property
    def label(self) -> str:
        """The name with its reading: ``[proof] Theorem 3 (3.23)``."""
        return f"[{self.reading}] {self.name}" if self.reading else self.name

    def line(self) -> str:
        tag = ("not covered  " if not self.covered else
               "certified    " if self.certified else "NOT certified")
        if not self.covered and not np.isfinite(self.margin):  # a line of scope, no margin
            return f"{tag}  {self.label}" + (f"  ({self.detail})" if self.detail else "")
        return f"{tag}  margin {self.margin:+.4g}  {self.label}" + (
            f"  ({self.detail})" if self.detail else ""
        )


def certificate(checks: list[Check], reading: str) -> tuple[bool, list[Check]]:
    """Whether every line of ``reading`` (and every shared line) is certified, and the lines
    that are not."""
    if reading not in READINGS:
        raise UnknownName(f"reading {reading!r} is not a reading of the conditions; valid: "
                          f"{', '.join(READINGS)}", name=reading, valid=READINGS)
    failed = [c for c in checks if c.reading in ("", reading) and not c.certified]
    return not failed, failed


def uncovered(checks: list[Check]) -> list[Check]:
    """The lines outside what the theorems cover (:attr:`Check.covered` False)."""
    return [c for c in checks if not c.covered]


def _lmax_sym(M: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1])


def u_matrix(system: LinearSystem, G1: np.ndarray, G2: np.ndarray) -> np.ndarray:
    """``U_i`` of Theorem 1 for one agent, (n1+m, n1+m)."""
    s = system
    return np.block([[s.A - G1 @ s.C, s.E1 - G1 @ s.E2], [-G2 @ s.C, -G2 @ s.E2]])


def h_matrix(system: LinearSystem, P: np.ndarray, H1: np.ndarray) -> np.ndarray:
    """``H_i = [[H_i1, (P_i C)^T], [P_i C, P_i E2]]`` of Theorem 1, (n1+m, n1+m)."""
    PC, PE2 = P @ system.C, P @ system.E2
    return np.block([[H1, PC.T], [PC, PE2]])


def theorem1_value(system, G1, G2, P, d: float, H1: np.ndarray) -> float:
    """The printed (3.8): ``lmax(H U + U^T H) + 2 d lmax(H^T H)`` for a given ``H_i1`` (no
    positivity check)."""
    H, U = h_matrix(system, P, H1), u_matrix(system, G1, G2)
    return _lmax_sym(H @ U + U.T @ H) + 2.0 * d * float(np.linalg.eigvalsh(H.T @ H)[-1])


def theorem1_supported_value(system, G1, G2, P, d: float, H1: np.ndarray) -> float:
    """The form of (3.8) that the step (3.13) supports: ``lmax(H U + U^T H) + 2 d ||H||``
    (``||H||`` the spectral norm), homogeneous of degree one in ``H``."""
    H, U = h_matrix(system, P, H1), u_matrix(system, G1, G2)
    return _lmax_sym(H @ U + U.T @ H) + 2.0 * d * float(np.linalg.norm(H, 2))


def _search_h1(system: LinearSystem, P, objective, restarts: int, seed: int):
    """Minimise ``objective(H1)`` over ``H_i1`` with ``H_i > 0``: ``(value, H1, reason)``,
    ``value = inf`` and ``reason`` saying why when no ``H_i > 0`` of the form exists."""
    n1 = system.n1
    PC, PE2 = P @ system.C, P @ system.E2
    if not np.allclose(PE2, PE2.T, atol=1e-10):
        return np.inf, None, "P_i E2 is not symmetric, so H_i cannot be"
    w = np.linalg.eigvalsh(0.5 * (PE2 + PE2.T))
    if w[0] <= 0:
        return np.inf, None, f"P_i E2 has eigenvalue {w[0]:.4g} <= 0, so H_i > 0 is impossible"
    base = PC.T @ np.linalg.solve(PE2, PC)  # H_i > 0  <=>  H_i1 - base > 0
    tril = np.tril_indices(n1)
    rng = np.random.default_rng(seed)

    def h1_of(p):
        Lm = np.zeros((n1, n1))
        Lm[tril] = p
        return base + Lm @ Lm.T + 1e-9 * np.eye(n1)

    scale = max(1.0, float(np.sqrt(np.trace(base) / n1)) if n1 else 1.0)
    best = (np.inf, None)
    for k in range(restarts):
        p0 = np.eye(n1)[tril] * scale * (0.1 * 4.0**k) + 0.01 * rng.normal(size=len(tril[0]))
        res = optimize.minimize(lambda p: objective(h1_of(p)), p0, method="Nelder-Mead",
                                options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 4000})
        if res.fun < best[0]:
            best = (float(res.fun), h1_of(res.x))
    return best[0], best[1], ""


def best_theorem1(system: LinearSystem, G1, G2, P, d: float, restarts: int = 6, seed: int = 0):
    """Search ``H_i1`` minimising the printed Theorem 1 expression subject to ``H_i > 0``.

    Returns ``(value, H1, reason)``: ``value`` the best left-hand side found (``inf`` when no
    ``H_i > 0`` of the required form exists), ``reason`` an empty string or why not.
    """
    return _search_h1(system, P, lambda H1: theorem1_value(system, G1, G2, P, d, H1),
                      restarts, seed)


def best_theorem1_supported(system: LinearSystem, G1, G2, P, d: float, normalised: bool,
                            restarts: int = 6, seed: int = 0):
    """Search ``H_i1`` for the supported form with ``P_i`` as given (``H_i > 0``).

    ``normalised``: minimise ``value / ||H||`` (scale-free: Theorem 1 on its own, whose sign
    no scaling of ``H`` changes); else minimise ``value`` itself (what (3.23) adds
    ``max(1/c1, 1/c2)`` to, with the scale of ``H`` fixed by ``P_i`` as in the proof's
    ``V_i``). Returns ``(value, H1, reason)`` like :func:`best_theorem1`, ``value`` the
    minimised quantity.
    """
    def objective(H1):
        v = theorem1_supported_value(system, G1, G2, P, d, H1)
        return v / float(np.linalg.norm(h_matrix(system, P, H1), 2)) if normalised else v

    return _search_h1(system, P, objective, restarts, seed)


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


def leader_note(A: np.ndarray, tol: float = 1e-9) -> str | None:
    """A note on the leader ``x0' = A x0`` when ``A`` (n1, n1) is not Hurwitz, else None.

    The theorems do not ask ``A`` to be Hurwitz, but (3.22) does in effect: with
    ``lmax(A + A^T) >= 0`` its left-hand side is positive for every ``c1, c2 > 0`` and gain,
    so Theorem 3 cannot certify such a scenario. The note says which case ``A`` is:
    marginally stable (eigenvalues on the imaginary axis, semisimple: the leader circles or
    stands, ``|x0|`` bounded and not decaying) or unstable.
    """
    A = np.asarray(A, dtype=float)
    ev = np.linalg.eigvals(A)
    top = float(ev.real.max())
    if top < -tol:
        return None
    shown = ", ".join(sorted({f"{z.real + 0.0:.4g}{z.imag + 0.0:+.4g}i"
                              for z in np.round(ev, 12)}))
    edge = ev[np.abs(ev.real) <= tol]
    semisimple = all(
        np.linalg.matrix_rank(A - z * np.eye(len(A)), tol=1e-9)
        == len(A) - int(np.sum(np.abs(ev - z) <= 1e-9)) for z in edge)
    kind = ("marginally stable: x0 neither decays nor grows (for A = omega J it circles), "
            "so the team never comes to rest" if top <= tol and semisimple else
            "unstable: x0 grows without bound")
    sym = _lmax_sym(2 * A)
    return (f"the leader's A is not Hurwitz (eigenvalues {shown}), so the leader is {kind}. "
            f"lmax(A + A^T) = {sym:.4g} >= 0 makes (3.22) fail for every c1, c2 > 0 and every "
            "coupling gain: Theorem 3 cannot certify this scenario, which says nothing against "
            "it (the conditions are sufficient, not necessary)"
            if sym >= 0 else
            f"the leader's A is not Hurwitz (eigenvalues {shown}), so the leader is {kind}")


def _committed(system: LinearSystem, G1, G2, P, d: float, H1: np.ndarray):
    """The supported Theorem 1 at a committed ``H_i1``: ``(rate value, value, reason)``."""
    H = h_matrix(system, P, H1)
    if not np.allclose(H, H.T, atol=1e-10):
        return np.inf, np.inf, "the committed H_i is not symmetric (P_i E2 is not)"
    low = float(np.linalg.eigvalsh(0.5 * (H + H.T))[0])
    if low <= 0:
        return np.inf, np.inf, f"the committed H_i has eigenvalue {low:.4g} <= 0"
    v = theorem1_supported_value(system, G1, G2, P, d, H1)
    return v / float(np.linalg.norm(H, 2)), v, ""


def _theorem1_checks(system: LinearSystem, gains: ObserverGains, d: float, h1=None,
                     printed_too: bool = True):
    """Theorem 1 per follower in both readings: the printed and the supported lines, and the
    worst value each reading's (3.23) adds ``max(1/c1, 1/c2)`` to, with whether every printed
    ``H_i`` has ``||H_i|| >= 1`` (where the printed step holds). ``h1`` (N, n1, n1): the
    committed ``H_i1`` the proof reading checks instead of searching."""
    printed, proof, f_printed, f_proof, unit = [], [], [], [], True
    for i in range(gains.n):
        G1, G2, P = gains.G1[i], gains.G2[i], gains.P[i]
        name = f"Theorem 1 (3.8), follower {i + 1}"
        if printed_too:
            val, H1, why = best_theorem1(system, G1, G2, P, d)
        else:  # the proof reading alone: no printed search, only why no H_i > 0 exists
            why = _search_h1(system, P, None, 0, 0)[2]
        if not printed_too:
            f_printed.append(np.inf if why else np.nan)
        elif why:
            printed.append(Check(name, False, -val, why, "printed"))
            f_printed.append(val)
        else:
            norm = float(np.linalg.norm(h_matrix(system, P, H1), 2))
            unit = unit and norm >= 1.0
            detail = f"best H_i1 = {np.array2string(H1, precision=4)}, ||H_i|| = {norm:.4g}"
            if val < 0 and norm < 1.0:
                detail += ("; holds as printed, but with ||H_i|| < 1 the step (3.13) does not "
                           "give it (2 d ||H||^2 < 2 d ||H||): not a certificate")
            printed.append(Check(name, val < 0 and norm >= 1.0, -val, detail, "printed"))
            f_printed.append(val)
        if h1 is not None:
            rate, v, why = _committed(system, G1, G2, P, d, np.asarray(h1[i], dtype=float))
            where = f"at the committed H_i1 = {np.array2string(np.asarray(h1[i]), precision=4)}"
        elif why:
            rate = v = np.inf
        else:
            rate, H1s, _ = best_theorem1_supported(system, G1, G2, P, d, normalised=True)
            v = best_theorem1_supported(system, G1, G2, P, d, normalised=False)[0]
            where = f"at H_i1 = {np.array2string(H1s, precision=4)} (searched)"
        proof.append(Check(
            f"{name}, supported form", rate < 0, -rate,
            why or ("lmax(HU + U^T H) + 2 d ||H|| < 0; margin: the decay rate -(...)/||H|| "
                    f"[1/s], free of H's scale; {where}"), "proof"))
        f_proof.append(v)
    return printed, proof, max(f_printed), max(f_proof), unit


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


def _printed_theorem3(system, hmat, kbar, f_printed, unit, trigger) -> list[Check]:
    """(3.22), (3.23) as printed, each alone and jointly."""
    hnorm = float(np.linalg.norm(hmat, 2))
    E1E1 = system.E1 @ system.E1.T
    dyn = isinstance(trigger, DynamicTrigger)

    def margins(logc):
        c1, c2 = np.exp(logc)
        m1 = -(_lmax_sym(2 * system.A + c1 * E1E1) + 2 * kbar * hnorm * (1 + c2 * kbar * hnorm))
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
    alone22 = -(_lmax_sym(2 * system.A) + 2 * kbar * hnorm)
    out.append(Check("Theorem 3 (3.22)", alone22 > 0, alone22,
                     f"on its own, sup over c1, c2 > 0 (c1, c2 -> 0); kbar = {kbar:.4g}, "
                     f"|L+Gamma| = {hnorm:.4g}", "printed"))
    out.append(Check("Theorem 3 (3.23)", -f_printed > 0 and unit, -f_printed,
                     "on its own, sup over c1, c2 > 0 (c1, c2 -> infinity): minus the worst "
                     "printed Theorem 1 value" + why_not, "printed"))
    both = "(3.22), (3.23)" + (" and r1 + 1/c2 < r4" if dyn else "")
    return out + _joint(margins, f_printed, both, trigger, "printed", unit, why_not)


def _proof_theorem3(system, hmat, box, f_proof, trigger) -> list[Check]:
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


#: Why a directed graph is answered *not covered* (docs/paper.md, "Switching and directed
#: graphs").
DIRECTED_NOTE = (
    "not covered: Theorems 3 and 4 are proved for undirected graphs, and no published result "
    "we know covers this law with its adaptive observer on a directed graph (the directed and "
    "switching results of Garcia, Cao, Wang, Casbeer, arXiv:1502.03500; Nowzari, Cortes, "
    "arXiv:1407.7921; Berneburg, Nowzari, arXiv:1903.04734 treat other laws); the Theorem 3 "
    "lines are evaluated on L + Gamma as it is, with (L + Gamma)(L + Gamma)^T in (3.27), as "
    "information only")


def _graph_lines(system, graph: Graph, coupling: CouplingGains, t_end: float, trigger,
                 f_printed, unit, f_proof, label: str = "",
                 printed_too: bool = True) -> tuple[list, list]:
    """Theorem 3's lines for one graph, printed (when ``printed_too``) and proof reading; on a
    directed graph every one is *not covered*; ``label`` is appended to each name (which graph
    of a schedule)."""
    hmat = graph.h_matrix
    printed = (_printed_theorem3(system, hmat, coupling.bound(t_end), f_printed, unit, trigger)
               if printed_too else [])
    proof = _proof_theorem3(system, hmat, coupling.ranges(t_end), f_proof, trigger)

    def mark(c: Check) -> Check:
        name = f"{c.name}{label}"
        if not graph.directed:
            return Check(name, c.certified, c.margin, c.detail, c.reading)
        held = "holds" if c.margin > 0 else "fails"
        return Check(name, False, c.margin, f"{c.detail}; the inequality {held} as evaluated",
                     c.reading, covered=False)

    return [mark(c) for c in printed], [mark(c) for c in proof]


def _shared_lines(trigger) -> list[Check]:
    """The trigger's constraints, alpha > 0 and the dwell line (graph-free)."""
    checks = []
    if isinstance(trigger, DynamicTrigger):
        for text, holds, margin in trigger.constraints():
            checks.append(Check(f"constraint under (3.16): {text}", bool(holds), float(margin)))
        a, forcing = trigger.alpha, trigger.r2 - trigger.r3
        checks.append(Check(
            "alpha > 0: the bound (3.28) is finite", a > 0 or forcing <= 0,
            a if forcing > 0 else np.inf,
            f"(3.27) leaves (r2 - r3) e^(-alpha t) = {forcing:.4g} e^(-{a:g} t), and (3.28) "
            "integrates it to (r2 - r3) / alpha"))
    if trigger is not None and trigger.dwell > 0:
        # the theorems use |eps_i| kept below the rule's threshold at all times; a dwell lets
        # it exceed the threshold for up to `dwell` seconds, so no verdict above covers it
        checks.append(Check(
            "dwell (minimum inter-event time)", False, -trigger.dwell,
            f"dwell = {trigger.dwell:g} s gates the rule: outside Theorems 3-4, which keep "
            f"|eps_i| under the threshold at all times; it does exclude Zeno behaviour "
            f"(at most one broadcast per agent per {trigger.dwell:g} s)"))
    return checks


def _first_lines(system, gains, coupling, d, t_end, h1, printed_too: bool = True):
    """The sign line of the gains and Theorem 1's lines (``printed_too``: with the printed
    reading's searches)."""
    kmin = coupling.min_value(t_end)
    first = Check("k_i(t) >= 0 on [0, T] (3.15)", kmin >= 0, kmin, f"min k_i(t) = {kmin:.4g}")
    return first, _theorem1_checks(system, gains, d, h1, printed_too=printed_too)


def check_all(
    system: LinearSystem,
    graph: Graph,
    gains: ObserverGains,
    coupling: CouplingGains,
    d: float,
    t_end: float,
    trigger: Trigger | None = None,
    h1: np.ndarray | None = None,
    only: str | None = None,
) -> list[Check]:
    """Every condition of the paper for a scenario, in both readings (module docstring).

    Args:
        d: bound on ``||D_i||`` (Assumption 1), e.g. ``max_i ||D_i||_2`` of the true D.
        t_end: horizon over which ``kbar = max |k_i(t)|``, ``min k_i(t)`` and the box of
            the gains are taken [s].
        trigger: the dynamic trigger whose constraints are checked (others have none); any
            trigger with a dwell adds the uncertified dwell line.
        h1: (N, n1, n1) committed ``H_i1`` (``[check] H1``, what ``detc design`` prints):
            the proof reading evaluates these instead of searching.
        only: ``"proof"`` to evaluate the proof reading's lines (and the shared ones) alone,
            without the printed reading's searches; None: both.

    On a directed graph the Theorem 3 lines are *not covered* and a last line says why.
    """
    if only not in (None, "proof"):
        raise BadValue(f"only must be None or 'proof', got {only!r}")
    printed_too = only is None
    first, (printed1, proof1, f_printed, f_proof, unit) = _first_lines(
        system, gains, coupling, d, t_end, h1, printed_too)
    printed3, proof3 = _graph_lines(system, graph, coupling, t_end, trigger, f_printed, unit,
                                    f_proof, printed_too=printed_too)
    checks = [first, *printed1, *printed3, *proof1, *proof3, *_shared_lines(trigger)]
    if graph.directed:
        checks.append(Check("the graph is directed", False, -np.inf, DIRECTED_NOTE,
                            covered=False))
    return checks


def check_schedule(
    system: LinearSystem,
    schedule: Schedule,
    gains: ObserverGains,
    coupling: CouplingGains,
    d: float,
    t_end: float,
    trigger: Trigger | None = None,
    h1: np.ndarray | None = None,
) -> list[Check]:
    """The conditions under a switching schedule (arguments as :func:`check_all`).

    Theorem 1 is graph-free: its lines once. Theorem 3's lines for each graph the run on
    ``[0, t_end]`` visits (named ``graph k, t = a..b s``), and per reading one line
    "Theorem 3 under the schedule" certified only if every graph's joint line is. The
    argument (docs/paper.md, "Switching and directed graphs"): ``V1`` of (3.24) does not
    depend on the graph and is continuous at a switch, so the bound of (3.27) on each interval
    integrates to (3.28) across switches, where every robot holds its neighbours' true last
    broadcasts (the ideal channel). A directed graph in the schedule is *not covered*.
    """
    first, (printed1, proof1, f_printed, f_proof, unit) = _first_lines(
        system, gains, coupling, d, t_end, h1)
    facts = schedule.facts(t_end)
    ends = [*schedule.times[1:], t_end]
    printed, proof, directed = [], [], False
    for k in facts["visited"]:
        g = schedule.graphs[k]
        t0, t1 = schedule.times[k], min(ends[k], t_end)
        lost = g.unreachable
        label = f", graph {k} (t = {t0:g}..{t1:g} s" + (
            f"; followers {lost} out of the leader's reach: (3.27) can hold only through A's "
            "own decay)" if lost else ")")
        p3, q3 = _graph_lines(system, g, coupling, t_end, trigger, f_printed, unit, f_proof,
                              label)
        printed += p3
        proof += q3
        directed = directed or g.directed
    checks = [first, *printed1, *printed, *_schedule_line(printed, "printed", directed),
              *proof1, *proof, *_schedule_line(proof, "proof", directed),
              *_shared_lines(trigger)]
    if directed:
        checks.append(Check("a graph of the schedule is directed", False, -np.inf,
                            DIRECTED_NOTE, covered=False))
    return checks


def _schedule_line(lines: list[Check], reading: str, directed: bool) -> list[Check]:
    """"Theorem 3 under the schedule": every visited graph's joint line holds."""
    joint = [c for c in lines if c.name.startswith("Theorem 3, jointly")]
    margin = min(c.margin for c in joint)
    holds = all(c.margin > 0 and (c.certified or not c.covered) for c in joint)
    return [Check("Theorem 3 under the schedule, every graph jointly", holds and not directed,
                  margin, f"{len(joint)} graphs; V1 of (3.24) does not depend on the graph: "
                  "the bound of each interval integrates to (3.28) across the switches, every "
                  "robot holding its neighbours' true last broadcasts", reading,
                  covered=not directed)]


def schedule_facts(schedule: Schedule, t_end: float) -> list[str]:
    """The facts of the graphs a run on ``[0, t_end]`` [s] visits, one sentence each."""
    f = schedule.facts(t_end)
    sw = ", ".join(f"{t:g}" for t in f["switches"]) or "none"
    out = [f"{len(f['visited'])} graphs over [0, {t_end:g}] s, switches at {sw} s",
           "shortest time between switches: " + (
               f"{f['shortest_between_switches']:g} s" if f["switches"] else "no switch"),
           f"share of time with a spanning tree rooted at the leader: "
           f"{100 * f['rooted_share']:.4g} %"]
    out += [f"from {a:g} to {b:g} s the leader does not reach followers {lost}"
            for a, b, lost in f["unrooted"]]
    if f["directed"]:
        out.append("a visited graph is directed: not covered")
    return out
