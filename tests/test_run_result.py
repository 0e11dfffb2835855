"""One result per robot run: summary.json, the sweep's row and the claims' row agree."""

from __future__ import annotations

import json

import numpy as np

from experiments.claims import claims_row
from experiments.sweep.tasks import robot_metrics
from robots.run import run_robots
from scenarios import json_safe
from scenarios.robots import load_robot_scenario


def test_summary_sweep_row_and_claims_row_of_one_run_agree(tmp_path):
    sc = load_robot_scenario("transport", seconds=1.0, seed=0, mechanism="periodic")
    result = run_robots(sc, tmp_path, video=False, progress=False, figures=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == json.loads(json.dumps(json_safe(result.summary())))
    sweep = robot_metrics(result)
    claims = claims_row({"seed": 0, "variant": "periodic", "trigger": "periodic",
                         "period": None, "compensation": True}, result)
    team, pay = summary["team"], summary["payload"]
    assert team["transmissions_total"] == sum(r["transmissions"] for r in summary["robots"])
    assert sweep["transmissions_total"] == claims["transmissions"] == team["transmissions_total"]
    assert team["transmissions_total"] > 0
    assert (sweep["rms_consensus_error"] == claims["rms_consensus_error"]
            == team["rms_consensus_error"])
    assert (sweep["rms_disturbance_estimation_error"]
            == claims["rms_disturbance_estimation_error"]
            == team["rms_disturbance_estimation_error"])
    assert sweep["payload_delivered"] is claims["delivered"] is pay["delivered"]
    assert (sweep["payload_distance_to_goal_m"] == claims["final_distance_to_goal_m"]
            == pay["final_distance_to_goal_m"])
    assert sweep["final_consensus_error"] == max(r["final_consensus_error"]
                                                 for r in summary["robots"])
    assert json.loads(sweep["trigger_parameters"]) == summary["trigger_parameters"]
    assert claims["stopped"] == "" and summary["stopped"] is None


def test_copies_are_counted_per_link_sent_and_delivered(tmp_path):
    # ring of 4: each robot hears its two neighbours; with 30 % loss some copies are lost
    sc = load_robot_scenario("transport", seconds=1.0, seed=0, mechanism="periodic",
                        network={"loss": 0.3})
    result = run_robots(sc, tmp_path, video=False, progress=False, figures=False)
    sent = {r.robot: r.transmissions for r in result.robots}
    for r in result.robots:
        assert set(r.copies_heard_from) == {str((r.robot - 1) % 4), str((r.robot + 1) % 4)}
        assert sum(r.copies_heard_from.values()) == r.copies_heard
        # a receiver hears at most what its neighbour sent (t = 0 is not counted as sent)
        for j, heard in r.copies_heard_from.items():
            assert 0 <= heard <= sent[int(j)] + 1
    team = result.team
    assert team.copies_sent == 2 * team.transmissions_total
    assert 0 < team.copies_delivered < team.copies_sent + 8
    assert sum(r.copies_heard for r in result.robots) == team.copies_delivered
    assert team.copies_delivered < 0.9 * team.copies_sent  # the losses show


def test_the_log_stacks_in_chunks_and_gives_the_rows_back_in_order():
    from robots.run import Log, build
    from robots.step import step_once

    sc = load_robot_scenario("transport", robots=2, seconds=1.0, seed=0)
    plant, loop = build(sc)
    rows, log = [], Log()
    log.CHUNK = 7  # several chunks and a tail in 1 s (50 steps)
    for _ in range(50):
        row = step_once(plant, loop).row
        rows.append(row)
        log.append(row)
    assert len(log) == 50 and log.nbytes > 0
    from controllers.loop import stack_records

    plain = stack_records(rows)
    got = log.arrays()
    assert list(got) == list(plain)
    for k in plain:
        np.testing.assert_array_equal(got[k], plain[k])


def test_a_rules_record_is_every_parameter_it_runs_with_in_one_order():
    from controllers.triggers import make_trigger, trigger_parameters, trigger_params

    dyn = make_trigger("dynamic", 3, xi=[1.0, 2.0, 3.0], alpha=0.5, dwell=0.1)
    record = trigger_parameters(dyn)
    assert list(record) == list(trigger_params("dynamic"))  # dwell last, as in summary.json
    assert record["xi"] == [1.0, 2.0, 3.0]
    assert record["eta0"] == [1.0, 1.0, 1.0]  # a default, one per agent as the rule holds it
    assert record["alpha"] == 0.5 and record["dwell"] == 0.1 and record["r1"] == -1.0
    assert json.loads(json.dumps(record)) == record
    assert trigger_parameters(make_trigger("static", 2, threshold=0.01)) == {
        "threshold": 0.01, "dwell": 0.0}
    assert trigger_parameters(make_trigger("periodic", 2, period=0.2)) == {"period": 0.2}
    assert trigger_parameters(make_trigger("continuous", 2)) == {}
