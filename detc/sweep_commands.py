"""Sweep subcommands of ``detc``: ``sweep`` and ``report`` (see :mod:`experiments.sweep`),
and ``results``, which makes the results pages from the sweeps and the other jobs
(:mod:`detc.results_command`)."""

from __future__ import annotations

from pathlib import Path

from .out import check_out_dir


def _cmd_sweep(args) -> int:
    from experiments.sweep import builtin_sweeps, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)  # every error here, before any run
    out = Path(args.out or f"out/sweep-{sweep.name}")
    if args.dry_run:
        print(f"{sweep.name}: {sweep.n_runs} runs (built-in sweeps: "
              f"{', '.join(builtin_sweeps())})")
        for st in sweep.studies:
            grid = ", ".join(f"{k} {len(v)}" for k, v in st.grid.items())
            print(f"  {st.name} ({st.plant}, {st.scenario}, T = {st.seconds:g} s): "
                  f"{st.n_runs} = {grid}, {len(st.variants)} trigger variants")
        return 0
    check_out_dir(out)
    res = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler,
                    progress=not args.quiet)
    print(res.line())
    if args.report:
        from experiments.report import write_report

        print(f"wrote {write_report(out)}")
    else:
        print(f"rows in {out / 'results.csv'}; `detc report {out}` writes the report")
    return 0


def _cmd_report(args) -> int:
    from experiments.report import write_report

    path = write_report(check_out_dir(args.dir, what="the sweep's folder"))
    print(f"wrote {path} and its figures")
    return 0


def add_commands(sub) -> None:
    """Add ``sweep``, ``report`` and ``results`` to the ``detc`` subparsers ``sub``."""
    from experiments.sweep import builtin_sweeps

    from .results_command import add_command as add_results_command

    q = sub.add_parser("sweep", help="a grid of runs (disturbance, friction, trigger, seed) "
                       "into DIR/results.csv")
    q.add_argument("sweep", help=f"a built-in sweep ({', '.join(builtin_sweeps())}) or a "
                   "sweep TOML file")
    q.add_argument("--out", default=None, help="output folder (default out/sweep-NAME)")
    q.add_argument("--workers", type=int, default=None,
                   help="local processes (default: all cores; 0: in this process)")
    q.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster, e.g. tcp://10.0.0.5:8786")
    q.add_argument("--report", action="store_true", help="write DIR/report.md afterwards")
    q.add_argument("--dry-run", action="store_true", help="validate and count the runs only")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(func=_cmd_sweep)

    q = sub.add_parser("report", help="figures and a Markdown page from a sweep's results")
    q.add_argument("dir", help="the sweep's output folder (with results.csv)")
    q.set_defaults(func=_cmd_report)

    add_results_command(sub)
