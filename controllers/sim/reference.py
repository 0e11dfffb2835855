"""The plain reference of :func:`controllers.sim.events.simulate`: fixed-step classical RK4 (a
Python loop over steps, :func:`controllers.sim.integrate.rk4_step`) on the same right-hand side,
with an event inside a step located by bisection on partial steps. Under the model and closed
holds the held values (and the closed hold's pull points) are state
(:mod:`controllers.sim.flat_loop`), integrated by the same RK4 steps."""

from __future__ import annotations

import time as _time

import numpy as np

from controllers.errors import BadValue
from controllers.sim.continuous import ContinuousLoop, Trajectory
from controllers.sim.flat_loop import FlatLoop
from controllers.sim.integrate import rk4_step
from controllers.sim.recorder import Recorder, constant
from controllers.triggers import Trigger


def simulate_reference(
    loop: ContinuousLoop, trigger: Trigger, t_end: float, h: float = 1e-4, dt_out: float = 1e-3
) -> Trajectory:
    """Plain reference: fixed-step RK4 (a Python loop over steps) with bisection events.

    ``dt_out`` must be a multiple of ``h``. An event inside a step is located by bisecting
    the step (each trial a partial RK4 step from the step's start) to 1e-12 s; the loop
    then steps to the event, broadcasts, and finishes the step to the grid.
    """
    if loop.schedule is not None:
        raise BadValue(f"{loop.schedule.key}: the fixed-step reference runs a fixed graph; a "
                       "switching schedule runs on controllers.sim.events.simulate (its plain "
                       "reference is in tests/reference_impl.py)")
    wall = _time.perf_counter()
    lp = FlatLoop(loop, trigger)
    rec = Recorder(loop.n, t_end, dt_out)
    per = int(round(dt_out / h))
    if per < 1 or abs(per * h - dt_out) > 1e-12:
        raise BadValue(f"dt_out = {dt_out} must be a multiple of h = {h}")
    nsteps = int(round(t_end / h))
    last = np.zeros(loop.n)
    y = lp.initial()
    rec.take(lp, 0.0, constant(y))
    events = 0
    for k in range(nsteps):
        t0, t1 = k * h, (k + 1) * h
        ta, ya = t0, y
        while True:
            yb = rk4_step(lp.rhs, ta, ya, t1 - ta)
            rec.check_finite(lp, t1, yb)
            g = lp.margins(t1, yb, last) if not lp.continuous else np.ones(loop.n)
            if not np.any(g <= 0.0):
                break
            lo, hi = ta, t1  # margin > 0 at lo, <= 0 at hi
            while hi - lo > 1e-12:
                mid = 0.5 * (lo + hi)
                gm = lp.margins(mid, rk4_step(lp.rhs, ta, ya, mid - ta), last)
                if np.any(gm <= 0.0):
                    hi = mid
                else:
                    lo = mid
            ya = rk4_step(lp.rhs, ta, ya, hi - ta)
            fire = lp.margins(hi, ya, last) <= 0.0
            ya = lp.broadcast(ya, fire)
            last = np.where(fire, hi, last)
            for i in np.flatnonzero(fire):
                rec.events[i].append(float(hi))
            events += 1
            ta = hi
        y = yb
        if (k + 1) % per == 0:
            rec.take(lp, t1, constant(y))
    stats = {"method": f"RK4 h={h:g}", "steps": nsteps, "nfev": 4 * nsteps, "restarts": events,
             "wall_s": _time.perf_counter() - wall}
    return rec.finish(lp, stats)
