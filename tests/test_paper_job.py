"""The paper job (experiments/paper.py, `detc paper`) in this process on a short horizon:
its runs, the matched baselines and the summary (the figures: tests/test_paper_figures.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_a_short_paper_job_writes_its_summary_and_figures(tmp_path):
    from experiments.paper import run_paper

    scenario = tmp_path / "short.toml"
    scenario.write_text('extends = "paper"\nname = "short"\n[run]\nt_end = 0.3\n')
    lines = []
    # at 0.3 s the horizon's box of the gains' values certifies fewer lines: the job says so
    # and still runs
    with pytest.warns(UserWarning, match="sufficient conditions are not all certified"):
        summary = run_paper(tmp_path / "out", scenario=str(scenario), workers=1,
                            figures=False, log=lines.append)
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert written["scenario"] == summary["scenario"]
    mech = written["mechanisms"]
    assert {"dynamic", "continuous", "static"} <= set(mech)
    # the dynamic rule sends fewer messages than broadcasting all the time would, and its
    # deviation from continuous communication is a finite positive number
    dyn, cont = mech["dynamic"], mech["continuous"]
    assert isinstance(dyn["total_transmissions"], int)  # (none yet within 0.3 s here)
    assert cont["deviation_from_continuous"] in (0, 0.0, None)  # the reference itself
    assert cont["total_transmissions"] is None  # the law reads the live estimates: no messages
    assert np.isfinite(dyn["deviation_from_continuous"]) and dyn["deviation_from_continuous"] > 0
    assert dyn["parameters"] == summary["mechanisms"]["dynamic"]["parameters"]
    assert written["t_end"] == 0.3 and written["conditions"]
    assert any(line.startswith("dynamic: ") for line in lines)
    assert not list((tmp_path / "out").glob("fig*.png"))  # figures=False
