"""``detc design``: observer gains and ``H_i`` that certify the proof reading, by an SDP.

docs/theorems.md, "The design step", derives it. In short, for identical followers:

1. ``c1 = c2 = c``: the largest ``c`` at which the matrix of (3.27)'s first line keeps the
   margin ``margin`` at every vertex of the gains' box (bisection: its value grows with
   ``c``), and ``r1 + 1/c < r4`` keeps it too. Nothing an observer does changes this step.
2. The observer: with ``Y = H G`` (``G = [G_i1; G_i2]``), ``U = Aaug - G [C E2]`` with
   ``Aaug = [[A, E1], [0, 0]]``, the supported (3.23) at ``||H|| <= t``,
   ``H Aaug + Aaug^T H - Y [C E2] - [C E2]^T Y^T + (2 d t + 1/c + margin) I <= 0``,
   is linear in ``(H1, P, Y, t)``, with ``H = [[H1, (P C)^T], [P C, P E2]]``, ``P E2``
   symmetric, ``I <= H`` (the scale fixed from below) and ``t <= hmax`` (from above: the
   scale of ``H`` is the scale of ``P``, the adaptation gain, and it enters (3.28)'s
   ``V(0)``). The objective is the smallest ``||Y||_F``: the gentlest observer that does it.

The solver is cvxpy with Clarabel (the optional extra ``design``), with fixed settings; its
answer is rounded to :data:`DIGITS` significant digits and then checked with numpy alone
(:mod:`controllers.theorems.conditions`), so what is printed is what is certified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import BadValue, ConfigError
from controllers.model.system import LinearSystem
from controllers.theorems.theorem1 import theorem1_supported_value
from controllers.theorems.theorem3 import coupling_lmax

#: Clarabel's settings, fixed so that a design is the same on every run.
SOLVER_SETTINGS = {"max_iter": 400, "tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9,
                   "tol_feas": 1e-9, "tol_ktratio": 1e-7, "verbose": False}
#: Significant digits of the printed gains (the check is made on the rounded values).
DIGITS = 8


class DesignFailed(ConfigError):
    """No design meets the conditions; the message names the condition and the best
    margin found."""


@dataclass(frozen=True)
class DesignProblem:
    """What the design needs from a scenario."""

    name: str
    system: LinearSystem
    hmat: np.ndarray
    box: np.ndarray  # (N, 2) the gains' ranges
    d: float
    r1: float | None
    r4: float | None
    plant: str  # "linear" or "robots"
    sensors: str  # "default" or "imu"
    gain: float | None = None  # the constant k that replaced the scenario's gains


@dataclass(frozen=True)
class Design:
    """A design and its margins, computed with numpy from the rounded gains."""

    problem: DesignProblem
    c1: float
    c2: float
    G1: np.ndarray
    G2: np.ndarray
    P: np.ndarray
    H1: np.ndarray
    margins: dict  # condition -> margin


def _round(a: np.ndarray) -> np.ndarray:
    """``a`` to :data:`DIGITS` significant digits, entries below ``1e-12 max|a|`` zeroed
    (the solver's round-off in entries that are zero)."""
    a = np.asarray(a, dtype=float)
    top = float(np.abs(a).max()) if a.size else 0.0
    return np.array([0.0 if abs(v) <= 1e-12 * top else float(f"{v:.{DIGITS}g}")
                     for v in a.ravel()]).reshape(a.shape)


def matrix_margin(problem: DesignProblem, c1: float, c2: float) -> float:
    """``-max over the box of lmax`` of (3.27)'s first-line matrix at ``(c1, c2)``."""
    s = problem.system
    S = s.A + s.A.T + c1 * (s.E1 @ s.E1.T)
    return -(float(np.linalg.eigvalsh(S)[-1]) + coupling_lmax(problem.hmat, problem.box, c2)[0])


def _largest(ok, lo: float = -30.0, hi: float = 30.0) -> float:
    """The largest ``c = e^x`` with ``ok(c)``, for ``ok`` true below a threshold (bisection
    on ``x = log c``; ``ok(e^lo)`` is assumed)."""
    if ok(math.exp(hi)):
        return math.exp(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(math.exp(mid)) else (lo, mid)
        if hi - lo < 1e-10:
            break
    return math.exp(lo)


def choose_c(problem: DesignProblem, margin: float) -> tuple[float, float]:
    """``(c1, c2)`` with the matrix margin and ``r4 - r1 - 1/c2`` both at least ``margin``
    and ``min(c1, c2)`` largest (what (3.23) asks of the observer is ``max(1/c1, 1/c2)``):
    ``c1 = c2`` where the trigger allows it, else the smallest ``c2`` the trigger allows and
    the largest ``c1`` beside it (the matrix's value grows with each).

    Raises:
        DesignFailed: the matrix of (3.27) cannot keep ``margin`` even as ``c1, c2 -> 0``
            (the coupling gains or ``A`` rule it out), or not at the ``c2`` the trigger
            needs.
    """
    best0 = matrix_margin(problem, 0.0, 0.0)
    if best0 < margin:
        raise DesignFailed(
            f"Theorem 3 (3.27) matrix: margin {best0:+.4g} at c1, c2 -> 0, below the asked "
            f"{margin:g}; no observer helps (lower or equalise the coupling gains, or make A "
            "more stable)")
    c = _largest(lambda c: matrix_margin(problem, c, c) >= margin)
    if problem.r1 is None or problem.r4 - problem.r1 - 1.0 / c >= margin:
        return c, c
    room = problem.r4 - problem.r1 - margin
    if room <= 0:
        raise DesignFailed(f"constraint under (3.16) r1 + 1/c2 < r4: r4 - r1 = "
                           f"{problem.r4 - problem.r1:.4g} leaves no room for the margin "
                           f"{margin:g}")
    c2 = 1.0 / room
    at = matrix_margin(problem, 0.0, c2)
    if at < margin:
        raise DesignFailed(
            f"Theorem 3 (3.27) matrix and r1 + 1/c2 < r4: the trigger needs c2 >= {c2:.4g}, "
            f"where the matrix margin is {at:+.4g} < {margin:g} even as c1 -> 0; raise "
            "r4 - r1 or lower the coupling gains")
    return _largest(lambda c1: matrix_margin(problem, c1, c2) >= margin), c2


def observer_sdp(system: LinearSystem, d: float, mu: float, hmax: float):
    """The SDP of step 2: ``(G1, G2, P, H1)`` unrounded, or :class:`DesignFailed`."""
    import cvxpy as cp  # the optional extra `design`

    n1, n2, m = system.n1, system.n2, system.m
    C, E2 = system.C, system.E2
    nz = n1 + m
    Aaug = np.block([[system.A, system.E1], [np.zeros((m, n1)), np.zeros((m, m))]])
    Caug = np.hstack([C, E2])
    H1 = cp.Variable((n1, n1), symmetric=True)
    P = cp.Variable((m, n2))
    Y = cp.Variable((nz, n2))
    t = cp.Variable()
    PC, PE2 = P @ C, P @ E2
    H = cp.bmat([[H1, PC.T], [PC, PE2]])
    Hs = 0.5 * (H + H.T)
    lyap = Hs @ Aaug + Aaug.T @ Hs - Y @ Caug - Caug.T @ Y.T
    eye = np.eye(nz)
    cons = [PE2 == PE2.T, Hs >> eye, Hs << t * eye, t <= hmax,
            0.5 * (lyap + lyap.T) + (2 * d * t + mu) * eye << 0]
    prob = cp.Problem(cp.Minimize(cp.norm(Y, "fro")), cons)
    try:
        prob.solve(solver=cp.CLARABEL, **SOLVER_SETTINGS)
    except cp.error.SolverError as exc:
        raise DesignFailed(f"the observer SDP failed in the solver: {exc}") from None
    if prob.status not in ("optimal", "optimal_inaccurate") or Y.value is None:
        raise DesignFailed(
            f"observer: no H_i with I <= H_i <= {hmax:g} I (P_i E2 >= I, so E2 needs full "
            f"column rank) meets the supported (3.23) with max(1/c1, 1/c2) = {mu:.4g} "
            f"(solver status {prob.status}); raise --hmax, or give the sensors that see "
            "the disturbance (robots: --sensors imu)")
    Hv = 0.5 * (H.value + H.value.T)
    G = np.linalg.solve(Hv, Y.value)
    return G[:n1], G[n1:], P.value, H1.value


def design(problem: DesignProblem, margin: float = 0.05, hmax: float = 100.0) -> Design:
    """Steps 1 and 2 (module docstring), then the numpy check of the rounded gains.

    Raises:
        BadValue: ``margin`` or ``hmax`` not positive and finite.
        DesignFailed: a condition cannot be met (the message names it).
    """
    for name, v in (("margin", margin), ("hmax", hmax)):
        if not (math.isfinite(v) and v > 0):
            raise BadValue(f"--{name} must be finite and > 0, got {v}")
    c1, c2 = choose_c(problem, margin)
    mu = max(1.0 / c1, 1.0 / c2)
    G1, G2, P, H1 = (_round(a) for a in observer_sdp(problem.system, problem.d,
                                                      mu + margin, hmax))
    H1 = _round(0.5 * (H1 + H1.T))
    s = problem.system
    value = theorem1_supported_value(s, G1, G2, P, problem.d, H1)
    H = np.block([[H1, (P @ s.C).T], [P @ s.C, P @ s.E2]])
    margins = {
        "Theorem 1 (3.8), supported form (decay rate, 1/s)": -value / np.linalg.norm(H, 2),
        "Theorem 3 (3.27) matrix": matrix_margin(problem, c1, c2),
        "Theorem 3 (3.23), supported form": -(value + mu),
        "H_i > 0 (lmin)": float(np.linalg.eigvalsh(0.5 * (H + H.T))[0]),
        "P_i E2 symmetric (-asymmetry)": -float(np.abs(P @ s.E2 - (P @ s.E2).T).max()),
    }
    if problem.r1 is not None:
        margins["constraint under (3.16): r1 + 1/c2 < r4"] = problem.r4 - problem.r1 - 1 / c2
    bad = [k for k, v in margins.items() if not v > 0 and not k.startswith("P_i E2")]
    if bad or margins["P_i E2 symmetric (-asymmetry)"] < -1e-6:
        raise DesignFailed("the rounded design fails its numpy check: " + "; ".join(
            f"{k} {margins[k]:+.4g}" for k in bad or ["P_i E2 symmetric (-asymmetry)"]))
    return Design(problem, c1, c2, G1, G2, P, H1, margins)


def problem_of(scenario: str, sensors: str = "default", gain: float | None = None,
               d: float | None = None) -> DesignProblem:
    """The design problem of a scenario (a name or a TOML path).

    Args:
        sensors: ``"default"`` (the scenario's own ``C, E2``) or, for robot scenarios,
            ``"imu"``: :func:`models.paper_form.imu_matrices` with the observer's nominal
            frequency ``w0``.
        gain: one constant coupling gain ``k`` for every follower instead of the scenario's.
        d: the bound on ``||D_i||``; default: linear, ``max_i ||D_i||``; robots,
            ``||D||`` of the push's frequency in the chosen coordinates (and at least the
            nominal ``||D0||``).
    """
    import scenarios
    from controllers.model.gains import CouplingGains
    from scenarios.check_table import check_reading

    data = scenarios.load(scenario)
    check_reading(data)
    plant = scenarios.plant_of(data)
    if sensors not in ("default", "imu"):
        raise BadValue(f"--sensors must be default or imu, got {sensors!r}")
    if plant == "linear":
        from scenarios.linear import parse

        sc = parse(data)
        if sensors == "imu":
            raise BadValue("--sensors imu is for robot scenarios; a linear scenario's "
                           "[system] gives its C and E2")
        system, t_end = sc.system, sc.run.t_end
        d_default = max(float(np.linalg.norm(D, 2)) for D in sc.D)
        trig = sc.trigger("dynamic")
    else:
        from models.paper_form import imu_exosystem, imu_matrices
        from scenarios.robots import PUSH, parse

        sc = parse(data)
        t_end = sc.seconds
        w0 = float(sc.Dhat0[0][0, 2])
        freq = data.get("push", {}).get("frequency", PUSH.default("frequency"))
        w = float(np.max(np.atleast_1d(np.asarray(freq, dtype=float))))
        if sensors == "imu":
            system = imu_matrices(sc.system.A, w0)
            d_default = max(float(np.linalg.norm(imu_exosystem(w, w0), 2)), w0)
        else:
            system = sc.system
            d_default = max(w, w0)
        trig = sc.trigger("dynamic") if "dynamic" in sc.triggers else None
    if sc.graph.directed or getattr(sc, "schedule", None) is not None:
        what = "a switching schedule" if getattr(sc, "schedule", None) else "a directed graph"
        raise BadValue(f"scenario {data.get('name')!r} has {what}: the design certifies the "
                       "paper's conditions for one undirected graph (a directed graph is not "
                       "covered; a design for every graph of a schedule at once is not "
                       "implemented: `detc check` evaluates each graph)")
    coupling = sc.coupling if gain is None else CouplingGains([float(gain)] * sc.graph.n)
    dd = d_default if d is None else float(d)
    if not (math.isfinite(dd) and dd >= 0):
        raise BadValue(f"--d must be finite and >= 0, got {d}")
    return DesignProblem(str(data.get("name", scenario)), system, sc.graph.h_matrix,
                         coupling.ranges(t_end), dd,
                         None if trig is None else float(trig.r1),
                         None if trig is None else float(trig.r4), plant, sensors,
                         None if gain is None else float(gain))


def _num(v: float) -> str:
    """A TOML float with :data:`DIGITS` significant digits (always a float: ``1.0``)."""
    text = f"{float(v):.{DIGITS}g}"
    return text if any(ch in text for ch in ".en") else text + ".0"


def _toml_matrix(a: np.ndarray) -> str:
    a = np.atleast_2d(a)
    if a.shape == (1, 1):
        return _num(a[0, 0])
    return "[" + ", ".join("[" + ", ".join(_num(v) for v in row) + "]" for row in a) + "]"


def design_toml(des: Design) -> str:
    """The design as TOML to paste into a preset, its margins as comments."""
    p = des.problem
    lines = [f"# detc design {p.name}" + (" --sensors imu" if p.sensors == "imu" else "")
             + (f" --gain {p.gain:g}" if p.gain is not None else "")
             + f": d = {p.d:.6g}, c1 = {des.c1:.6g}, c2 = {des.c2:.6g}; margins (numpy, "
             "rounded gains):"]
    lines += [f"#   {k}: {v:+.6g}" for k, v in des.margins.items()]
    if p.plant == "robots":
        lines.append("# the robot reader takes these keys with [observer] output = \"imu\" "
                     "(scenarios/certified.toml)")
    if p.sensors == "imu":
        lines.append("# output map y = [x; v - u; a - A v - u'], d = (f, f'/w0): "
                     "models.paper_form.imu_matrices")
    lines += ["[observer]", f"G1 = {_toml_matrix(des.G1)}", f"G2 = {_toml_matrix(des.G2)}",
              f"P = {_toml_matrix(des.P)}", ""]
    if p.gain is not None:
        lines += ["[coupling]", f"k = {_num(p.gain)}", ""]
    lines += ["[check]", 'reading = "proof"', f"H1 = {_toml_matrix(des.H1)}"]
    return "\n".join(lines) + "\n"
