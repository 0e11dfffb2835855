"""``detc results``: the results pages, regenerated from runs, each with its stamp.

By job: :mod:`~experiments.record.stamp` (what made a page, where, with which versions and
kernels; a page's key), :mod:`~experiments.record.sections` (the pages and the jobs that
make them, their costs, what ``--quick`` runs), :mod:`~experiments.record.pages` (a page
written atomically, its meta line, the index) and :mod:`~experiments.record.run`
(:func:`run_results`: what is current is kept, the rest made again).
"""

from .run import Outcome, run_results, select
from .sections import QUICK_NOTE, SECTION_NAMES, SECTIONS, Context, Cost, Job, Section

__all__ = ["QUICK_NOTE", "SECTIONS", "SECTION_NAMES", "Context", "Cost", "Job", "Outcome",
           "Section", "run_results", "select"]
