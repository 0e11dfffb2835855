"""The argparse ``type=`` functions of ``detc``: a value is refused while the command line is
read, before anything runs, with argparse's own one-line message (exit status 2).

Like every module of :mod:`detc`, this one imports only the standard library at the top; the
checks it shares with the scenario readers are imported when a value is read.
"""

from __future__ import annotations

import argparse
import math


def seed_arg(text: str) -> int:
    """``--seed``, ``--seeds``: a whole number in 0..2**32 - 1, refused as
    :func:`scenarios.check_seed` refuses a seed in a scenario file."""
    from scenarios import MAX_SEED, check_seed

    try:
        return check_seed(int(text), "the seed")
    except ValueError as exc:  # not a whole number, or refused (a ConfigError is a ValueError)
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is a whole number in 0..{MAX_SEED}"
                                         ) from exc


def speed_arg(text: str) -> float:
    """``--speed`` of ``detc view``: a factor > 0 [simulated seconds per wall second], or
    ``max`` (as fast as the machine goes: ``math.inf``)."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a factor > 0 or 'max', got {text!r}")
    return value
