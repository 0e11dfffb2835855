"""The linear plant's continuous loop simulated with exact event location (the fast path).

Between two broadcasts the whole loop (true plant, leader, observers, trigger states) is an
ODE (:class:`~controllers.sim.flat_loop.FlatLoop`); a broadcast is the first zero of some agent's
trigger margin. :func:`simulate` steps an adaptive solver from :mod:`scipy.integrate` by
hand; after every step the margins are probed on the step's dense output, the first crossing
is located with Brent's method (``xtol`` 1e-10 s), the firing agents publish their estimates
(under the model and closed holds the held values are state, so the margins see them move
between events),
and a new solver starts from the event (the right-hand side jumps there), through scipy's
public constructor only. Under a switching schedule (:class:`controllers.graphs.schedule.Schedule`)
each solver is bounded by the next switch time, so no step crosses one: the run integrates
up to the switch, puts the next graph in force, lets every agent whose margin is not positive
under it broadcast there, and restarts.

The default solver is ``Radau`` (implicit, L-stable): the paper example is stiff because the
adaptive law's gain grows with ``|dhat|^2`` while the disturbances grow like ``exp(0.8 t)``
(docs/paper.md, reading 5). The plain reference is
:func:`controllers.sim.reference.simulate_reference` (a fixed graph) and, under a schedule,
``simulate_switching_reference`` in tests/reference_impl.py.

A run stops with :class:`~controllers.errors.SimulationDiverged`, naming the time and the
agent, when the state becomes non-finite or the solver fails; the exception's ``partial``
attribute holds the trajectory computed so far.
"""

from __future__ import annotations

import time as _time

import numpy as np
from scipy import integrate, optimize

from controllers.errors import UnknownName
from controllers.sim.continuous import ContinuousLoop, Trajectory
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.recorder import Recorder, constant
from controllers.triggers import Trigger

SOLVERS = {"Radau": integrate.Radau, "DOP853": integrate.DOP853, "RK45": integrate.RK45,
           "BDF": integrate.BDF, "LSODA": integrate.LSODA}


def simulate(
    loop: ContinuousLoop,
    trigger: Trigger,
    t_end: float,
    dt_out: float = 1e-3,
    method: str = "Radau",
    rtol: float = 1e-9,
    atol: float = 1e-11,
    probes: int = 3,
) -> Trajectory:
    """Simulate the closed loop on ``[0, t_end]`` [s] with events located by root finding.

    Args:
        loop: the plant, observers, graph and gains.
        trigger: the rule; the events it fires go into the returned trajectory.
        t_end: final time, a multiple of ``dt_out`` [s].
        dt_out: output sampling step [s].
        method: one of ``SOLVERS``.
        rtol, atol: solver tolerances.
        probes: interior points of each step where the margins are probed, so that a margin
            that dips below zero and recovers within one step is not missed.

    Returns:
        The sampled :class:`Trajectory`; ``stats`` holds steps, right-hand-side evaluations,
        restarts and wall time.
    """
    if method not in SOLVERS:
        raise UnknownName(f"unknown method {method!r}; valid: {', '.join(SOLVERS)}")
    wall = _time.perf_counter()
    lp = FlatLoop(loop, trigger)
    rec = Recorder(loop.n, t_end, dt_out)
    last = np.zeros(loop.n)
    y = lp.initial()
    t = 0.0
    steps = restarts = 0
    nfev = 0
    cls = SOLVERS[method]
    frac = np.linspace(0.0, 1.0, probes + 2)[1:]
    solver = None
    kw = {"jac": lp.jac} if method in ("Radau", "BDF", "LSODA") else {}
    # the law's graph switches at these times (a schedule): each is the end of a segment the
    # solver may not step across; the last segment ends at t_end
    bounds = [*(() if loop.schedule is None else loop.schedule.switches_before(t_end)), t_end]
    switches = 0
    while True:
        # a new solver from every event and every switch, through scipy's public API. The
        # right-hand side jumps there, so the old step history says nothing about the new one:
        # the solver picks its first step from the new f by its own rule. (Measured against
        # rtol 1e-12 runs, seeds 1, 2, 3, 5, 7: the same event-time and state errors as reusing
        # the last step or continuing the old solver in place, all within noise of the
        # tolerance.)
        if solver is not None:
            nfev += solver.nfev
        t_bound = bounds[lp.segment]
        at_switch = t_bound < t_end  # the segment ends at a switch, not at t_end
        solver = cls(lp.rhs, t, y, t_bound, rtol=rtol, atol=atol, **kw)
        event = False
        while solver.status == "running":
            try:
                message = solver.step()
            except ValueError as exc:  # e.g. Radau's LU solve meeting a non-finite iterate
                if "inf" not in str(exc) and "nan" not in str(exc).lower():
                    raise
                solver.status, message = "failed", f"{exc}"
            steps += 1
            if solver.status == "failed":
                rec.check_finite(lp, solver.t, solver.y)
                k = int(np.argmax(np.abs(solver.y)))  # the state that blew up, most likely
                what, agent = lp.layout.owner(k)
                raise rec.diverged(
                    lp, f"the solver {method} failed at t = {solver.t:.6g} s: {message} "
                    f"(largest state: {what}, |value| = {abs(solver.y[k]):.3g})",
                    solver.t, agent)
            rec.check_finite(lp, solver.t, solver.y)
            t_old, t_new = solver.t_old, solver.t
            sol = solver.dense_output()
            if not lp.continuous:
                ts = t_old + frac * (t_new - t_old)
                g = lp.margins_many(ts, sol(ts), last)
                crossed = np.any(g <= 0.0, axis=0)
                if crossed.any():
                    t_star, fire = _locate(lp, sol, t_old, ts, g, crossed, last)
                    rec.take(lp, t_star, sol, inclusive=False)
                    y = lp.broadcast(sol(t_star), fire)
                    last = np.where(fire, t_star, last)
                    for i in np.flatnonzero(fire):
                        rec.events[i].append(float(t_star))
                    rec.take(lp, t_star, constant(y))
                    t = t_star
                    event = True
                    restarts += 1
                    break
            # a grid time at a switch is recorded after the switch (and its broadcasts)
            rec.take(lp, t_new, sol, inclusive=not (at_switch and t_new >= t_bound))
        if event and t < t_bound:
            continue
        if not event:
            t, y = t_bound, solver.y
        if not at_switch:
            break
        # the switch: the next graph is in force from t_bound on; an agent whose margin is
        # not positive under it broadcasts at once (the margins that read z jump)
        lp.use_graph(lp.segment + 1)
        switches += 1
        if not lp.continuous:
            fire = lp.margins(t, y, last) <= 0.0
            if fire.any():
                y = lp.broadcast(y, fire)
                last = np.where(fire, t, last)
                for i in np.flatnonzero(fire):
                    rec.events[i].append(float(t))
        rec.take(lp, t, constant(y))
    nfev += solver.nfev
    if rec.next < len(rec.grid):  # the last grid point when the loop ended on an event
        rec.take(lp, t_end, constant(y))
    stats = {"method": method, "steps": steps, "nfev": nfev, "restarts": restarts,
             "switches": switches, "wall_s": _time.perf_counter() - wall, "rtol": rtol,
             "atol": atol}
    return rec.finish(lp, stats)


def _locate(lp: FlatLoop, sol, t_old: float, ts, g, crossed, last):
    """Earliest margin zero among the crossing agents, and who fires there.

    Only the agents whose first non-positive probe is the earliest need a root: any other
    agent's zero lies after that probe, hence after theirs.
    """
    first = np.where(crossed, np.argmax(g <= 0.0, axis=0), len(ts))
    kmin = int(first.min())
    a = t_old if kmin == 0 else ts[kmin - 1]
    b = ts[kmin]
    roots = np.full(lp.loop.n, np.inf)
    for i in np.flatnonzero(first == kmin):
        def gi(tt, i=i):
            return lp.margins(tt, sol(tt), last)[i]

        ga = gi(a)
        roots[i] = a if ga <= 0.0 else optimize.brentq(
            gi, a, b, xtol=1e-10, rtol=1e-12)
    t_star = float(np.min(roots))
    fire = roots <= t_star + 1e-10
    return t_star, fire
