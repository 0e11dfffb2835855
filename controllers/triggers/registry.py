"""The event rules by name: the one registry every caller goes through.

:func:`resolve` turns a rule's name into its class; :func:`make_trigger` builds one with
parameters checked against the class's own fields (a rule's parameters are its dataclass
fields, with their defaults); :func:`parameter_names` and :func:`parameter_values` are what a
scenario file, a sweep's columns and ``summary.json`` read of a rule.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from controllers.errors import BadValue, UnknownKey, UnknownName
from controllers.triggers.base import Trigger, no_dwell
from controllers.triggers.baselines import (
    ContinuousTrigger,
    PeriodicTrigger,
    RelativeTrigger,
    StaticTrigger,
)
from controllers.triggers.dynamic import DynamicTrigger

#: The built-in rule classes by name, in the order the docs and the menus list them.
RULES: dict[str, type[Trigger]] = {
    "dynamic": DynamicTrigger,
    "static": StaticTrigger,
    "relative": RelativeTrigger,
    "periodic": PeriodicTrigger,
    "continuous": ContinuousTrigger,
}
RULE_NAMES = tuple(RULES)
#: parameters that may also be given one per agent
PER_AGENT = ("xi", "eta0")
#: fields of the base that are not a rule's parameters (``dwell`` is one where it applies)
_NOT_PARAMETERS = ("n", "dwell")


def resolve(name: str, where: str = "") -> type[Trigger]:
    """The rule class called ``name``; :class:`UnknownName` (naming the valid ones, after
    ``where``, e.g. ``"study 'x' mechanisms[0]: "``) else. Every caller that turns a rule's name
    into a rule goes through here."""
    cls = RULES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise UnknownName(f"{where}unknown trigger {name!r}; valid triggers: "
                          f"{', '.join(RULE_NAMES)}", name=name, valid=RULE_NAMES)
    return cls


def parameter_names(name: str) -> tuple[str, ...]:
    """The parameters rule ``name`` takes, in the order of its fields, ``dwell`` last where
    the rule takes one."""
    cls = resolve(name)
    own = tuple(f.name for f in fields(cls) if f.init and f.name not in _NOT_PARAMETERS)
    return own + (("dwell",) if cls.takes_dwell else ())


def make_trigger(name: str, n: int, **params) -> Trigger:
    """Build rule ``name`` for ``n`` agents, refusing unknown parameters and values that are
    not finite numbers with a message that names them."""
    valid = parameter_names(name)
    extra = set(params) - set(valid)
    if "dwell" in extra:
        raise no_dwell(name)
    if extra:
        raise UnknownKey(f"trigger {name!r} has no parameter {sorted(extra)[0]!r}; valid: "
                         + (", ".join(valid) or "none"))
    for key, value in params.items():
        _check_number(name, key, value)
    return resolve(name)(n=n, **params)


def _check_number(trigger: str, key: str, value) -> None:
    """ConfigError unless ``value`` is a finite real number (or, for :data:`PER_AGENT`
    parameters, a flat list of them)."""
    def real(v):
        return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                and math.isfinite(v))

    if real(value):
        return
    if key in PER_AGENT and isinstance(value, (list, tuple, np.ndarray)) and len(value) and all(
            real(v) for v in np.ravel(np.asarray(value, dtype=object))) and np.ndim(value) == 1:
        return
    what = "a finite number" + (" or one per agent" if key in PER_AGENT else "")
    raise BadValue(f"trigger {trigger!r}: {key} must be {what}, got {value!r}")


def parameter_values(trigger: Trigger) -> dict:
    """The parameters ``trigger`` runs with, in the order of :func:`parameter_names`, ready
    for JSON (per-agent arrays as lists): the one record of a run's rule, in ``summary.json``
    of ``detc run`` and ``detc paper`` and in the sweep's rows. Units as the rule's fields
    (``period`` and ``dwell`` [s])."""
    out = {}
    for key in parameter_names(trigger.name):
        value = getattr(trigger, key)
        out[key] = value.tolist() if isinstance(value, np.ndarray) else value
    return out
