"""Event-trigger rules: when does a follower broadcast its estimate?

``base.py`` the margin, the dwell and the sampled rule every rule shares; ``dynamic.py`` the
paper's rule (3.16)-(3.17); ``baselines.py`` the static, relative, periodic and continuous
rules; ``registry.py`` the rules by name (:func:`resolve`, :func:`make_trigger`)."""

from controllers.triggers.base import Trigger
from controllers.triggers.baselines import (
    ContinuousTrigger,
    PeriodicTrigger,
    RelativeTrigger,
    StaticTrigger,
)
from controllers.triggers.dynamic import DynamicTrigger
from controllers.triggers.registry import (
    PER_AGENT,
    RULE_NAMES,
    RULES,
    make_trigger,
    parameter_names,
    parameter_values,
    resolve,
)

__all__ = ["PER_AGENT", "RULES", "RULE_NAMES", "ContinuousTrigger", "DynamicTrigger",
           "PeriodicTrigger", "RelativeTrigger", "StaticTrigger", "Trigger", "make_trigger",
           "parameter_names", "parameter_values", "resolve"]
