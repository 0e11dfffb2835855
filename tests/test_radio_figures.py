"""The radio study's report (experiments/radio_figures.py) on hand-made rows: which studies
are range studies, the perfect radio they are compared with, the smallest range that
delivers, and the Markdown section with its figure and table."""

from __future__ import annotations

import math

from experiments.radio_figures import (
    has_range_study,
    perfect_rows,
    radio_rival,
    radio_section,
    range_studies,
    smallest_delivering,
    smallest_range_sentence,
)


def _row(variant, mechanism, rng, los, seed, delivered=True, study="radio", **kw):
    out = {"plant": "robots", "study": study, "scenario": "transport", "seconds": 3.0,
           "hold": "closed", "variant": variant, "mechanism": mechanism, "range": rng,
           "line_of_sight": los, "seed": seed, "status": "ok", "payload_delivered": delivered,
           "transmissions_total": 40 + 10 * seed, "rms_consensus_error": 0.02 + 0.01 * seed,
           "loss": None, "delay": None, "fail_robot": None, "radio_switches": None if rng in
           (None, math.inf) else 3, "payload_distance_max": 0.1}
    out.update(kw)
    return out


def _rows():
    """Ranges 1, 2, 3 m with line of sight on and off, two rules, seeds 0 and 1: the
    dynamic rule with line of sight fails at 1 m on seed 1, the clock fails at 1 and 2 m
    without line of sight on seed 0; the perfect radio beside them, and a study of one
    range that is no range study."""
    rows = []
    for rng in (1.0, 2.0, 3.0):
        for los in (True, False):
            for seed in (0, 1):
                rows.append(_row("dynamic", "dynamic", rng, los, seed,
                                 delivered=not (los and rng == 1.0 and seed == 1)))
                rows.append(_row("periodic period=0.2", "periodic", rng, los, seed,
                                 period=0.2,
                                 delivered=not (not los and rng < 3.0 and seed == 0)))
    for seed in (0, 1):
        rows.append(_row("dynamic", "dynamic", None, False, seed, study="perfect"))
        rows.append(_row("periodic period=0.2", "periodic", math.inf, False, seed,
                         study="perfect", period=0.2))
    rows.append(_row("dynamic", "dynamic", 2.0, True, 0, study="one-range"))
    rows.append(_row("dynamic", "dynamic", 2.0, True, 1, study="radio", status="failed"))
    return rows


def test_range_studies_and_the_perfect_radio_are_read_from_the_rows():
    rows = _rows()
    assert range_studies(rows) == ["radio"] and has_range_study(rows)
    assert not has_range_study([r for r in rows if r["study"] != "radio"])
    study = [r for r in rows if r["study"] == "radio"]
    perfect = perfect_rows(rows, study)
    assert len(perfect) == 4 and {r["study"] for r in perfect} == {"perfect"}
    lossy = [dict(r, loss=0.1) for r in rows]
    assert perfect_rows(lossy, study) == []  # a lossy channel is not the perfect radio
    assert perfect_rows(rows, []) == []


def test_the_smallest_delivering_range_and_its_sentence():
    study = [r for r in _rows() if r["study"] == "radio" and r["status"] == "ok"]
    s = smallest_delivering(study)
    assert s[("dynamic", True)]["failed"] == {1.0: [1]}
    assert s[("dynamic", True)]["from"] == 2.0 and s[("dynamic", True)]["smallest"] == 2.0
    assert s[("dynamic", False)]["from"] == 1.0  # every range delivered
    assert s[("periodic period=0.2", False)]["failed"] == {1.0: [0], 2.0: [0]}
    assert s[("periodic period=0.2", False)]["from"] == 3.0
    text = smallest_range_sentence(study, "dynamic", True)
    assert "the smallest range at which every payload was delivered on every seed is 2 m" in text
    assert "at 1 m, seed 1 did not deliver" in text
    assert "the smallest of the grid" in smallest_range_sentence(study, "dynamic", False)
    assert smallest_range_sentence(study, "relative", True) is None
    # the rival delivered less often at a finite range than the dynamic rule
    assert radio_rival(study, "dynamic") == "periodic period=0.2"


def test_the_radio_section_has_its_figure_sentences_and_table(tmp_path):
    lines = radio_section(_rows(), tmp_path)
    text = "\n".join(lines)
    assert lines[0] == "## The radio: range and line of sight"
    assert (tmp_path / "radio_radio.png").stat().st_size > 5000
    assert "![radio_radio](radio_radio.png)" in text
    assert text.count("- With `") == 4  # one sentence per (variant, line of sight)
    table = [ln for ln in lines if ln.startswith("| ") and "range [m]" not in ln]
    # 3 ranges x 2 line-of-sight settings x 2 variants, then the perfect radio per variant
    assert len(table) == 14
    assert sum(ln.startswith("| perfect radio |") for ln in table) == 2
    assert radio_section([r for r in _rows() if r["study"] == "one-range"], tmp_path) == []


def test_a_failure_in_the_middle_of_the_grid_is_said_with_the_range_below_it():
    """One seed fails at 2 m only: the smallest range from which on every range delivers is
    3 m, though every seed delivered at 1 m, below that failure."""
    rows = [_row("dynamic", "dynamic", rng, True, seed,
                 delivered=not (rng == 2.0 and seed == 0))
            for rng in (1.0, 2.0, 3.0) for seed in (0, 1)]
    s = smallest_delivering(rows)[("dynamic", True)]
    assert s["failed"] == {2.0: [0]} and s["from"] == 3.0 and s["smallest"] == 1.0
    text = smallest_range_sentence(rows, "dynamic", True)
    assert ("is 3 m, the largest of the grid; at 2 m, seed 0 did not deliver (though every seed "
            "delivered at 1 m, below that failure).") in text
