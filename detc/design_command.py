"""``detc design SCENARIO``: observer gains and ``H_i`` that certify the proof reading, found
by an SDP (:mod:`experiments.design`), printed as TOML to paste into a preset.

The solver is optional (``pip install 'detc[design]'``: cvxpy and Clarabel); without it the
command says so and exits 5. ``detc check`` needs no solver: it checks the pasted values with
numpy. Imports only the standard library at the top.
"""

from __future__ import annotations

import sys

#: the optional packages of the extra `design`: import name -> pip name
DESIGN_PACKAGES = {"cvxpy": "cvxpy", "clarabel": "clarabel"}


def missing_design_packages() -> list[str]:
    """The pip names of the design extra's packages that cannot be imported."""
    import importlib.util

    return [pip for mod, pip in DESIGN_PACKAGES.items() if importlib.util.find_spec(mod) is None]


def _cmd_design(args) -> int:
    from .exits import EXIT_DEPENDENCY

    missing = missing_design_packages()
    if missing:
        print(f"error: `detc design` needs the optional package{'s' * (len(missing) > 1)} "
              f"{', '.join(repr(m) for m in missing)} (the extra `design`), which "
              f"{'are' if len(missing) > 1 else 'is'} not installed: "
              "`python -m pip install -e '.[design]'` or `python -m pip install cvxpy "
              "clarabel`; `detc check` needs neither", file=sys.stderr)
        return EXIT_DEPENDENCY
    from experiments.design import design, design_toml, problem_of

    problem = problem_of(args.scenario, sensors=args.sensors, gain=args.gain, d=args.d)
    print(design_toml(design(problem, margin=args.margin, hmax=args.hmax)), end="")
    return 0


def add_design_command(sub) -> None:
    q = sub.add_parser("design", help="observer gains and H_i that certify the proof reading "
                       "(an SDP; needs the optional extra `design`), printed as TOML")
    q.add_argument("scenario", help="a scenario name or TOML path")
    q.add_argument("--sensors", choices=["default", "imu"], default="default",
                   help="robots: the scenario's output map (default) or the accelerometer's "
                        "y = [x; v - u; a - A v - u'] (imu, docs/theorems.md)")
    q.add_argument("--gain", type=float, default=None,
                   help="one constant coupling gain k for every follower instead of the "
                        "scenario's (printed under [coupling])")
    q.add_argument("--d", type=float, default=None,
                   help="the bound on ||D_i|| (default: the scenario's true D, or for robots "
                        "the push's frequency in the chosen coordinates)")
    q.add_argument("--margin", type=float, default=0.05,
                   help="the margin each condition must keep (default %(default)s)")
    q.add_argument("--hmax", type=float, default=100.0,
                   help="the largest ||H_i|| allowed (its scale is P_i's: default %(default)s)")
    q.set_defaults(func=_cmd_design)
