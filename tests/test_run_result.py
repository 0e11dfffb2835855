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
    from controllers.sim.loop import stack_records

    plain = stack_records(rows)
    got = log.arrays()
    assert list(got) == list(plain)
    for k in plain:
        np.testing.assert_array_equal(got[k], plain[k])


def test_a_rules_record_is_every_parameter_it_runs_with_in_one_order():
    from controllers.triggers import make_trigger, parameter_names, parameter_values

    dyn = make_trigger("dynamic", 3, xi=[1.0, 2.0, 3.0], alpha=0.5, dwell=0.1)
    record = parameter_values(dyn)
    assert list(record) == list(parameter_names("dynamic"))  # dwell last, as in summary.json
    assert record["xi"] == [1.0, 2.0, 3.0]
    assert record["eta0"] == [1.0, 1.0, 1.0]  # a default, one per agent as the rule holds it
    assert record["alpha"] == 0.5 and record["dwell"] == 0.1 and record["r1"] == -1.0
    assert json.loads(json.dumps(record)) == record
    assert parameter_values(make_trigger("static", 2, threshold=0.01)) == {
        "threshold": 0.01, "dwell": 0.0}
    assert parameter_values(make_trigger("periodic", 2, period=0.2)) == {"period": 0.2}
    assert parameter_values(make_trigger("continuous", 2)) == {}


def test_the_digest_is_that_of_the_written_log_stable_per_seed_and_follows_the_trajectory(
        tmp_path):
    from robots.result import log_digest, run_versions

    def run(seed, out):
        sc = load_robot_scenario("transport", robots=3, seconds=0.4, seed=seed)
        run_robots(sc, out, video=False, progress=False, figures=False)
        return json.loads((out / "summary.json").read_text())

    first, again = run(0, tmp_path / "a"), run(0, tmp_path / "b")
    other = run(1, tmp_path / "c")
    assert first["digest"].startswith("sha256:") and len(first["digest"]) == 7 + 64
    assert first["digest"] == again["digest"]  # the same seed, the same run bit for bit
    assert other["digest"] != first["digest"]  # another terrain, another trajectory
    with np.load(tmp_path / "a" / "log.npz") as z:  # the digest is that of log.npz's arrays
        assert log_digest(dict(z)) == first["digest"]
    assert first["versions"] == run_versions()
    assert set(first["versions"]) == {"python", "numpy", "scipy", "mujoco"}


def test_the_digest_sees_every_value_dtype_shape_and_name_and_not_the_memory_layout():
    from robots.result import log_digest

    rng = np.random.default_rng(0)
    log = {"t": np.arange(6.0), "x": rng.normal(size=(6, 2)), "fire": np.zeros((6, 2), bool)}
    d = log_digest(log)
    assert log_digest(dict(reversed(list(log.items())))) == d  # sorted by name
    # the same values in another layout or byte order: the same digest
    assert log_digest({**log, "x": np.asfortranarray(log["x"])}) == d
    assert log_digest({**log, "x": log["x"].astype(">f8")}) == d
    bumped = log["x"].copy()
    bumped[3, 1] = np.nextafter(bumped[3, 1], np.inf)  # one last bit
    changed = [{**log, "x": bumped}, {**log, "x": log["x"].reshape(2, 6)},
               {**log, "t": log["t"].astype(np.float32)}, {"time": log["t"], "x": log["x"],
                                                           "fire": log["fire"]},
               {**log, "extra": np.zeros(0)}]
    digests = {log_digest(c) for c in changed}
    assert d not in digests and len(digests) == len(changed)
