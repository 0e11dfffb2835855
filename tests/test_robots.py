"""MuJoCo at run time: drive kinematics, sensors, pushes, slip, the plant adapter, video."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_impl import friction_map

from models import Patch, SceneConfig, TerrainConfig
from robots import DriveConfig, PlantConfig, PushConfig, RobotPlant, SensorNoise, force_at
from robots.drive import DriveParams, wheel_speeds, wheels_to_point_velocity
from robots.plant import payload_qpos_address
from robots.sensors import quat_yaw

DRIVE = DriveParams(l=0.2, wheel_radius=0.08, half_track=0.18, max_wheel_speed=15.0)
ZERO_A = ((0.0, 0.0), (0.0, 0.0))


def flat_single(patches=(), **plant_kw) -> RobotPlant:
    """One robot on flat ground with a small payload."""
    scene = SceneConfig(
        n_robots=1,
        start=(-1.5, 0.0),
        goal=(3.0, 0.0),
        terrain=TerrainConfig(amplitude=0.0, patches=tuple(patches)),
        payload_size=(0.5, 0.5, 0.03),
        payload_mass=2.0,
    )
    return RobotPlant(PlantConfig(scene=scene, A=ZERO_A, **plant_kw))


def drive_open_loop(plant, v_of_t, seconds):
    """Apply u = v(t) (A = 0, so v_cmd = u); returns per-step (t, v_cmd, v_true, slip)."""
    out = []
    for _ in range(round(seconds / plant.ctrl_dt)):
        t = plant.time
        v = np.atleast_2d(v_of_t(t))
        plant.measure()
        plant.apply(v)
        plant.advance()
        out.append((t, v[0], plant.velocities()[0], plant.slip_ratio()[0]))
    return out


# -- drive math -----------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    vx=st.floats(-0.8, 0.8),
    vy=st.floats(-0.8, 0.8),
    theta=st.floats(-math.pi, math.pi),
)
def test_wheel_speeds_realise_the_commanded_point_velocity(vx, vy, theta):
    v = np.array([[vx, vy]])
    w, sat = wheel_speeds(v, np.array([theta]), DRIVE)
    assert np.all(np.abs(w) <= DRIVE.max_wheel_speed + 1e-9)
    back = wheels_to_point_velocity(w, np.array([theta]), DRIVE)
    if not sat[0]:
        np.testing.assert_allclose(back, v, atol=1e-12)
    else:  # scaled down along the same direction
        assert np.linalg.norm(back) < np.linalg.norm(v)
        assert abs(back[0, 0] * v[0, 1] - back[0, 1] * v[0, 0]) < 1e-9
        assert back[0] @ v[0] > 0


def test_saturation_flags_only_the_fast_robots():
    v = np.array([[0.5, 0.0], [5.0, 0.0], [0.0, 3.0]])
    w, sat = wheel_speeds(v, np.zeros(3), DRIVE)
    np.testing.assert_array_equal(sat, [False, True, True])
    np.testing.assert_allclose(w[0], [0.5 / 0.08] * 2)
    np.testing.assert_allclose(np.abs(w[1:]).max(axis=1), 15.0)


def test_quat_yaw():
    yaw = np.array([0.0, 0.7, -2.5, math.pi - 1e-9])
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1)
    np.testing.assert_allclose(quat_yaw(q), yaw, atol=1e-9)


# -- sensors and model form -------------------------------------------------------------------
def test_plant_matrices_and_measurement():
    a = 0.3
    scene = SceneConfig(n_robots=3, terrain=TerrainConfig(amplitude=0.0))
    plant = RobotPlant(PlantConfig(scene=scene, A=((-a, 0.0), (0.0, -a))))
    assert (plant.n_agents, plant.n1, plant.n2, plant.m) == (3, 2, 4, 4)
    np.testing.assert_array_equal(plant.C, np.vstack([np.eye(2), -a * np.eye(2)]))
    np.testing.assert_array_equal(plant.E1, np.hstack([np.eye(2), np.zeros((2, 2))]))
    np.testing.assert_array_equal(plant.E2[2:, :2], np.eye(2))
    assert np.count_nonzero(plant.E2) == 2
    u = np.full((3, 2), 0.05)
    plant.measure()
    plant.apply(u)
    plant.advance()
    y = plant.measure()
    np.testing.assert_allclose(y[:, :2], plant.positions() - plant.slots - plant.goal)
    np.testing.assert_allclose(y[:, :2], plant.true_state())
    # A x ~ 1.5 m/s saturates the wheels: the input reported is the one realised
    assert plant.saturated.all()
    np.testing.assert_allclose(y[:, 2:], plant.velocities() - plant.applied_input())
    plant.apply(np.zeros((3, 2)) - y[:, :2] @ plant.A.T)  # v_cmd = 0: no saturation
    assert not plant.saturated.any()
    np.testing.assert_allclose(plant.applied_input(), -y[:, :2] @ plant.A.T)


def test_velocity_is_the_world_velocity_of_the_controlled_point():
    plant = flat_single()
    drive_open_loop(plant, lambda t: [0.3, 0.2], 1.0)  # moving and turning
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, plant.chassis_ids[0], vel, 0)
    np.testing.assert_allclose(plant.velocities()[0], vel[3:5], atol=1e-9)
    xmat = d.xmat[plant.chassis_ids[0]].reshape(3, 3)
    assert plant.headings()[0] == pytest.approx(math.atan2(xmat[1, 0], xmat[0, 0]), abs=1e-9)


def test_sensor_noise_is_seeded():
    def run(seed):
        p = flat_single(noise=SensorNoise(pos_std=0.01, vel_std=0.02), seed=seed)
        return p.measure()

    np.testing.assert_array_equal(run(1), run(1))
    assert np.abs(run(1) - run(2)).max() > 1e-4


# -- tracking on flat ground --------------------------------------------------------------
def test_tracks_forward_speed_and_curve_on_flat_ground():
    plant = flat_single()
    # 0.5 m/s, ramped over 0.5 s; then a left curve of yaw rate 0.5 rad/s
    straight = drive_open_loop(plant, lambda t: [0.5 * min(1.0, t / 0.5), 0.0], 2.0)
    err = [np.linalg.norm(v - vc) for t, vc, v, _ in straight if t > 1.0]
    # Tolerance: 2 % of speed. The servo (kv = 4) and soft contacts leave a few mm/s.
    assert np.mean(err) < 0.01 and np.max(err) < 0.02
    t0 = plant.time

    def curve(t):
        return 0.5 * np.array([np.cos(0.5 * (t - t0)), np.sin(0.5 * (t - t0))])

    bend = drive_open_loop(plant, curve, 3.0)
    err = [np.linalg.norm(v - vc) for t, vc, v, _ in bend if t > t0 + 0.5]
    assert np.mean(err) < 0.01 and np.max(err) < 0.03
    assert plant.status() is None


# -- slip on ice ------------------------------------------------------------------------
def test_wheels_slip_on_ice_and_grip_off_it():
    ramp = lambda t: [0.5 * min(1.0, t / 0.5), 0.0]  # noqa: E731  1 m/s^2 for 0.5 s
    grip = drive_open_loop(flat_single(), ramp, 1.0)
    ice = flat_single(patches=[Patch.ice((0.0, 0.0), half_size=(4.0, 3.0))])
    slide = drive_open_loop(ice, ramp, 1.0)
    np.testing.assert_allclose(ice.wheel_friction(), 0.08)
    s_grip = np.abs([s for *_, s in grip])
    s_ice = np.abs([s for *_, s in slide])
    # traction limit on ice: 0.08 * ~55 N on the wheels ~ 0.4 m/s^2 < the 1 m/s^2 asked
    assert s_ice.mean() > 0.25
    assert s_grip.mean() < 0.03 and s_grip.max() < 0.1
    # and the lumped disturbance sees it: the robot falls behind its command
    assert slide[-1][2][0] < 0.35 < grip[-1][2][0]


# -- pushes -------------------------------------------------------------------------------
def test_force_formula():
    a, w, phi, psi = (
        np.array([10.0, 4.0]),
        np.array([2.0, 0.5]),
        np.array([0.0, 1.0]),
        np.array([0.0, math.pi / 2]),
    )
    f = force_at(0.3, a, w, phi, psi)
    np.testing.assert_allclose(f[0], [10 * math.sin(0.6), 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[1], [0, 4 * math.sin(0.15 + 1.0), 0], atol=1e-12)


def test_applied_force_matches_formula_at_several_times():
    push = PushConfig(
        amplitude=(12.0, 5.0), frequency=(1.5, 3.0), phase=(0.2, -1.0), direction=(0.3, 2.0)
    )
    plant = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=2), push=push, A=ZERO_A))
    amp, freq, ph, dirn = push.arrays(2)
    for _ in range(7):
        t = plant.time
        plant.measure()
        plant.apply(np.zeros((2, 2)))
        plant.advance(0.1)
        applied = plant.data.xfrc_applied[plant.chassis_ids]
        np.testing.assert_allclose(applied[:, :3], force_at(t, amp, freq, ph, dirn), atol=1e-12)
        np.testing.assert_array_equal(applied[:, 3:], 0.0)


def test_ground_truth_disturbance_sees_a_sideways_push_on_ice():
    push = PushConfig(amplitude=8.0, frequency=0.0, phase=math.pi / 2, direction=math.pi / 2)
    plant = flat_single(patches=[Patch.ice((0.0, 0.0), half_size=(4.0, 3.0))], push=push)
    d_hist, v_hist = [], []
    for _ in range(50):
        plant.measure()
        plant.apply(np.zeros((1, 2)))
        plant.advance()
        d_hist.append(plant.ground_truth_disturbance()[0])
        v_hist.append(plant.velocities()[0])
    d_hist = np.array(d_hist)
    assert d_hist[-1, 1] > 0.05  # pushed along +y, sliding on ice
    # consistent with the finite difference: d = p' - (A x + u) and A = 0, u = 0
    assert d_hist[-1, 1] == pytest.approx(0.5 * (v_hist[-1][1] + v_hist[-2][1]), rel=0.05)


# -- validation, status, determinism ---------------------------------------------------------
@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: PlantConfig(ctrl_dt=0.015), "ctrl_dt=0.015 s must be a positive integer multiple"),
        (lambda: PlantConfig(ctrl_dt=0.0), "ctrl_dt"),
        (lambda: PlantConfig(A=((1.0, 2.0),)), "A must be a finite 2 x 2 matrix"),
        (lambda: PlantConfig(push=PushConfig(amplitude=-1.0)), "amplitude must be >= 0"),
        (lambda: PlantConfig(push=PushConfig(amplitude=(1.0, 2.0))), r"shape \(4,\)"),
        (lambda: PlantConfig(push=PushConfig(phase="random")), 'numbers \\[rad\\] or "spread"'),
        (lambda: DriveConfig(kv=-2.0), "kv must be > 0"),
        (lambda: PlantConfig(drive=DriveConfig(kv=50.0)), "too stiff"),
        (lambda: PlantConfig(noise=SensorNoise(pos_std=-1)), "pos_std must be >= 0"),
    ],
)
def test_bad_plant_config_raises_with_message(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_advance_rejects_non_multiple_dt_and_bad_input():
    plant = flat_single()
    with pytest.raises(ValueError, match="multiple of sim_dt"):
        plant.advance(0.003)
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        plant.apply(np.zeros(2))
    with pytest.raises(ValueError, match="not finite"):
        plant.apply(np.array([[np.nan, 0.0]]))


def test_status_detects_failures():
    plant = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=2), A=ZERO_A))
    assert plant.status() is None
    d, m = plant.data, plant.model
    q = m.jnt_qposadr[m.joint("robot1_root").id]
    d.qpos[q + 3 : q + 7] = [0.0, 1.0, 0.0, 0.0]  # on its back
    mujoco.mj_forward(m, d)
    assert "robot 1 tipped over" in plant.status()
    plant.reset()
    qp = payload_qpos_address(m)
    d.qpos[qp : qp + 3] = [0.0, 3.0, 0.0]  # dropped beside the team
    mujoco.mj_forward(m, d)
    mujoco.mj_collision(m, d)
    assert "payload" in plant.status()
    plant.reset()
    d.qvel[0] = np.nan
    assert "non-finite" in plant.status()


def test_same_seed_same_trajectory_and_reset_reproduces():
    cfg = PlantConfig(
        scene=SceneConfig(n_robots=2, seed=4),
        push=PushConfig(amplitude=6.0),
        noise=SensorNoise(pos_std=0.002),
    )

    def rollout(plant):
        ys = []
        for _ in range(25):
            y = plant.measure()
            plant.apply(-0.5 * y[:, :2])
            plant.advance()
            ys.append(y)
        return np.array(ys), plant.positions()

    a, b = RobotPlant(cfg), RobotPlant(cfg)
    ya, pa = rollout(a)
    yb, pb = rollout(b)
    np.testing.assert_array_equal(ya, yb)
    np.testing.assert_array_equal(pa, pb)
    a.reset()
    yc, pc = rollout(a)
    np.testing.assert_array_equal(ya, yc)
    np.testing.assert_array_equal(pa, pc)


def test_flash_and_payload_metrics():
    plant = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=3), A=ZERO_A))
    deck = [plant.model.geom(f"robot{i}_deck").id for i in range(3)]
    before = plant.model.geom_rgba[deck].copy()
    plant.set_flash(np.array([False, True, False]))
    after = plant.model.geom_rgba[deck]
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert not np.allclose(after[1], before[1])
    plant.set_flash(np.zeros(3, bool))
    np.testing.assert_array_equal(plant.model.geom_rgba[deck], before)
    assert plant.payload_tilt_deg() < 5.0
    np.testing.assert_allclose(plant.payload_xy(), plant.config.scene.start, atol=0.02)
    assert plant.payload_goal_distance() == pytest.approx(5.0, abs=0.02)
    assert plant.slip_ratio().shape == (3, 2) and plant.wheel_friction().shape == (3, 2)


# -- video -----------------------------------------------------------------------------------
def test_one_second_video_is_a_valid_mp4(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    from robots.video import VideoWriter

    plant = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=2), A=ZERO_A))
    path = tmp_path / "run.mp4"
    fps = 10
    with VideoWriter(path, plant.model, fps=fps, track_body_ids=plant.chassis_ids) as video:
        for k in range(round(1.0 / plant.ctrl_dt)):
            plant.measure()
            plant.apply(np.tile([0.6, 0.0], (2, 1)))
            plant.advance()
            if k % round(1 / (fps * plant.ctrl_dt)) == 0:
                plant.set_flash(np.array([k % 2 == 0, False]))
                video.add_frame(plant.data, overlay=f"t = {plant.time:.2f} s")
    frames = np.array(imageio.mimread(path))
    assert frames.shape == (fps, 480, 640, 3)
    assert frames.std() > 10  # not blank
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0  # frames differ


# -- fast per-step paths against their plain references --------------------------------------
@settings(max_examples=300, deadline=None)
@given(
    vx=st.floats(-2.0, 2.0), vy=st.floats(-2.0, 2.0), theta=st.floats(-7.0, 7.0),
)
def test_fast_wheel_speeds_match_the_plain_composition(vx, vy, theta):
    from robots.drive import point_velocity_to_unicycle, unicycle_to_wheels, wheel_speeds_fast

    v, th = np.array([[vx, vy], [0.3, -0.1]]), np.array([theta, 0.2])
    w_ref, sat_ref = wheel_speeds(v, th, DRIVE)
    w, peak, sat = wheel_speeds_fast(v, np.stack([np.cos(th), np.sin(th)], 1), DRIVE)
    # the heading's unit vector and elementwise sums instead of the unicycle steps: round-off
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-13 * DRIVE.max_wheel_speed)
    unsat = unicycle_to_wheels(*point_velocity_to_unicycle(v, th, DRIVE.l), DRIVE)
    np.testing.assert_allclose(peak, np.abs(unsat).max(axis=1), rtol=1e-13, atol=1e-13)
    near = np.abs(peak - DRIVE.max_wheel_speed) < 1e-9  # at the limit the flags may differ
    np.testing.assert_array_equal(sat[~near], sat_ref[~near])


def test_plant_heading_force_and_friction_paths_match_their_references():
    """The plant's per-step reads and writes against the plain formulas they replace."""
    from robots.sensors import quat_yaw

    plant = RobotPlant(PlantConfig(
        scene=SceneConfig(n_robots=5, terrain=TerrainConfig(patches=(
            Patch.ice((0.0, 0.0), radius=0.9), Patch.mud((-2.3, 0.2), half_size=(0.4, 0.6))))),
        push=PushConfig(amplitude=7.0, frequency=1.3)))
    rng = np.random.default_rng(2)
    for _ in range(10):
        y = plant.measure()
        plant.apply(-0.4 * y[:, :2] + rng.normal(size=(5, 2)) * 0.2)
        # heading: two 2-term dot products instead of quat_yaw's columns, bit for bit
        d = plant.data
        q = d.qpos[plant.sensors._iq]
        np.testing.assert_array_equal(plant.headings(), quat_yaw(q))
        yaw = quat_yaw(q)  # the heading the drive uses is its unit vector
        np.testing.assert_allclose(plant._measurement()[3],
                                   np.stack([np.cos(yaw), np.sin(yaw)], 1), rtol=0, atol=1e-15)
        # wheel commands: the reference drive composition, to round-off
        w_ref, _ = wheel_speeds(plant.v_cmd, quat_yaw(q), plant.drive)
        np.testing.assert_allclose(d.ctrl[plant._act], w_ref, rtol=0, atol=1e-12)
        t = plant.time
        plant.advance()
        np.testing.assert_array_equal(d.xfrc_applied[plant.chassis_ids, :3],
                                      plant.disturbances.force_at(t))
    xy = np.column_stack([rng.uniform(-3.5, 1.5, 4000), rng.uniform(-1.5, 1.5, 4000)])
    terr = plant.terrain
    mu = terr.friction_at(xy)
    np.testing.assert_array_equal(mu, friction_map(terr, xy))
    assert {0.08, 0.3, 1.0} <= set(np.unique(mu).tolist())


def test_push_phase_accepts_arrays_and_spread():
    np.testing.assert_array_equal(PushConfig(phase=np.array([0.1, 0.2])).arrays(2)[2], [0.1, 0.2])
    np.testing.assert_allclose(PushConfig(phase="spread").arrays(4)[2],
                               [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    # a plant freezes its own copy of the push directions, never the caller's array
    direction = np.array([0.0, 1.0, 2.0, 3.0])
    RobotPlant(PlantConfig(push=PushConfig(amplitude=1.0, direction=direction), settle_time=0.0))
    assert direction.flags.writeable


def test_friction_small_query_path_equals_the_vectorised_one():
    from models.terrain import SMALL_QUERY

    terr = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=2, terrain=TerrainConfig(patches=(
        Patch.ice((0.0, 0.0), radius=0.9), Patch.mud((-2.3, 0.2), half_size=(0.4, 0.6)),
        Patch.ice((-2.0, 0.0), radius=0.5)))))).terrain
    rng = np.random.default_rng(5)
    xy = np.column_stack([rng.uniform(-3.5, 1.5, 3200), rng.uniform(-1.5, 1.5, 3200)])
    big = terr.friction_at(xy)
    small = np.concatenate([terr.friction_at(c) for c in np.split(xy, len(xy) // SMALL_QUERY)])
    np.testing.assert_array_equal(small, big)


def test_drive_heading_and_friction_fast_paths_are_their_formulas_bit_for_bit():
    """The per-step drive, heading and wheel-friction code against the formulas they evaluate,
    written out per robot in Python floats (the same IEEE operations, so the same bits)."""
    from robots.drive import _body_to_wheels, wheel_speeds_fast
    from robots.sensors import _heading

    rng = np.random.default_rng(11)
    n = 9
    v = rng.normal(size=(n, 2)) * 1.2
    th = rng.uniform(-np.pi, np.pi, n)
    h = np.stack([np.cos(th), np.sin(th)], 1)
    R = _body_to_wheels(DRIVE).tolist()
    out = np.empty((n, 2))
    w, peak, sat = wheel_speeds_fast(v, h, DRIVE, out=out)
    assert w is out and sat.any() and not sat.all()
    for i, ((vx, vy), (c, s)) in enumerate(zip(v.tolist(), h.tolist(), strict=True)):
        fwd, side = vx * c + vy * s, vy * c - vx * s
        wl, wr = fwd * R[0][0] + side * R[1][0], fwd * R[0][1] + side * R[1][1]
        pk = max(abs(wl), abs(wr))
        assert peak[i] == pk and sat[i] == (pk > DRIVE.max_wheel_speed)
        if pk > DRIVE.max_wheel_speed:
            f = DRIVE.max_wheel_speed / pk
            wl, wr = wl * f, wr * f
        assert w[i].tolist() == [wl, wr]
    # the heading's unit vector from rows (px, py, x, w, y, z, y, z), a chassis straight up too
    q = rng.normal(size=(n, 4))
    q /= np.sqrt((q * q).sum(1))[:, None]
    q[3] = (0.5, 0.5, 0.5, -0.5)  # the chassis x axis straight up: no yaw, heading (1, 0)
    pq = np.column_stack([rng.normal(size=(n, 2)), q[:, [1, 0, 2, 3, 2, 3]]])
    got = _heading(pq)
    for i, (_, _, x, ww, y, z, _, _) in enumerate(pq.tolist()):
        s, c = (x * y + ww * z) * 2.0, 1.0 - (y * y + z * z) * 2.0
        r = math.sqrt(c * c + s * s)
        if r == 0.0:
            s, c, r = 0.0, 1.0, 1.0
        assert got[i].tolist() == [c / r, s / r]
    assert got[3].tolist() == [1.0, 0.0]


def test_wheel_frictions_written_each_step_are_the_map_under_the_wheels():
    plant = RobotPlant(PlantConfig(scene=SceneConfig(n_robots=3, terrain=TerrainConfig(
        patches=(Patch.mud((-2.2, 0.0), half_size=(0.6, 1.5)),)))))
    d, dist = plant.data, plant.disturbances
    for _ in range(3):
        plant.apply(np.full((3, 2), 0.2))
        plant.advance()
        dist.write_friction(d)
        xy = d.xpos[dist.wheel_body, :2]
        want = friction_map(plant.terrain, xy)
        np.testing.assert_array_equal(plant.model.geom_friction[dist.wheel_geom, 0], want)
        assert plant.terrain.friction_at_flat(xy.ravel().tolist()) == want.tolist()
    assert 0.3 in want.tolist() or 0.4 in want.tolist() or set(want.tolist()) != {1.0}
