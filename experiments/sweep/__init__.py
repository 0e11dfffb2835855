"""Experiment sweeps: a grid of runs over disturbance, terrain, trigger and seed, in parallel.

One module per job: :mod:`~experiments.sweep.spec` (the sweep file format, documented there),
:mod:`~experiments.sweep.tasks` (the runs of either plant), :mod:`~experiments.sweep.results`
(``results.csv``: columns, writer, reader), :mod:`~experiments.sweep.executors` (where runs
execute, shared with ``detc claims`` and ``detc paper``) and :mod:`~experiments.sweep.run`
(:func:`run_sweep`).
"""

from .executors import DaskExecutor, InlineExecutor, LocalExecutor, make_executor, supervised
from .results import (
    COLUMNS,
    DONE,
    ID_KEYS,
    METRIC_COLUMNS,
    PARAM_COLUMNS,
    STATUSES,
    ResultsWriter,
    read_results,
)
from .run import SweepResult, run_sweep
from .spec import PLANTS, SWEEPS_DIR, Study, Sweep, builtin_sweeps, load_sweep, parse_sweep
from .tasks import robot_scenario_data, run_id, run_one, variant_label

__all__ = [
    "COLUMNS", "DONE", "ID_KEYS", "METRIC_COLUMNS", "PARAM_COLUMNS", "PLANTS", "STATUSES",
    "SWEEPS_DIR", "DaskExecutor", "InlineExecutor", "LocalExecutor", "ResultsWriter", "Study",
    "Sweep", "SweepResult", "builtin_sweeps", "load_sweep", "make_executor", "parse_sweep",
    "read_results", "robot_scenario_data", "run_id", "run_one", "run_sweep", "supervised",
    "variant_label",
]
