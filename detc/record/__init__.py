"""``detc results``: the results pages, regenerated from runs, each with its stamp.

By job: :mod:`~detc.record.stamp` (what made a page, where, with which versions and
kernels; a page's key), :mod:`~detc.record.sections` (the pages and the jobs that
make them, their costs, what ``--quick`` runs), :mod:`~detc.record.pages` (a page
written atomically, its meta line, the index) and :mod:`~detc.record.run`
(:func:`run_results`: what is current is kept, the rest made again).
"""

from .run import Outcome, run_results, select
from .sections import QUICK_NOTE, SECTION_NAMES, SECTIONS, Context, Cost, Job, Page

__all__ = ["QUICK_NOTE", "SECTIONS", "SECTION_NAMES", "Context", "Cost", "Job", "Outcome",
           "Page", "run_results", "select"]
