"""``detc report DIR``: one Markdown page (``DIR/report.md``) over a sweep's ``results.csv``.

The page has, per study: the figures of :mod:`experiments.sweep_figures`; a table *who wins
where*; a table of the means over seeds per amplitude and trigger variant; the runs that
failed or stopped, with their messages; when some robot run had an imperfect network, the
section of :mod:`experiments.network_figures` (``network.png`` and its tables); when some
study swept the radio's range, the section of :mod:`experiments.radio_figures` (per range
study ``radio_STUDY.png``, the smallest range that delivers on every seed, its table).

Who wins (fewest messages at equal error). At each amplitude the reference error ``e*`` is
the error of the dynamic rule: the scenario's own rule when it is a dynamic variant of the
study, else the study's first dynamic variant in ``variant_order`` (by parameters; never the
order the rows happen to be in, which is the order the workers finished); without a dynamic
variant, the largest of the mechanisms' smallest errors. For each mechanism, its best
variant is the one with the fewest transmissions among those whose mean error is at most
``e* (1 + TOLERANCE)``; the mechanism whose best variant sends the fewest messages wins, and
every mechanism within ``TOLERANCE`` of that count ties with it (all are named). A mechanism
none of whose variants reaches ``e*`` cannot win there. The error is the linear plant's
deviation from continuous communication (its consensus error is set by the plant, the same for
every mechanism) and the robots' RMS consensus error.
"""

from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from pathlib import Path

from controllers.errors import BadValue

from .network_figures import has_network_axes, network_figure, network_report
from .radio_figures import radio_section, range_studies
from .sweep import read_results
from .sweep_figures import (
    LABELS,
    TX,
    default_variant,
    error_metric,
    operating_points,
    pareto_front,
    save_sweep_figures,
    split_holds,
    stats,
    usable,
    variant_order,
)

TOLERANCE = 0.05


def _f(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e4:
        return f"{v:.{digits}g}"
    return f"{v:.{max(digits - 1, 1)}e}"


def winners(points: dict, tolerance: float = TOLERANCE, reference: list[str] | None = None
            ) -> dict:
    """Who wins at one amplitude.

    Args:
        points: ``{variant: (transmissions, error, mechanism, n)}`` (see
            :func:`experiments.sweep_figures.operating_points`).
        tolerance: relative slack on the reference error.
        reference: the variants that may give ``e*``, in order of preference
            (:func:`reference_order`); the first dynamic one present here gives it. None: the
            dynamic variants by name (a fixed order, whatever the order of ``points``).

    Returns:
        ``{"reference": e*, "reference_variant": ..., "best": {mechanism: (variant, tx, err)
        or None}, "winner": [mechanisms], "closest": {mechanism: smallest error}}``.
    """
    by_mech = defaultdict(list)
    for v, (tx, err, mech, _n) in points.items():
        by_mech[mech].append((v, tx, err))
    by_mech.pop("continuous", None)
    if not by_mech:
        return {"reference": None, "reference_variant": None, "best": {}, "winner": [],
                "closest": {}}
    if "dynamic" in by_mech:
        dyn = {v: err for v, _tx, err in by_mech["dynamic"]}
        ref_v = next((v for v in reference or () if v in dyn), None) or min(dyn)
        ref = dyn[ref_v]
    else:
        ref_v, ref = None, max(min(e for _v, _t, e in vs) for vs in by_mech.values())
    limit = ref * (1 + tolerance) + 1e-15
    best, closest = {}, {}
    for mech, vs in by_mech.items():
        ok = [x for x in vs if x[2] <= limit]
        best[mech] = min(ok, key=lambda x: (x[1], x[2])) if ok else None
        closest[mech] = min(e for _v, _t, e in vs)
    reached = {m: b for m, b in best.items() if b is not None}
    fewest = min(b[1] for b in reached.values())
    win = sorted((m for m, b in reached.items() if b[1] <= fewest * (1 + tolerance) + 1e-12),
                 key=lambda m: (reached[m][1], m != "dynamic", m))
    return {"reference": ref, "reference_variant": ref_v, "best": best, "winner": win,
            "closest": closest}


def reference_order(rows: list[dict]) -> list[str]:
    """The variants of one study's rows in the order :func:`winners` looks for ``e*``: the
    scenario's own rule first (:func:`experiments.sweep_figures.default_variant`), then
    :func:`experiments.sweep_figures.variant_order`; the same for any order of the rows."""
    default, is_default = default_variant(usable(rows))
    order = variant_order(rows)
    return [default] + [v for v in order if v != default] if is_default else order


def _reference_words(rows: list[dict]) -> str:
    """Which variant gives e* in the who-wins table, in words."""
    mech = {r["variant"]: r["mechanism"] for r in rows}
    ref = next((v for v in reference_order(rows) if mech.get(v) == "dynamic"), None)
    if ref is None:
        return "without a dynamic variant: the largest of the mechanisms' smallest errors"
    what = ("the scenario's own rule" if default_variant(usable(rows)) == (ref, True)
            else "the first dynamic variant")
    return f"the error of `{ref}`, {what}, where it ran"


def _who_wins_table(rows: list[dict], plant: str) -> list[str]:
    metric = error_metric(plant, rows)
    ops = operating_points(rows, metric)
    if not ops:
        return ["(no run with both a transmission count and an error)"]
    mechs = sorted({p[2] for pts in ops.values() for p in pts.values()} - {"continuous"},
                   key=lambda m: (m != "dynamic", m))
    lines = [
        f"Error: {LABELS.get(metric, metric)}; each cell: the mechanism's variant with the "
        f"fewest transmissions per agent per second among those within "
        f"{TOLERANCE:.0%} of the reference error e* ({_reference_words(rows)}), as "
        f"`variant: messages @ error`; mechanisms within {TOLERANCE:.0%} of the fewest "
        "messages tie.",
        "",
        "| amplitude | e* | " + " | ".join(mechs) + " | winner | Pareto-optimal (all) |",
        "|---" * (len(mechs) + 4) + "|",
    ]
    order = reference_order(rows)
    for amp in sorted(ops, key=lambda a: -1 if a is None else a):
        w = winners(ops[amp], reference=order)
        cells = []
        for m in mechs:
            b = w["best"].get(m)
            if m not in w["best"]:
                cells.append("-")
            elif b is None:
                cells.append(f"cannot reach e* (best error {_f(w['closest'][m])})")
            else:
                cells.append(f"`{b[0]}`: {_f(b[1])} @ {_f(b[2])}")
        pts = {v: p for v, p in ops[amp].items() if p[2] != "continuous"}
        names = list(pts)
        front = [names[i] for i in pareto_front([(pts[v][0], pts[v][1]) for v in names])]
        lines.append(f"| {_f(amp)} | {_f(w['reference'])} | " + " | ".join(cells)
                     + f" | **{' = '.join(w['winner']) or '-'}** | "
                     + ", ".join(f"`{v}`" for v in front) + " |")
    lines += [
        "",
        "A variant whose error is well below e* is more accurate than the dynamic rule and pays "
        "for it in messages; the comparison is at matched error only where some variant of a "
        "mechanism lies near e* (add coarser thresholds or longer periods to the sweep to get "
        "one). The last column lists the variants no other variant beats on both messages and "
        "error.",
    ]
    return lines


def _means_table(rows: list[dict], plant: str) -> list[str]:
    second = ("deviation_from_continuous" if plant == "linear"
              else "rms_disturbance_estimation_error")
    extra = "payload delivered" if plant == "robots" else None
    head = ["amplitude"]
    if len({r.get("frequency") for r in rows}) > 1:
        head.append("frequency")
    if len({r.get("friction") for r in rows}) > 1:
        head.append("friction")
    if len({r.get("range") for r in rows}) > 1:
        head.append("range [m]")
    if len({r.get("line_of_sight") for r in rows}) > 1:
        head.append("line of sight")
    head += ["variant", "runs", "transmissions /agent/s (min-max)", "RMS consensus error",
             LABELS[second], "min gap [s]"]
    if extra:
        head.append(extra)
    head.append("stopped / failed")
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    order = {v: k for k, v in enumerate(variant_order(rows))}
    groups = defaultdict(list)
    for r in rows:
        groups[(r.get("amplitude"), r.get("frequency"), r.get("friction"), r.get("range"),
                r.get("line_of_sight"), r["variant"])].append(r)

    def key(k):
        return tuple(-1 if x is None else x for x in k[:5]) + (order.get(k[5], 99),)

    for k in sorted(groups, key=key):
        rs = groups[k]
        good = usable(rs)
        tx = stats(r.get(TX) for r in good)
        ce = stats(r.get("rms_consensus_error") for r in good)
        se = stats(r.get(second) for r in good)
        gap = stats(r.get("min_inter_event_time") for r in good)
        cells = [_f(k[0])]
        if "frequency" in head:
            cells.append(_f(k[1]))
        if "friction" in head:
            cells.append(_f(k[2]))
        if "range [m]" in head:
            cells.append("none" if k[3] is None or k[3] == math.inf else _f(k[3]))
        if "line of sight" in head:
            cells.append({True: "on", False: "off"}.get(k[4], "-"))
        cells += [f"`{k[5]}`", str(len(rs)),
                  "-" if tx is None else f"{_f(tx['mean'])} ({_f(tx['min'])}-{_f(tx['max'])})",
                  "-" if ce is None else _f(ce["mean"]),
                  "-" if se is None else _f(se["mean"]),
                  "-" if gap is None else _f(gap["min"])]
        if extra:
            n_del = sum(bool(r.get("payload_delivered")) for r in good)
            cells.append(f"{n_del}/{len(good)}")
        n_stop = sum(r["status"] == "stopped" for r in rs)
        n_fail = sum(r["status"] == "failed" for r in rs)
        cells.append(f"{n_stop} / {n_fail}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _problems(rows: list[dict], limit: int = 12) -> list[str]:
    bad = [r for r in rows if r["status"] != "ok"]
    if not bad:
        return ["Every run finished (status ok)."]
    lines = [f"{len(bad)} run(s) did not finish normally"
             + (f" (first {limit} shown)" if len(bad) > limit else "") + ":", ""]
    for r in bad[:limit]:
        msg = str(r.get("message") or "").replace("|", "/").replace("\n", " ")
        lines.append(f"- `{r['run_id']}` {r['status']}: amplitude {_f(r.get('amplitude'))}, "
                     f"seed {r.get('seed')}, `{r['variant']}`: {msg[:300]}")
    return lines


def _grid_line(sr: list[dict]) -> str:
    parts = []
    for key in ("amplitude", "frequency", "friction", "seed", "hold", "loss", "delay", "range",
                "line_of_sight"):
        vals = sorted({r.get(key) for r in sr if r.get(key) is not None})
        if vals:
            parts.append(f"{key} {', '.join(_grid_value(v) for v in vals)}")
    return "; ".join(parts)


def _grid_value(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "on" if v else "off"
    if v == math.inf:
        return "inf (no limit)"
    return _f(v)


def write_report(out: Path | str) -> Path:
    """Write ``DIR/report.md`` and its figures from ``DIR/results.csv``; returns the path."""
    out = Path(out)
    rows = read_results(out)
    if not rows:
        raise BadValue(f"no results in {out}: expected {out / 'results.csv'} with at least "
                          "one run (run `detc sweep SWEEP --out DIR` first)")
    manifest = {}
    if (out / "sweep.json").exists():
        manifest = json.loads((out / "sweep.json").read_text())
    all_rows = rows
    rows = split_holds(rows)
    figs = save_sweep_figures(rows, out)
    n = defaultdict(int)
    for r in rows:
        n[r["status"]] += 1
    compute = sum(r.get("wall_time_s") or 0.0 for r in rows)
    lines = [f"# Sweep report: {manifest.get('name', out.name)}", ""]
    if manifest.get("description"):
        lines += [manifest["description"], ""]
    lines += [
        f"- results: `{out / 'results.csv'}`, {len(rows)} runs: {n['ok']} ok, "
        f"{n['stopped']} stopped, {n['failed']} failed",
        f"- sweep file: `{manifest.get('source', '?')}`",
        f"- compute: {compute:.0f} s of run wall time in total",
        f"- written {time.strftime('%Y-%m-%d %H:%M')}",
        "",
    ]
    studies = {s["name"]: s for s in manifest.get("studies", [])}
    ranged = set(range_studies(all_rows))
    for study in sorted({r["study"] for r in rows}):
        sr = [r for r in rows if r["study"] == study]
        plant = sr[0]["plant"]
        origin = sr[0].get("sweep_study", study)  # the sweep file's study (split per hold)
        info = studies.get(origin, {})
        in_file = sum(r.get("sweep_study", r["study"]) == origin for r in rows)
        seconds = sorted({r["seconds"] for r in sr})
        lines += [
            f"## {study}: {'linear plant' if plant == 'linear' else 'robots'}, "
            f"scenario `{sr[0]['scenario']}`, T = {', '.join(_f(s) for s in seconds)} s",
            "",
            f"Grid: {_grid_line(sr)}. Variants: "
            + ", ".join(f"`{v}`" for v in variant_order(sr)) + ".",
        ]
        if info.get("runs") and info["runs"] != in_file:
            lines.append(f"Runs in the file: {in_file} of the {info['runs']} of the sweep.")
        if plant == "linear":
            lines.append("Amplitude = scale of the seeded initial disturbance d_i(0) (the "
                         "exosystem D_i is scalar: no frequency).")
        else:
            lines.append("Amplitude and frequency: the side pushes; friction: every patch; "
                         "seed: the terrain's bumps.")
        lines.append("")
        for p in figs.get(study, []):
            lines += [f"![{p.stem}]({p.name})", ""]
        if origin in ranged:
            lines.append("Who wins and the Pareto figure pool every range and line-of-sight "
                         "setting of this study; the radio section below keeps them apart.")
            lines.append("")
        lines += ["### Who wins where", ""] + _who_wins_table(sr, plant) + [""]
        lines += ["### Means over seeds", ""] + _means_table(sr, plant) + [""]
        lines += ["### Runs that did not finish", ""] + _problems(sr) + [""]
    if has_network_axes(all_rows):
        lines += network_report(all_rows, network_figure(all_rows, out / "network.png"))
    lines += radio_section(all_rows, out)
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
