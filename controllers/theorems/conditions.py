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

import numpy as np

from controllers.errors import BadValue
from controllers.graphs.graph import Graph
from controllers.graphs.schedule import Schedule
from controllers.model.gains import CouplingGains
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import ObserverGains
from controllers.theorems.checks import Check, lmax_sym
from controllers.theorems.theorem1 import theorem1_checks
from controllers.theorems.theorem3 import printed_theorem3_checks, proof_theorem3_checks
from controllers.triggers import DynamicTrigger, Trigger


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
    sym = lmax_sym(2 * A)
    return (f"the leader's A is not Hurwitz (eigenvalues {shown}), so the leader is {kind}. "
            f"lmax(A + A^T) = {sym:.4g} >= 0 makes (3.22) fail for every c1, c2 > 0 and every "
            "coupling gain: Theorem 3 cannot certify this scenario, which says nothing against "
            "it (the conditions are sufficient, not necessary)"
            if sym >= 0 else
            f"the leader's A is not Hurwitz (eigenvalues {shown}), so the leader is {kind}")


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
    printed = (printed_theorem3_checks(system, hmat, coupling.bound(t_end), f_printed, unit,
                                       trigger)
               if printed_too else [])
    proof = proof_theorem3_checks(system, hmat, coupling.ranges(t_end), f_proof, trigger)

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
    return first, theorem1_checks(system, gains, d, h1, printed_too=printed_too)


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
