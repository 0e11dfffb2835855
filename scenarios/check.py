"""The ``[check]`` table of a scenario: which reading of the paper's conditions a certificate
uses (``detc check``; docs/theorems.md derives both)."""

from __future__ import annotations

from controllers.conditions import DEFAULT_READING, READINGS
from controllers.errors import UnknownName

from . import check_keys
from .keys import Key, Section

CHECK = Section("check", "What `detc check` certifies.", (
    Key("reading", DEFAULT_READING, "",
        " | ".join(READINGS) + ": the conditions as printed, or as the proofs' steps give them "
        "(Theorem 1 with 2 d ||H||, Theorem 3 with the matrix of (3.27)'s first line); "
        "docs/theorems.md"),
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
