"""The ``[check]`` table of a scenario: which reading of the paper's conditions a certificate
uses (``detc check``; docs/theorems.md derives both)."""

from __future__ import annotations

import numpy as np

from controllers.errors import BadValue, UnknownName
from controllers.model.system import per_agent
from controllers.theorems.checks import DEFAULT_READING, READINGS

from . import check_keys
from .keys import Key, Section

CHECK = Section("check", "What `detc check` certifies.", (
    Key("reading", DEFAULT_READING, "",
        " | ".join(READINGS) + ": the conditions as printed, or as the proofs' steps give them "
        "(Theorem 1 with 2 d ||H||, Theorem 3 with the matrix of (3.27)'s first line); "
        "docs/theorems.md"),
    Key("H1", None, "", "H_i1 of Theorem 1's H_i, n1 x n1, one for all or one per follower "
        "(what `detc design` prints): the proof reading then checks this H_i rather than "
        "searching one; absent: searched"),
    Key("certify", False, "", "true: a run refuses the scenario unless this reading certifies "
        "every line (the error names the lines that fail), before anything runs"),
))


def check_reading(data: dict) -> str:
    """The scenario's ``[check] reading``, validated (its default: the proof reading)."""
    table = data.get("check", {})
    check_keys(table, CHECK, "check")
    reading = CHECK.get(table, "reading")
    if reading not in READINGS:
        raise UnknownName(f"[check] reading = {reading!r} is not a reading; valid: "
                          f"{', '.join(READINGS)}", name=reading, valid=READINGS)
    return reading


def reading_source(data: dict) -> str:
    """Where the reading of :func:`check_reading` comes from, for a certificate to say:
    ``"[check] reading"`` when the scenario names one, ``"the default"`` otherwise."""
    return "[check] reading" if "reading" in data.get("check", {}) else "the default"


def check_h1(data: dict, n: int, n1: int) -> np.ndarray | None:
    """The scenario's ``[check] H1`` as (n, n1, n1), symmetric and finite; None when absent."""
    table = data.get("check", {})
    check_keys(table, CHECK, "check")
    if "H1" not in table:
        return None
    H1 = per_agent("[check] H1", table["H1"], n, (n1, n1))
    if not np.all(np.isfinite(H1)) or not np.allclose(H1, np.swapaxes(H1, 1, 2), atol=1e-12):
        raise BadValue("[check] H1 must be finite and symmetric (H_i1 of a symmetric H_i)")
    return H1
