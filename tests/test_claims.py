"""``detc claims``: the matching rule and the verdicts on hand-made rows, and one tiny real grid."""

from __future__ import annotations

import csv

import pytest

from controllers.errors import BadValue, ConfigError, UnknownName
from controllers.network.holds import HOLD_NAMES
from experiments.claims import markdown, matched_clock, run_claims, verdicts


def _row(seed, variant, trigger, hold, period, msgs, err, comp=True, stopped=""):
    return {"seed": seed, "variant": variant, "trigger": trigger, "hold": hold,
            "period": period, "compensation": comp, "transmissions": msgs,
            "rms_consensus_error": err, "delivered": True, "stopped": stopped}


def _clock(seed, hold, period, msgs, err, stopped=""):
    return _row(seed, f"periodic {period:g} s, {hold}", "periodic", hold, period, msgs, err,
                stopped=stopped)


def test_matching_takes_the_cheapest_clock_within_tolerance():
    dyn = _row(0, "dynamic", "dynamic", "model", None, 100, 0.020)
    per = [_clock(0, "model", 0.1, 400, 0.018),
           _clock(0, "model", 0.2, 200, 0.0219),  # within 1.1x
           _clock(0, "model", 0.3, 130, 0.0221),  # just outside
           _clock(0, "model", 0.05, 90, 0.001, stopped="fell")]
    assert matched_clock(dyn, per, 1.1)["period"] == 0.2
    assert matched_clock(dyn, per, 1.2)["period"] == 0.3
    assert matched_clock(dyn, per[2:], 1.0) is None  # a stopped run never matches


def _seed_rows(seed=0, dyn_msgs=60, dyn_err=0.030):
    return [_row(seed, "dynamic", "dynamic", "model", None, dyn_msgs, dyn_err),
            _row(seed, "dynamic, no compensation", "dynamic", "model", None, 50, 0.060,
                 comp=False),
            _row(seed, "dynamic, zoh", "dynamic", "zoh", None, 300, 0.028),
            _row(seed, "static", "static", "model", None, 90, 0.040),
            _row(seed, "relative", "relative", "model", None, 500, 0.020),
            _clock(seed, "zoh", 0.1, 800, 0.028), _clock(seed, "zoh", 0.2, 400, 0.032),
            _clock(seed, "model", 0.1, 800, 0.025), _clock(seed, "model", 0.2, 400, 0.030),
            _clock(seed, "model", 0.4, 200, 0.041), _clock(seed, "model", 0.8, 100, 0.2)]


def test_verdicts_a_b_c_from_rows():
    (v,) = verdicts(_seed_rows(), 1.1, "model")
    assert v["compensation_ratio"] == pytest.approx(2.0)
    # (a): 60 of the 10 Hz zoh clock's 800 messages at 0.030 / 0.028 of its error
    assert v["share_of_10hz"] == pytest.approx(0.075)
    assert v["error_vs_10hz"] == pytest.approx(0.030 / 0.028)
    assert v["a_met"] is True
    assert v["zoh_match"]["period"] == 0.2 and v["zoh_ratio"] == pytest.approx(400 / 60)
    # (b): the cheapest model clock within 1.1 x 0.030 is 0.2 s
    assert v["same_match"]["period"] == 0.2 and v["same_ratio"] == pytest.approx(400 / 60)
    # (c): static at 0.040 -> the 0.4 s clock (0.041 <= 0.044); relative at 0.020 -> none
    assert v["others"]["static"]["match"]["period"] == 0.4
    assert v["others"]["static"]["ratio"] == pytest.approx(200 / 90)
    assert v["others"]["relative"]["match"] is None
    text = markdown([v], _seed_rows(), 1.1, "t")
    assert "on 1, and on 0 more no model clock tried reaches its error" in text
    assert "(a) met" in text and "| 0 |" in text and "7.5%" in text
    assert "none within tolerance" in text  # the relative rule's missing match is said


def test_a_fails_when_the_error_is_too_large_or_the_share_too_high():
    (v,) = verdicts(_seed_rows(dyn_err=0.040), 1.1, "model")
    assert v["a_met"] is False  # 0.040 / 0.028 > 1.1
    (v,) = verdicts(_seed_rows(dyn_msgs=100), 1.1, "model")
    assert v["a_met"] is False  # 100 / 800 > 10 %


def test_stopped_runs_and_silent_dynamic_rule_get_honest_verdicts():
    rows = _seed_rows(dyn_msgs=0)  # never broadcast
    (v,) = verdicts(rows, 1.1, "model")
    assert v["same_ratio"] == float("inf")
    assert "the rule sent none" in markdown([v], rows, 1.1, "t")
    # a dynamic run that stopped early gets no verdicts: its error covers a shorter run
    rows[0] = {**rows[0], "transmissions": 50, "stopped": "t = 3.00 s: robot 1 tipped over"}
    (v,) = verdicts(rows, 1.1, "model")
    assert v["compensation_ratio"] is None and v["same_ratio"] is None and v["a_met"] is None
    assert "no verdict: dynamic stopped: t = 3.00 s" in markdown([v], rows, 1.1, "t")


def test_claims_needs_a_robot_scenario(tmp_path):
    with pytest.raises(BadValue, match="needs a robot scenario"):
        run_claims("paper", seeds=[0], periods=[0.5], seconds=1.0, workers=0, out=tmp_path)


def test_a_tiny_grid_writes_rows_and_table(tmp_path):
    verdicts = run_claims("transport", seeds=[0], periods=[0.5], zoh_periods=[0.5],
                          seconds=1.0, workers=0, out=tmp_path, log=lambda *a: None)
    with open(tmp_path / "claims.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["variant"], r["hold"]) for r in rows] == [
        ("dynamic", "closed"), ("dynamic, no compensation", "closed"), ("dynamic, zoh", "zoh"),
        ("static", "closed"), ("relative", "closed"), ("periodic 0.1 s, zoh", "zoh"),
        ("periodic 0.5 s, zoh", "zoh"), ("periodic 0.5 s, closed", "closed")]
    # the periodic rule at 0.5 s sends once per robot at t = 0.5 (t = 0 is not counted),
    # whatever the hold; 10 Hz sends at t = 0.1 ... 0.9 (the last step starts at 0.98 s)
    assert [int(r["transmissions"]) for r in rows[5:]] == [36, 4, 4]
    assert all(float(r["rms_consensus_error"]) > 0 for r in rows)
    text = (tmp_path / "claims.md").read_text()
    assert "| 0 |" in text and "periodic 0.5 s, closed" in text
    assert ("event rules with the closed hold, dwell dynamic 0.5 s, static 0.5 s, relative "
            "0.5 s, also in the zoh variant" in text.splitlines()[0])
    assert verdicts[0]["compensation_ratio"] > 0 and verdicts[0]["clock_10hz"] is not None


@pytest.mark.parametrize("kw, kind, names", [
    ({"periods": [0.1, -1.0]}, BadValue, "periods"),
    ({"zoh_periods": [float("nan")]}, BadValue, "zoh periods"),
    ({"tolerance": 0.5}, BadValue, "tolerance"),
    ({"seeds": []}, BadValue, "seed"),
    ({"seconds": 0.03}, ConfigError, "multiple of ctrl_dt"),
    ({"periods": [0.15]}, BadValue, "not multiples of ctrl_dt = 0.02"),
    ({"seeds": [-1]}, BadValue, "seeds"),
    ({"hold": "foh"}, UnknownName, "'foh'"),
    ({"seeds": [0, 1, 0]}, BadValue, "seeds repeat [0]"),
    ({"zoh_periods": [0.2, 0.2]}, BadValue, "zoh periods repeat [0.2]"),
])
def test_bad_arguments_fail_before_any_run(tmp_path, kw, kind, names):
    args = {"seeds": [0], "periods": [0.5], "seconds": 1.0, "workers": 0, "out": tmp_path,
            "log": lambda *a: None, **kw}
    with pytest.raises(kind) as exc:
        run_claims("transport", **args)
    assert names in str(exc.value)  # the argument and, where it is the point, the rule
    if kind is UnknownName:
        assert exc.value.name == "foh" and exc.value.valid == HOLD_NAMES
    assert not (tmp_path / "claims.csv").exists()
