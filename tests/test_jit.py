"""The compiled kernels (controllers/kernels/) against the numpy and Python-float code they stand
in for, bit for bit: each kernel as plain Python and compiled, and whole rollouts with the
kernels on and off.

Bit for bit means equal bytes (so the sign of a zero and a NaN's place count), not close.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from reference_impl import friction_map

from controllers import kernels
from controllers.kernels import observer as observer_kernels
from controllers.kernels.holds import pair_kernel
from controllers.kernels.rows import diff_row_sq, small_matrix_row
from controllers.model.leader import Leader
from controllers.network.holds import ClosedLoopHold
from controllers.portable import SmallMatrix
from controllers.sim.loop import _row_sq
from robots import small_team


def same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def both(func):
    """The kernel as plain Python and compiled."""
    return [func, kernels.compiled(func)]


def test_the_switch_turns_every_kernel_off(monkeypatch, capsys):
    monkeypatch.setenv(kernels.ENV, "0")
    monkeypatch.setattr(kernels, "_said_off", False)
    assert not kernels.enabled() and kernels.compiled(diff_row_sq) is None
    assert kernels.compiled(observer_kernels.observer_rk4) is None
    assert not kernels.enabled()  # said once per process
    assert capsys.readouterr().err.count("compiled kernels off (DETC_JIT=0)") == 1
    monkeypatch.setenv(kernels.ENV, "1")
    assert kernels.enabled() and kernels.compiled(diff_row_sq) is kernels.compiled(diff_row_sq)
    with kernels.turned_off():
        assert not kernels.enabled()
    assert kernels.enabled()
    monkeypatch.delenv(kernels.ENV)
    with pytest.raises(RuntimeError), kernels.turned_off():
        raise RuntimeError
    assert kernels.ENV not in os.environ and kernels.enabled()


def test_a_broken_numba_is_an_error_that_names_it(monkeypatch):
    """numba is required: where it cannot be imported, asking for a kernel says so (and how to
    run without), instead of silently taking the slow path."""
    import sys

    monkeypatch.setenv(kernels.ENV, "1")
    monkeypatch.setattr(kernels, "_numba", None)
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    with pytest.raises(kernels.KernelsUnavailable, match="numba cannot be imported.*DETC_JIT=0"):
        kernels.compiled(diff_row_sq)


def test_every_twin_is_a_subclass_that_only_the_exact_class_gets():
    """kernels.fast gives the built-in classes their twins and leaves a subclass (a user's own
    rule) on its plain methods."""
    from controllers.triggers import DynamicTrigger

    class Mine(DynamicTrigger):
        pass

    assert type(kernels.fast(Mine(2))) is Mine
    tr = kernels.fast(DynamicTrigger(2))
    assert type(tr) is not DynamicTrigger and isinstance(tr, DynamicTrigger)
    assert kernels.fast(tr) is tr  # a twin has no twin of its own
    for plain, twin in kernels._TWINS.items():
        assert issubclass(twin, plain) and twin.__module__.startswith("controllers.kernels.")


@pytest.mark.parametrize("n1", [1, 2, 3])
def test_error_squares_are_the_row_sums_of_the_difference(n1):
    rng = np.random.default_rng(n1)
    a, b = rng.normal(size=(6, n1)), rng.normal(size=(6, n1))
    a[0], b[0] = -0.0, 0.0  # a zero difference
    a[1, 0] = np.nan
    a = np.asfortranarray(a)  # the observer's xhat is a transposed view
    want = _row_sq(a - b)
    for f in both(diff_row_sq):
        out = np.empty(6)
        f(a, b, out)
        assert same(out, want)


@pytest.mark.parametrize("M", [np.diag([-0.2, 0.5]), [[0.0, 1.0], [1.0, 0.0]],
                               [[1.0, 0.0], [2.0, 0.0]], [[0.3, -1.0], [0.0, 2.5]]])
def test_one_row_product_is_small_matrix_rows(M):
    sm = SmallMatrix(M)
    x = np.array([-0.0, 1.7]), np.array([3.0, -2.0])
    for f in both(small_matrix_row):
        for row in x:
            want = np.array(sm.rows([row.tolist()])[0])
            out = np.empty(2)
            f(row, *sm.term_arrays(), out)
            assert same(out, want)


def test_the_leader_is_the_same_with_and_without_kernels(monkeypatch):
    A = np.array([[-0.2, 0.1], [0.0, -0.3]])
    runs = []
    for flag in ("1", "0"):
        monkeypatch.setenv(kernels.ENV, flag)
        lead = kernels.fast(Leader(A, [1.0, -2.0]))
        runs.append([lead(0.02 * k) for k in range(50)] + [lead(0.98), lead(0.5)])
    plain = Leader(A, [1.0, -2.0])  # the equation file's leader
    runs.append([plain(0.02 * k) for k in range(50)] + [plain(0.98), plain(0.5)])
    for a, b, c in zip(*runs, strict=True):
        assert same(a, b) and same(a, c)


def _graph_gains(n):
    from controllers.graphs.graph import Graph
    from controllers.model.gains import CouplingGains
    adj = np.zeros((n, n))
    for i in range(n):
        adj[i, (i + 1) % n] = adj[(i + 1) % n, i] = 1.0
    return Graph(adj, np.r_[1.0, np.zeros(n - 1)]), CouplingGains([1.5] * n)


@pytest.mark.parametrize("A", [-0.2 * np.eye(2), [[0.0, 1.0], [0.0, 0.0]],
                               [[-0.1, 0.4], [0.2, -0.3]]])
def test_hold_pair_step_is_the_numpy_step(monkeypatch, A):
    rng = np.random.default_rng(3)
    graph, gains = _graph_gains(5)
    values, pull = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    values[2] = pull[2] = -0.0
    fns = both(pair_kernel)
    monkeypatch.setenv(kernels.ENV, "0")
    ref = ClosedLoopHold(np.asarray(A, float), graph, gains)
    v0, p0 = values.copy(), pull.copy()
    ref.propagate_pair_inplace(v0, p0, 0.0, 0.02)
    phi_t = ref.transition_t(0.02)
    for f in fns:
        v1, p1 = values.copy(), pull.copy()
        f(v1, p1, ref.decay(0.0, 0.02), *phi_t.term_arrays())
        assert same(v1, v0) and same(p1, p0)
    monkeypatch.setenv(kernels.ENV, "1")
    hold = kernels.fast(ClosedLoopHold(np.asarray(A, float), graph, gains))
    assert hold._pair_kernel is not None
    v2, p2 = values.copy(), pull.copy()
    hold.propagate_pair_inplace(v2, p2, 0.0, 0.02)
    assert same(v2, v0) and same(p2, p0)


def test_measure_and_apply_kernels_are_the_small_team_rows():
    """The plant's compiled reading and command against robots.small_team's Python floats,
    with a chassis straight up (no yaw), robots that saturate and robots that do not."""
    rng = np.random.default_rng(5)
    n = 6
    q = rng.normal(size=(n, 4))
    q /= np.sqrt((q * q).sum(1))[:, None]
    q[2] = (0.5, 0.5, 0.5, -0.5)
    qpos = np.concatenate([np.r_[rng.normal(size=3), qi] for qi in q])  # free joints
    qvel = rng.normal(size=6 * n)
    qa, va = 7 * np.arange(n), 6 * np.arange(n)
    ipq = qa[:, None] + np.array([0, 1, 4, 3, 5, 6, 5, 6])
    iv = va[:, None] + np.arange(2)
    idx = np.hstack([ipq, iv]).astype(np.int64)
    offset, u_prev = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    pq = qpos[ipq].tolist()
    p = [row[:2] for row in pq]
    x = [[a - c, b - d] for (a, b), (c, d) in zip(p, offset.tolist(), strict=True)]
    heading = small_team.headings(pq)
    v = qvel[iv].tolist()
    y = [[*xr, vr[0] - ur[0], vr[1] - ur[1]] for xr, vr, ur in zip(x, v, u_prev.tolist(),
                                                                  strict=True)]
    AT = SmallMatrix(np.array([[-0.2, 0.05], [0.0, -0.2]]).T)
    R = np.array([[10.0, 10.0], [-3.0, 3.0]])
    u = rng.normal(size=(n, 2)) * 2.0
    u[1] = (0.0, -0.0)
    u[4:] *= 10.0  # these two saturate
    ax = AT.rows(x)
    v_cmd = [[a + b for a, b in zip(ar, ur, strict=True)] for ar, ur in zip(ax, u.tolist(),
                                                                            strict=True)]
    w, peak, sat = small_team.wheel_commands(v_cmd, heading, R.tolist(), 20.0)
    applied = small_team.applied_rows(v_cmd, ax, w, peak, sat)
    assert any(sat) and not all(sat)
    for fm, fa in zip(both(small_team.measure_kernel), both(small_team.apply_kernel),
                      strict=True):
        out = np.empty((n, 12))
        fm(qpos, qvel, idx, offset, u_prev, out)
        assert same(out[:, :2], np.array(p)) and same(out[:, 2:4], np.array(v))
        assert same(out[:, 4:6], np.array(heading)) and same(out[:, 6:8], np.array(x))
        assert same(out[:, 8:], np.array(y))
        wheels, res = np.empty((n, 2)), np.empty((n, 5))
        assert fa(out, u, *AT.term_arrays(), R, 20.0, wheels, res) == 0
        assert same(wheels, np.array(w)) and same(res[:, :2], np.array(v_cmd))
        assert same(res[:, 2:4], np.array(applied)) and (res[:, 4] == 1.0).tolist() == sat
        bad = u.copy()
        bad[3, 1] = np.inf
        bad[4, 0] = np.nan
        wheels[:] = res[:] = 7.0
        assert fa(out, bad, *AT.term_arrays(), R, 20.0, wheels, res) == 2
        assert (wheels == 7.0).all() and (res == 7.0).all()  # nothing written


def test_the_friction_and_push_kernel_writes_the_map_and_the_forces():
    from models import Patch, TerrainConfig
    from models.terrain import Terrain
    from robots.disturbances import write_kernel

    terrain = Terrain(TerrainConfig(base_friction=0.9, patches=(
        Patch("mud", center=(0.0, 0.0), radius=0.5, friction=0.2),
        Patch("ice", center=(0.4, 0.0), half_size=(0.3, 0.2), friction=0.5))),
        seed=0, half_size=(2.0, 2.0))
    rng = np.random.default_rng(2)
    pts = np.r_[rng.uniform(-1, 1, size=(40, 2)), [[0.5, 0.0], [0.7, 0.2], [0.1, 0.2]]]
    k = len(pts)
    xpos = np.zeros((k + 3, 3))
    xpos[3:, :2] = pts
    wheels = np.stack([np.arange(3, k + 3), np.arange(k)[::-1]]).astype(np.int64)
    patches = np.array([[c[0], c[1], 1.0 if r2 is not None else 0.0, r2 or 0.0,
                         0.0 if h is None else h[0], 0.0 if h is None else h[1], f]
                        for c, r2, h, f in terrain._patch_tests])
    want = friction_map(terrain, pts)
    chassis = np.array([0, 2], dtype=np.int64)
    forces = rng.normal(size=(2, 3))
    for f in both(write_kernel):
        fric, xfrc = np.full((k, 3), 5.0), np.zeros((3, 6))
        f(xpos, fric, xfrc, wheels, chassis, patches, 0.9, forces, True)
        assert same(fric[wheels[1], 0], want) and (fric[:, 1:] == 5.0).all()
        assert same(xfrc[chassis, :3], forces) and (xfrc[1] == 0).all()
        f(xpos, fric, xfrc, wheels, chassis, patches, 0.9, forces * 0 + 1, False)
        assert same(xfrc[chassis, :3], forces)  # no push: the forces stay


def test_observer_kernel_plain_and_compiled_is_the_numpy_step(monkeypatch):
    from controllers.model.system import LinearSystem
    from controllers.observer.adaptive import Observer, ObserverGains

    rng = np.random.default_rng(7)
    n, n1, m = 3, 2, 2
    sysm = LinearSystem(A=-0.2 * np.eye(2), C=np.vstack([np.eye(2), np.zeros((2, 2))]),
                        E1=np.eye(2), E2=np.vstack([np.zeros((2, 2)), np.eye(2)]))
    gains = ObserverGains.from_values(sysm, n, rng.normal(size=(n, n1, 4)) * 0.3,
                                      rng.normal(size=(n, m, 4)) * 0.3,
                                      np.r_[[np.zeros((m, 4))], rng.normal(size=(n - 1, m, 4))])
    init = (rng.normal(size=(n, n1)), rng.normal(size=(n, m)), rng.normal(size=(n, m, m)))
    init[0][0], init[1][0], init[2][0] = -0.0, -0.0, -0.0  # agent 0: signed zeros (numpy's
    # sums over the terms start from +0, so a sum of -0 terms is +0)
    inputs = [(rng.normal(size=(n, 4)), rng.normal(size=(n, n1))) for _ in range(6)]
    for y, u in inputs[:3]:
        y[0], u[0] = -0.0, -0.0
    states = []
    for flag in ("0", "1", "plain"):
        monkeypatch.setenv(kernels.ENV, "0" if flag == "0" else "1")
        obs = Observer(sysm, gains, *init)  # the equation file's observer
        if flag != "plain":
            kernels.fast(obs)
            assert (obs._step is None) == (flag == "0")
        out = []
        for k, (y, u) in enumerate(inputs):
            obs.step_inplace(y, u, 0.02, 1 + k % 2)
            out.append(obs._sT.copy())
        assert obs.all_finite()
        states.append(out)
    for a, b, c in zip(*states, strict=True):
        assert same(a, b) and same(a, c)
    obs = kernels.fast(Observer(sysm, gains, *init))
    obs.step_inplace(*inputs[0], 0.02, 2)
    # the plain kernel: one step by hand on the compiled observer's buffers
    b, kt = obs._buffers, obs._terms
    y, u = rng.normal(size=(n, 4)), rng.normal(size=(n, n1))
    want = []
    for f in both(observer_kernels.observer_rk4):
        out = np.empty_like(obs._sT)
        f(obs._sT, y, u, b["E"].copy(), kt["ta"], kt["tb"], kt["off"], kt["coef4"], kt["w4"],
          2, out, b["K4"].copy())
        want.append(out)
    assert same(want[0], want[1])
    with pytest.raises(Exception, match=r"needs y \(3, 4\) and u \(3, 2\)"):
        obs.step_inplace(y[:, :3], u, 0.02, 2)
    # the compiled step says whether the new state is finite (the numpy step: None, ask)
    assert obs.step_inplace(y, u, 0.02, 2) is True
    y[1, 2] = np.nan
    assert obs.step_inplace(y, u, 0.02, 2) is False and not obs.all_finite()


def test_all_finite_sees_nan_and_inf_anywhere():
    for f in both(observer_kernels.all_finite):
        a = np.zeros((5, 3))
        assert f(a)
        for v in (np.nan, np.inf, -np.inf):
            for pos in ((0, 0), (4, 2), (2, 1)):
                b = a.copy()
                b[pos] = v
                assert not f(b)
        assert f(np.full((2, 2), 1e308))


@pytest.mark.parametrize("name, robots", [("transport", 3), ("transport", 5), ("station", 4)])
def test_a_rollout_is_the_same_with_and_without_kernels(monkeypatch, name, robots):
    """Every record of 60 control steps and the final physics state, kernels on and off."""
    from robots.run import build
    from scenarios.robots import load_robot_scenario

    runs = []
    for flag in ("0", "1"):
        monkeypatch.setenv(kernels.ENV, flag)
        plant, loop = build(load_robot_scenario(name, robots=robots, seconds=2))
        recs = [loop.step() for _ in range(60)]
        runs.append((recs, plant.data.qpos.copy(), plant.ground_truth_disturbance(),
                     plant.v_cmd, plant.saturated))
    (ra, *fa), (rb, *fb) = runs
    for a, b in zip(ra, rb, strict=True):
        for field in ("y", "xhat", "dhat", "Dhat", "held", "u", "x0", "fire",
                      "trigger_state", "u_applied"):
            assert same(getattr(a, field), getattr(b, field)), (field, a.t)
    for a, b in zip(fa, fb, strict=True):
        assert same(a, b)
    assert math.isfinite(float(np.sum(fa[0])))


def test_the_closed_holds_broadcast_is_the_numpy_broadcast(monkeypatch):
    """Network.broadcast_inplace under the closed hold on an ideal channel, compiled and
    not, over random instants (nobody, some, everybody firing; signed zeros; an agent that
    nobody pulls, q = 0), then the holds' step: every held value, pull point and count."""
    from controllers.graphs.graph import Graph
    from controllers.model.gains import CouplingGains
    from controllers.network.fixed import Network

    n = 6
    adj = np.zeros((n, n))
    for i in range(n - 1):  # a path
        adj[i, i + 1] = adj[i + 1, i] = 1.0
    graph = Graph(adj, np.r_[1.0, 0.0, 0.5, np.zeros(n - 3)])
    gains = CouplingGains([1.5] * n)
    A = np.array([[-0.2, 0.1], [0.0, -0.3]])
    rng = np.random.default_rng(9)
    steps = [(rng.random(n) < p, rng.normal(size=(n, 2)), rng.normal(size=2))
             for p in (0.0, 0.3, 1.0, 0.5, 0.2, 1.0)]
    steps[3][1][[1, 2]] = -0.0
    runs = []
    for flag in ("0", "1", "plain"):
        monkeypatch.setenv(kernels.ENV, "0" if flag == "0" else "1")
        hold = ClosedLoopHold(A, graph, gains)
        hold.q = hold.q.copy()
        hold.q[5], hold._inv_q[5] = 0.0, 0.0  # as if nobody pulled agent 5 (its own value)
        net = Network(graph, np.zeros((n, 2)), hold=hold, x0=np.array([0.3, -0.1]))
        if flag != "plain":  # the twins, compiled or not; else the equation files' classes
            kernels.fast(hold)
            assert (kernels.fast(net)._bkern is None) == (flag == "0")
        out = []
        for k, (fire, xhat, x0) in enumerate(steps):
            net.broadcast_inplace(0.02 * k, fire, xhat, x0)
            out.append((net.held.copy(), net._pull.copy(), net.counts.copy()))
            net.advance_inplace(0.02)
        runs.append((out, [list(v) for v in net.instants]))
    (a, ia), (b, ib), (c, ic) = runs
    assert ia == ib == ic
    for x, y, z in zip(a, b, c, strict=True):
        for u, v, w in zip(x, y, z, strict=True):
            assert same(u, v) and same(u, w)


@pytest.mark.parametrize("flag", ["1", "0"])
def test_the_small_team_plant_is_the_plain_plant_bit_for_bit(monkeypatch, flag):
    """robots/small_plant.py's twin (compiled, or in Python floats with the kernels off)
    against the plain numpy RobotPlant of robots/plant.py: every record of 60 control steps
    and the final physics state, for 3 robots of transport."""
    import robots.small_plant as sp
    from robots.run import build
    from scenarios.robots import load_robot_scenario

    monkeypatch.setenv(kernels.ENV, flag)
    runs = []
    for twin in (True, False):
        if not twin:
            monkeypatch.setattr(sp, "fast_plant", lambda plant: plant)
        plant, loop = build(load_robot_scenario("transport", robots=3, seconds=2))
        assert (type(plant) is sp.SmallTeamPlant) == twin
        recs = [loop.step() for _ in range(60)]
        runs.append((recs, plant.data.qpos.copy(), plant.ground_truth_disturbance(),
                     plant.v_cmd, plant.saturated, plant.applied_input()))
    (ra, *fa), (rb, *fb) = runs
    for a, b in zip(ra, rb, strict=True):
        for field in ("y", "xhat", "dhat", "Dhat", "held", "u", "x0", "fire",
                      "trigger_state", "u_applied"):
            assert same(np.asarray(getattr(a, field), float),
                        np.asarray(getattr(b, field), float)), (field, a.t)
    for a, b in zip(fa, fb, strict=True):
        assert same(np.asarray(a, float), np.asarray(b, float))
