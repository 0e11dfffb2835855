"""``detc bench sweep``: the quick sweep on 1 worker and on 2, in the same call, and the
speed-up (``python -m benchmarks.sweep [SWEEP] [K ...]`` for others).

Each run starts from an empty temporary folder (no run is skipped) and a fresh process pool,
so the times include the pool's start-up. On a shared machine the speed-up is bounded by the
CPU the sweep actually gets: each line prints the load average before the run and the cores
used on average (CPU seconds of this process and its workers over the wall time).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

from experiments.sweep import load_sweep, read_results, run_sweep


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def bench_sweep(sweep: str = "quick", workers=(1, 2), log=print) -> dict:
    """Run ``sweep`` once per worker count; returns ``{k: wall seconds}`` and prints them."""
    sw = load_sweep(sweep)
    log(f"bench sweep {sw.name!r}: {sw.n_runs} runs, {os.cpu_count()} cores")
    walls = {}
    for k in workers:
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        with tempfile.TemporaryDirectory(prefix="detc-bench-sweep-") as tmp:
            cpu0 = _cpu()
            t0 = time.perf_counter()
            res = run_sweep(sw, tmp, workers=k, progress=False, log=lambda *a: None)
            walls[k] = time.perf_counter() - t0
            cpu = _cpu() - cpu0  # the pool's workers are joined (reaped) by now
            rows = read_results(tmp)
        busy = sum(r.get("wall_time_s") or 0.0 for r in rows)
        log(f"  {k} worker{'s' if k > 1 else ' '}: {walls[k]:6.1f} s wall, {busy:6.1f} s summed "
            f"over runs, {cpu:6.1f} CPU s = {cpu / walls[k]:.2f} cores on average; "
            f"{res.ran['ok']} ok / {res.ran['stopped']} stopped / {res.ran['failed']} failed "
            f"(load average before: {load:.2f})")
    base = walls[workers[0]]
    for k in workers[1:]:
        log(f"  speed-up {k} workers against {workers[0]}: {base / walls[k]:.2f}x "
            f"(ideal {k / workers[0]:.0f}x)")
    return walls


if __name__ == "__main__":
    args = sys.argv[1:]
    bench_sweep(args[0] if args else "quick",
                tuple(int(a) for a in args[1:]) if len(args) > 1 else (1, 2))
