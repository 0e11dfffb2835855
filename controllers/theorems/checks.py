"""A checked line of the paper's conditions (:class:`Check`), the two readings
(docs/theorems.md) and the certificate of one reading: whether every line holds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import UnknownName

#: The two readings of the conditions (docs/theorems.md), and the one a certificate uses
#: unless the scenario's ``[check] reading`` says otherwise.
READINGS = ("printed", "proof")


DEFAULT_READING = "proof"


@dataclass(frozen=True)
class Check:
    """One condition: ``certified`` when it holds (``margin > 0``, and for the printed
    Theorem 1 lines also ``||H_i|| >= 1``); ``detail`` says what was found; ``reading`` is
    ``"printed"``, ``"proof"`` or ``""`` (a line both readings share).

    ``covered`` False: a line outside what the theorems cover (a directed graph): never
    certified, whatever its margin, and shown as *not covered*."""

    name: str
    certified: bool
    margin: float
    detail: str = ""
    reading: str = ""
    covered: bool = True

    def __post_init__(self):
        object.__setattr__(self, "certified", bool(self.certified) and bool(self.covered))
        object.__setattr__(self, "margin", float(self.margin))

    @property
    def label(self) -> str:
        """The name with its reading: ``[proof] Theorem 3 (3.23)``."""
        return f"[{self.reading}] {self.name}" if self.reading else self.name

    def line(self) -> str:
        tag = ("not covered  " if not self.covered else
               "certified    " if self.certified else "NOT certified")
        if not self.covered and not np.isfinite(self.margin):  # a line of scope, no margin
            return f"{tag}  {self.label}" + (f"  ({self.detail})" if self.detail else "")
        return f"{tag}  margin {self.margin:+.4g}  {self.label}" + (
            f"  ({self.detail})" if self.detail else ""
        )


def certificate(checks: list[Check], reading: str) -> tuple[bool, list[Check]]:
    """Whether every line of ``reading`` (and every shared line) is certified, and the lines
    that are not."""
    if reading not in READINGS:
        raise UnknownName(f"reading {reading!r} is not a reading of the conditions; valid: "
                          f"{', '.join(READINGS)}", name=reading, valid=READINGS)
    failed = [c for c in checks if c.reading in ("", reading) and not c.certified]
    return not failed, failed


def uncovered(checks: list[Check]) -> list[Check]:
    """The lines outside what the theorems cover (:attr:`Check.covered` False)."""
    return [c for c in checks if not c.covered]


def lmax_sym(M: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1])
