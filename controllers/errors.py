"""Exceptions raised on bad input and failed runs.

Every error names the bad value and, where there is one, the valid choices, so a user who
mistyped a scenario sees what to fix without reading a traceback from deep inside numpy.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A scenario, matrix, graph or parameter that cannot be used as given."""


class SimulationDiverged(RuntimeError):
    """A state became non-finite (or the physics failed) during a run.

    Attributes:
        time: simulation time [s] at which the problem was detected.
        agent: index of the first agent concerned, or None when it is not agent-specific.
    """

    def __init__(self, message: str, time: float, agent: int | None = None):
        super().__init__(message)
        self.time = float(time)
        self.agent = agent
