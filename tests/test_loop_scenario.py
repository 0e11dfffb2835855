"""The ``loop`` scenario (A = omega J: the team carries the payload round the goal) and the
triggers figure that shows the disturbance."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

import scenarios
from controllers.errors import ConfigError
from controllers.model.leader import Leader
from controllers.theorems.conditions import leader_note
from models import Patch
from models.plant_config import PushConfig
from robots.disturbances import force_at, patch_under, push_peaks
from robots.figures import draw_triggers
from robots.run import run_robots
from scenarios.robots import load_robot_scenario, parse


def test_loop_parses_and_its_leader_circles_the_goal():
    sc = load_robot_scenario("loop")
    w = sc.leader_omega
    np.testing.assert_array_equal(sc.system.A, w * np.array([[0.0, -1.0], [1.0, 0.0]]))
    np.testing.assert_array_equal(sc.system.C[2:], sc.system.A)  # C = [I; A] follows A
    radius, limit = sc.plant_config.scene.circle_limit()
    assert radius == pytest.approx(1.8) and radius < limit
    leader = Leader(sc.system.A, sc.leader_start)
    ts = np.linspace(0.0, sc.seconds, 37)
    x0 = np.array([leader(t) for t in ts])
    np.testing.assert_allclose(np.linalg.norm(x0, axis=1), radius, rtol=1e-12)
    # counter-clockwise, several laps in the run
    assert x0[1, 1] > 0 and w * sc.seconds / (2 * math.pi) >= 2.9
    # the transport it extends keeps its converging leader
    assert load_robot_scenario("transport").leader_omega is None
    assert "not Hurwitz" in leader_note(sc.system.A)
    assert leader_note(load_robot_scenario("transport").system.A) is None


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["leader"].update(a=0.2), r"\[leader\] gives a and omega"),
    (lambda d: d["leader"].update(A=[[0.0, -1.0], [1.0, 0.0]]), r"gives A and omega"),
    (lambda d: d["leader"].update(omega=float("nan")), r"\[leader\] omega must be finite"),
    (lambda d: d["leader"].update(omega=float("inf")), r"\[leader\] omega must be finite"),
    (lambda d: d["leader"].update(omega="fast"), r"\[leader\] omega must be a number"),
    (lambda d: d["scene"].update(start=[1.7, 1.7]),  # on the terrain, its circle is not
     r"radius 2\.404 m .* only up to radius 2\.344 m"),
    # the leader's offset counts: its circle has radius |start - goal + offset|; on a
    # 2.7 m terrain the limit is 2.7 - 0.856 (payload half diagonal) = 1.844 m
    (lambda d: (d["leader"].update(offset=[0.0, 0.6]), d["terrain"].update(half_size=[2.7, 2.7])),
     r"radius 1\.897 m .* up to radius 1\.844 m"),
])
def test_bad_loops_fail_before_the_run(edit, match):
    data = scenarios.load("loop")
    edit(data)
    with pytest.raises(ConfigError, match=match):
        parse(data)


def test_a_variant_that_picks_another_leader_drops_the_base_one(tmp_path):
    (tmp_path / "v.toml").write_text('extends = "loop"\n[leader]\na = 0.3\n')
    sc = load_robot_scenario(str(tmp_path / "v.toml"))
    assert sc.leader_omega is None
    np.testing.assert_array_equal(sc.system.A, -0.3 * np.eye(2))


@pytest.mark.slow
def test_on_the_loop_the_model_hold_talks_far_less_than_the_zero_order_hold(tmp_path):
    """3 s of the loop, seed 0: measured 2 messages under the model hold against 67 under
    ZOH, at RMS errors 0.019 and 0.015 m (over the 90 s run the model hold's error is the
    smaller one, 0.048 against 0.117 m: ZOH's lag grows with the laps). The test asks for a
    fifth of the messages, the payload carried with both, and at most twice the error."""
    out = {}
    for hold in ("zoh", "model"):
        data = scenarios.load("loop")
        data["trigger"]["dynamic"]["dwell"] = 0.0  # the holds compared on the rule itself
        sc = parse(data, seconds=3.0, hold=hold)
        out[hold] = run_robots(sc, tmp_path / hold, video=False, progress=False,
                                  figures=hold == "model")
        assert out[hold].stopped is None and out[hold].payload.target == "leader"
    z, m = out["zoh"].team, out["model"].team
    assert m.transmissions_total <= 0.2 * z.transmissions_total, (m, z)
    assert m.rms_consensus_error <= 2 * z.rms_consensus_error
    assert out["model"].payload.delivered
    assert (tmp_path / "model" / "triggers.png").stat().st_size > 1000


def test_push_peaks_are_where_the_push_is_largest():
    cfg = PushConfig(amplitude=10.0, frequency=0.6, phase=[0.0, 1.0], direction=0.0)
    a, w, phi, psi = cfg.arrays(2)
    peaks = push_peaks(cfg, 2, 20.0)
    for i, ts in enumerate(peaks):
        assert len(ts) == 4 and ts.min() >= 0 and ts.max() <= 20.0
        f = np.array([np.linalg.norm(force_at(t, a, w, phi, psi)[i]) for t in ts])
        np.testing.assert_allclose(f, 10.0)
    assert [len(p) for p in push_peaks(PushConfig(amplitude=0.0), 2, 20.0)] == [0, 0]


def test_triggers_figure_shades_the_patches_and_marks_the_gust():
    t = np.arange(0.0, 4.0, 0.02)
    wf = np.ones((len(t), 2, 2))
    mud, ice = Patch("mud", (0.0, 0.0), radius=1.0, friction=0.4), Patch.ice((3, 0), 1.0)
    wf[(t >= 1.0) & (t < 2.0), 0, 1] = 0.4   # robot 0: one wheel on the mud for 1 s
    wf[(t >= 2.5) & (t < 3.0), 1, :] = 0.08  # robot 1: on the ice for 0.5 s
    np.testing.assert_array_equal(patch_under(wf, [0.4, 0.08], 1.0)[[0, 60, 130]],
                                  [[-1, -1], [0, -1], [-1, 1]])
    fig, ax = plt.subplots()
    draw_triggers(ax, t, [[0.0, 1.2, 1.5], [0.0, 2.6]], patches=(mud, ice), base_friction=1.0,
                  wheel_friction=wf, gust_peaks=[np.array([2.6]), np.array([2.6])])
    shades = {c.get_label(): c.get_paths()[0].get_extents() for c in ax.collections
              if c.get_label().startswith("on ")}
    plt.close(fig)
    assert set(shades) == {"on mud (friction 0.4)", "on ice (friction 0.08)"}
    box = shades["on mud (friction 0.4)"]
    assert (box.x0, box.x1) == pytest.approx((1.0, 2.0)) and -0.5 < box.y0 < box.y1 < 0.5
    box = shades["on ice (friction 0.08)"]
    assert (box.x0, box.x1) == pytest.approx((2.5, 3.0)) and 0.5 < box.y0 < box.y1 < 1.5
    gust = [ln for ln in ax.lines if ln.get_label().startswith("gust")]
    assert len(gust) == 2 and list(gust[0].get_xdata()) == [2.6]
