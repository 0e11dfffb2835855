"""The one certificate function (controllers/theorems/certificate.py): the verdict of a
reading, the lines outside the theorems, the hold's line and the report `detc check` prints."""

from __future__ import annotations

import math

import controllers.theorems.certificate as cert
from controllers.theorems.checks import Check


def _inputs(paper, hold=None):
    return cert.TheoremInputs(paper.system, paper.graph, paper.observer, paper.coupling, 1.0,
                              paper.run.t_end, paper.trigger("dynamic"), hold=hold)


def test_a_line_outside_the_theorems_withholds_the_certificate(paper, monkeypatch):
    """Every line of the proof reading holds, but one line of the printed reading is not
    covered (a directed graph's): no certificate, and the report says why."""
    lines = [Check("Theorem 1, follower 1", True, 0.5, reading="proof"),
             Check("Theorem 3 (3.22)", True, 0.1, reading="printed", covered=False)]
    monkeypatch.setattr(cert, "check_all", lambda *a, **k: list(lines))
    c = cert.certify(_inputs(paper), "proof")
    assert c.failed == () and [x.name for x in c.outside] == ["Theorem 3 (3.22)"]
    assert not c.certified
    assert any("not covered (Theorem 3 (3.22): the theorems are proved for undirected graphs)"
               in line for line in c.report("x"))
    lines[1] = Check("Theorem 3 (3.22)", True, 0.1, reading="printed")
    c = cert.certify(_inputs(paper), "proof")
    verdict = next(line for line in c.report("x") if line.startswith("certificate: "))
    assert c.certified and verdict == "certificate: the proof reading (the default): certified"


def test_the_hold_line_certifies_the_zero_order_hold_only(paper, monkeypatch):
    monkeypatch.setattr(cert, "check_all", lambda *a, **k: [Check("T1", True, 1.0)])
    assert cert.certify(_inputs(paper, hold="zoh"), "proof").certified
    for hold in ("model", "closed"):
        c = cert.certify(_inputs(paper, hold=hold), "proof")
        assert not c.certified and c.failed[0].name.startswith("hold:")
        assert c.failed_labels()[0].endswith(f"; the {hold} hold: Theorem 3 carries over in "
                                             "the project's reading, Theorem 4 is not written "
                                             "out for it (docs/holds-and-radio.md))")
    assert math.isclose(cert.hold_check("model").margin, -1.0)
