"""Replay of a recorded run (viewer.session.ReplaySession): playing, the recorded poses, old
logs without qpos, and the refusals."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from viewer_fakes import FakeServer, run_pending

from controllers.errors import BadShape, BadValue, MissingKey
from viewer.page import Viewer
from viewer.session import REPLAY_KEYS, ReplaySession, SimSession


@pytest.mark.slow
def test_replay_plays_a_log(recorded_run):
    s = ReplaySession(recorded_run)  # the run folder or its log.npz
    v = Viewer(s, server=FakeServer(), paused=True)
    srv = v.server
    assert s.n == 3 and s.duration > 0.5 and s.note is None
    assert s.batches and "/world/robots/puck" not in srv.nodes
    for _ in range(10):
        s.step()
    v.runner.publish()
    assert v.render_once(now=10.0)
    frame = v.runner.frame
    for node, rows, _bt in v.scene._batch_rows:
        assert np.allclose(node.props["batched_positions"], frame.body_pos[rows], atol=1e-6)
    assert np.array_equal(v.runner.frame.counts, s.log["fire"][:11].sum(axis=0))
    assert len(v.charts.err.props["data"][0]) >= 2
    # the time slider seeks (user events only; our own updates are ignored)
    v.controls.time.user_sets(0.5)
    run_pending(v)
    assert abs(s.t - 0.5) <= s.ctrl_dt
    v.controls.time.props["value"] = 0.9
    v.controls._on_seek(SimpleNamespace(client=None))
    run_pending(v)
    assert abs(s.t - 0.5) <= s.ctrl_dt
    while s.step():
        pass
    assert not s.can_step() and s.t == s.duration


def test_replay_draws_the_recorded_poses(transport_data, recorded_run):
    """The replayed bodies are where the recorded run put them: a live run of the same
    scenario, stepped alongside, has the logged qpos, and its bodies' poses (kinematics of
    that qpos) equal the replay's to round-off."""
    import mujoco

    live = SimSession(transport_data, robots=3)
    s = ReplaySession(recorded_run / "log.npz")
    assert np.array_equal(live.body_ids, s.body_ids)
    m, d = live.model, mujoco.MjData(live.model)
    for k in range(6):
        if k:
            live.step()
            assert np.array_equal(s.log["qpos"][k - 1], live.data.qpos)
        s.seek(live.t)
        assert s.k == k
        d.qpos[:] = live.data.qpos
        mujoco.mj_kinematics(m, d)
        f = s.frame()
        np.testing.assert_allclose(f.body_pos, d.xpos[live.body_ids], rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.body_quat, d.xquat[live.body_ids], rtol=0, atol=1e-12)
        # the live frame's poses lag by the last physics substep only (mj_step's kinematics)
        assert np.max(np.abs(live.frame().body_pos - f.body_pos)) < 2e-3


def test_replay_of_a_log_without_qpos_falls_back_to_markers(recorded_run, tmp_path):
    with np.load(recorded_run / "log.npz") as z:
        old = {k: z[k] for k in z.files if k not in ("qpos", "qvel")}
    np.savez(tmp_path / "log.npz", **old)
    (tmp_path / "summary.json").write_text((recorded_run / "summary.json").read_text())
    s = ReplaySession(tmp_path / "log.npz")
    assert "no qpos" in s.note and not s.batches
    v = Viewer(s, server=FakeServer(), paused=True)
    srv = v.server
    assert "/world/robots/puck" in srv.nodes and "/world/robots/payload" in srv.nodes
    for _ in range(10):
        s.step()
    v.runner.publish()
    assert v.render_once(now=10.0)
    puck = srv.node("/world/robots/puck").props["batched_positions"]
    assert np.allclose(puck[:, :2], s.log["positions"][10], atol=1e-5)
    assert "no qpos" in v.controls.warning.props["content"]


def _copy_run(recorded_run, folder, **changes):
    """The recorded run's log.npz (with ``changes`` of its arrays) and summary in ``folder``."""
    with np.load(recorded_run / "log.npz") as z:
        log = {k: z[k] for k in z.files}
    np.savez(folder / "log.npz", **{**log, **changes})
    (folder / "summary.json").write_text((recorded_run / "summary.json").read_text())
    return folder / "log.npz"


def test_replay_refuses_a_qpos_of_another_model(recorded_run, tmp_path):
    with np.load(recorded_run / "log.npz") as z:
        qpos = z["qpos"]
    with pytest.raises(BadShape):
        ReplaySession(_copy_run(recorded_run, tmp_path, qpos=qpos[:, :-1]))


def test_replay_errors_are_clear(recorded_run, tmp_path):
    with pytest.raises(BadValue):  # no such file
        ReplaySession(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(BadValue):
        ReplaySession(tmp_path / "junk.npz")
    np.savez(tmp_path / "log.npz", t=np.zeros(3))
    with pytest.raises(MissingKey) as refusal:
        ReplaySession(tmp_path / "log.npz")
    assert "positions, x0, fire" in str(refusal.value)  # it names what is missing
    with pytest.raises(BadValue):
        ReplaySession(recorded_run, robots=4)  # the log has 3
    with np.load(recorded_run / "log.npz") as z:
        empty = {k: z[k][:0] for k in REPLAY_KEYS}
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    with pytest.raises(BadValue):
        ReplaySession(_copy_run(recorded_run, empty_dir, **empty))


def test_replay_charts_the_runs_own_consensus_error(recorded_run):
    """The replay's error chart is the run's consensus error (robots.result.consensus_error):
    at the last step it equals summary.json's final errors, and |x_i - x0| robot by robot."""
    import json
    import math

    s = ReplaySession(recorded_run)
    s.seek(s.duration)
    err = s.chart_data()["err"][-1]
    summary = json.loads((recorded_run / "summary.json").read_text())
    np.testing.assert_array_equal(err, [r["final_consensus_error"] for r in summary["robots"]])
    x, x0 = s.log["x_true"][-1], s.log["x0"][-1]
    plain = [math.hypot(*(x[i] - x0)) for i in range(s.n)]
    np.testing.assert_allclose(err, plain, rtol=1e-14, atol=0)
