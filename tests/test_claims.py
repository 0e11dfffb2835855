"""``detc claims``: the matching rule on hand-made rows, and one tiny real grid."""

from __future__ import annotations

import csv

import pytest

from controllers.errors import ConfigError
from experiments.claims import matched_periodic, run_claims, summarize


def _row(seed, variant, trigger, period, comp, msgs, err, stopped=""):
    return {"seed": seed, "variant": variant, "trigger": trigger, "period": period,
            "compensation": comp, "transmissions": msgs, "rms_consensus_error": err,
            "delivered": True, "stopped": stopped}


def test_matching_takes_the_cheapest_periodic_within_tolerance():
    dyn = _row(0, "dynamic", "dynamic", None, True, 100, 0.020)
    per = [_row(0, "periodic 0.1 s", "periodic", 0.1, True, 400, 0.018),
           _row(0, "periodic 0.2 s", "periodic", 0.2, True, 200, 0.0219),  # within 1.1x
           _row(0, "periodic 0.3 s", "periodic", 0.3, True, 130, 0.0221),  # just outside
           _row(0, "periodic 0.05 s", "periodic", 0.05, True, 90, 0.001, stopped="fell")]
    assert matched_periodic(dyn, per, 1.1)["period"] == 0.2
    assert matched_periodic(dyn, per, 1.2)["period"] == 0.3
    assert matched_periodic(dyn, per[2:], 1.0) is None  # a stopped run never matches
    rows = [dyn, _row(0, "dynamic, no compensation", "dynamic", None, False, 90, 0.05), *per]
    (v,) = summarize(rows, 1.1)
    assert v["compensation_ratio"] == pytest.approx(2.5)
    assert v["message_ratio"] == pytest.approx(2.0)


def test_stopped_runs_and_silent_dynamic_rule_get_honest_verdicts():
    from experiments.claims import markdown

    dyn = _row(0, "dynamic", "dynamic", None, True, 0, 0.020)  # never broadcast
    nocomp = _row(0, "dynamic, no compensation", "dynamic", None, False, 5, 0.05)
    per = _row(0, "periodic 0.2 s", "periodic", 0.2, True, 400, 0.018)
    (v,) = summarize([dyn, nocomp, per], 1.1)
    assert v["message_ratio"] == float("inf") and "inf" in markdown([v], [dyn, nocomp, per],
                                                                    1.1, "t")
    # a dynamic run that stopped early gets no ratios: its error covers a shorter run
    stopped = {**dyn, "transmissions": 50, "stopped": "t = 3.00 s: robot 1 tipped over"}
    (v,) = summarize([stopped, nocomp, per], 1.1)
    assert v["compensation_ratio"] is None and v["message_ratio"] is None
    assert "no verdict: dynamic stopped: t = 3.00 s" in markdown([v], [stopped, nocomp, per],
                                                                 1.1, "t")


def test_claims_needs_a_robot_scenario(tmp_path):
    with pytest.raises(ConfigError, match="needs a robot scenario"):
        run_claims("paper", seeds=[0], periods=[0.5], seconds=1.0, workers=0, out=tmp_path)


def test_a_tiny_grid_writes_rows_and_table(tmp_path):
    verdicts = run_claims("transport", seeds=[0], periods=[0.5], seconds=1.0, workers=0,
                          out=tmp_path, log=lambda *a: None)
    with open(tmp_path / "claims.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["variant"] for r in rows] == ["dynamic", "dynamic, no compensation",
                                            "periodic 0.5 s"]
    # the periodic rule at 0.5 s sends once per robot at t = 0.5 (t = 0 is not counted)
    assert int(rows[2]["transmissions"]) == 4
    assert all(float(r["rms_consensus_error"]) > 0 for r in rows)
    text = (tmp_path / "claims.md").read_text()
    assert "| 0 |" in text and "0.5 s" in text
    assert verdicts[0]["compensation_ratio"] > 0


@pytest.mark.parametrize("kw, match", [
    ({"periods": [0.1, -1.0]}, "periods must be positive"),
    ({"tolerance": 0.5}, "tolerance must be >= 1"),
    ({"seeds": []}, "at least one seed"),
    ({"seconds": 0.03}, "multiple of ctrl_dt"),
    ({"periods": [0.15]}, r"periods \[0.15\] are not multiples of ctrl_dt = 0.02"),
    ({"seeds": [-1]}, "seeds must be integers >= 0"),
])
def test_bad_arguments_fail_before_any_run(tmp_path, kw, match):
    args = {"seeds": [0], "periods": [0.5], "seconds": 1.0, "workers": 0, "out": tmp_path,
            "log": lambda *a: None, **kw}
    with pytest.raises(ConfigError, match=match):
        run_claims("transport", **args)
    assert not (tmp_path / "claims.csv").exists()
