"""Benchmark: the fast event-locating integrator against the plain RK4 reference.

Both integrate the same right-hand side of the paper example for T = 10 in the same process;
the figures are wall times, their ratio, and the agreement of the trajectories and events.
"""

from __future__ import annotations

import time

import numpy as np

from controllers.sim.events import simulate
from controllers.sim.reference import simulate_reference
from scenarios.linear import load_linear_scenario


def compare(fast, ref) -> dict:
    """Agreement of two trajectories on their common output grid."""
    out = {}
    for name in ("x", "xhat", "dhat", "Dhat", "trigger_state"):
        a, b = getattr(fast, name), getattr(ref, name)
        if a.size == 0:
            continue
        diff = float(np.abs(a - b).max())
        scale = float(np.abs(b).max()) or 1.0
        out[name] = {"max_abs": diff, "max_rel": diff / scale}
    out["count_difference"] = int(np.abs(fast.counts - ref.counts).sum())
    common = [min(len(e), len(r)) for e, r in zip(fast.events, ref.events, strict=True)]
    out["max_event_time_difference"] = float(max(
        (np.abs(e[:k] - r[:k]).max() if k else 0.0)
        for e, r, k in zip(fast.events, ref.events, common, strict=True)))
    return out


def bench_paper(t_end: float = 10.0, h: float = 1e-4, mechanisms=("dynamic", "static"),
                scenario: str = "paper", log=print) -> dict:
    sc = load_linear_scenario(scenario)
    loop = sc.continuous_loop()
    r = sc.run
    results = {}
    for mech in mechanisms:
        t0 = time.perf_counter()
        fast = simulate(loop, sc.trigger(mech), t_end, dt_out=r.dt_out, method=r.method,
                        rtol=r.rtol, atol=r.atol)
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = simulate_reference(loop, sc.trigger(mech), t_end, h=h, dt_out=r.dt_out)
        t_ref = time.perf_counter() - t0
        agree = compare(fast, ref)
        results[mech] = {"fast_s": t_fast, "reference_s": t_ref, "speedup": t_ref / t_fast,
                         "fast_steps": fast.stats["steps"], "reference_steps": ref.stats["steps"],
                         "transmissions_fast": int(fast.counts.sum()),
                         "transmissions_reference": int(ref.counts.sum()), **agree}
        log(f"{mech:<9} fast ({r.method}, rtol {r.rtol:g}) {t_fast:6.2f} s   reference "
            f"(RK4 h={h:g}) {t_ref:6.2f} s   speed-up {t_ref / t_fast:5.1f}x")
        log(f"          max |diff|: x {agree['x']['max_abs']:.2e}  "
            f"xhat {agree['xhat']['max_abs']:.2e}"
            f"  dhat {agree['dhat']['max_abs']:.2e} (rel {agree['dhat']['max_rel']:.1e})"
            f"  Dhat {agree['Dhat']['max_abs']:.2e}  events: count diff "
            f"{agree['count_difference']}, time diff {agree['max_event_time_difference']:.1e} s")
    return results


def bench_paper_job(scenario: str = "paper", log=print) -> float:
    """Wall time of the whole ``detc paper`` job (figures included) [s]."""
    import tempfile

    from experiments.paper import run_paper

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_paper(tmp, scenario, log=lambda *_: None)
        wall = time.perf_counter() - t0
    log(f"detc paper (all runs, figures, summary): {wall:.1f} s")
    return wall
