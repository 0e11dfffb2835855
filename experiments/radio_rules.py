"""The link rules of a switching radio against each other (docs/holds-and-radio.md).

``python -m experiments.radio_rules [--seconds S] [--seeds 0 1] [--scenario convoy]`` runs the
scenario with its default link rules and with one rule changed at a time
(:mod:`controllers.network.switching`): what a newly heard neighbour stands for (``link_up``), how
long a dropped one stays in the sum (``link_timeout``), whether the weights are renormalised,
and whether a change of neighbourhood makes a closed-hold sender announce itself. It prints
one markdown row per variant: messages, the broadcasts the rules forced, the RMS and final
consensus errors, and the payloads' final distances, averaged over the seeds.
"""

from __future__ import annotations

import argparse

import numpy as np

#: (label, [network] keys changed from the scenario's)
VARIANTS = (
    ("default (broadcast at link-up, 0.5 s timeout, weights as they are, no announcement)",
     {}),
    ("link_up = wait", {"link_up": "wait"}),
    ("link_timeout = 0 (dropped at once)", {"link_timeout": 0.0}),
    ("renormalise = true", {"renormalise": True}),
    ("announce = true", {"announce": True}),
)


def measure(scenario: str, seconds: float | None, seeds, variants=VARIANTS) -> list[dict]:
    """One dict per variant: the means over ``seeds`` of the run's figures."""
    from robots.run import simulate_robots
    from scenarios.robots import load_robot_scenario

    rows = []
    for label, net in variants:
        runs = []
        for seed in seeds:
            kw = {} if seconds is None else {"seconds": seconds}
            sc = load_robot_scenario(scenario, seed=seed, network=dict(net), **kw)
            r = simulate_robots(sc).result
            pay = r.payloads or [r.payload]
            runs.append({
                "messages": r.team.transmissions_total,
                "forced": r.radio["broadcasts_forced_link_up"]
                + r.radio["broadcasts_forced_change"],
                "rms": r.team.rms_consensus_error,
                "final": max(x.final_consensus_error for x in r.robots),
                "dist": max(p.final_distance_to_goal_m for p in pay),
                "stopped": r.stopped is not None,
            })
        rows.append({"variant": label, **{k: float(np.mean([x[k] for x in runs]))
                                          for k in runs[0]}})
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    out = ["| variant | messages | of them forced | RMS error [m] | final error [m] | "
           "worst payload distance [m] |", "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['variant']} | {r['messages']:.0f} | {r['forced']:.0f} | "
                   f"{r['rms']:.4f} | {r['final']:.4f} | {r['dist']:.3f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="convoy")
    p.add_argument("--seconds", type=float, default=None)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = p.parse_args(argv)
    print(table(measure(args.scenario, args.seconds, args.seeds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
