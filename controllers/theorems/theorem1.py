"""Theorem 1 (3.8): the observer's condition per follower, in the printed form and the form
the proof's step (3.13) supports (docs/theorems.md, "Theorem 1"; the module docstring of
:mod:`controllers.theorems.conditions` gives both in short)."""

from __future__ import annotations

import numpy as np
from scipy import optimize

from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains
from controllers.theorems.checks import Check, lmax_sym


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
    return lmax_sym(H @ U + U.T @ H) + 2.0 * d * float(np.linalg.eigvalsh(H.T @ H)[-1])


def theorem1_supported_value(system, G1, G2, P, d: float, H1: np.ndarray) -> float:
    """The form of (3.8) that the step (3.13) supports: ``lmax(H U + U^T H) + 2 d ||H||``
    (``||H||`` the spectral norm), homogeneous of degree one in ``H``."""
    H, U = h_matrix(system, P, H1), u_matrix(system, G1, G2)
    return lmax_sym(H @ U + U.T @ H) + 2.0 * d * float(np.linalg.norm(H, 2))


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


def theorem1_checks(system: LinearSystem, gains: ObserverGains, d: float, h1=None,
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
