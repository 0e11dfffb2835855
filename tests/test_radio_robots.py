"""The robots' radio in MuJoCo (robots.radio_link): antennas on masts, rays that only the
ground and the obstacles stop, the [network] radio keys, and a run on a radio that switches."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import scenarios
from controllers.errors import ConfigError, UnknownKey
from scenarios.robots import parse


def _short(data, **network):
    d = scenarios.merged(data, {"network": network})
    return d


@pytest.fixture(scope="module")
def ridge_plant(transport_data):
    """The transport scene with a 0.6 m rock at (0, 1.6) and a ridge-shaped wall at x = 1.5."""
    from robots.plant import RobotPlant

    d = scenarios.merged(transport_data, {"obstacles": [
        {"center": [0.0, 1.6], "half_size": [0.3, 0.3], "height": 0.6},
        {"center": [1.5, -1.5], "half_size": [0.1, 0.8], "height": 1.0}]})
    sc = parse(d, seconds=0.1)
    return RobotPlant(sc.plant_config), sc


def test_rays_see_the_ground_and_the_obstacles_not_the_robots_or_the_payload(ridge_plant):
    from controllers.network.radio import RadioConfig
    from robots.radio_link import RadioLinks

    plant, sc = ridge_plant
    links = RadioLinks(plant, RadioConfig(range=10.0, line_of_sight=True), sc.graph.adjacency,
                       sc.graph.pinning)
    ground = plant.terrain.height_at_point
    # across the rock, 0.3 m above the ground: blocked, hit on the rock's face at y = 1.3
    a = np.array([0.0, 0.5, ground(0.0, 0.5) + 0.3])
    b = np.array([0.0, 2.7, ground(0.0, 2.7) + 0.3])
    cut, where = links._ray(a, b)
    assert cut and where[1] == pytest.approx(1.3, abs=1e-6)
    # over the rock (its top at ~0.6 m): clear
    assert not links._ray(a + [0, 0, 0.8], b + [0, 0, 0.8])[0]
    # through the payload and the robots under it, at deck height: nothing in the group
    px, py = plant.payload_xy()
    z = float(plant.data.qpos[plant._payload_qadr + 2])
    assert not links._ray(np.array([px - 1.5, py, z]), np.array([px + 1.5, py, z]))[0]
    # through the wall (a ridge between two robots 3 m apart): blocked
    assert links._ray(np.array([0.5, -1.5, 0.4]), np.array([2.5, -1.5, 0.4]))[0]
    # a segment that dives into the ground before its far end: the terrain blocks it
    a = np.array([0.0, -0.5, ground(0.0, -0.5) + 0.3])
    cut, where = links._ray(a, np.array([2.0, -0.5, ground(2.0, -0.5) - 0.1]))
    assert cut and where[2] == pytest.approx(ground(where[0], where[1]), abs=2e-3)


def test_the_antennas_stand_above_the_payload(ridge_plant):
    from controllers.network.radio import RadioConfig
    from robots.radio_link import RadioLinks

    plant, sc = ridge_plant
    links = RadioLinks(plant, RadioConfig(range=10.0), sc.graph.adjacency, sc.graph.pinning)
    ant = links.antennas()
    top = (float(plant.data.qpos[plant._payload_qadr + 2])
           + sc.plant_config.scene.payload_dims[2] / 2)
    assert np.all(ant[:, 2] > top + 0.1)
    ground = plant.terrain.height_at(ant[:, :2])
    np.testing.assert_allclose(ant[:, 2] - ground, 0.45, atol=0.06)


def test_radio_keys_are_read_and_bad_ones_refused(transport_data):
    sc = parse(_short(transport_data, range=[2.0, 2.0, 3.0, 3.0], line_of_sight=True,
                      path_loss={"tx_power": -30.0}), seconds=0.1)
    assert sc.radio.range == (2.0, 2.0, 3.0, 3.0) and sc.radio.line_of_sight
    assert sc.radio.path_loss.tx_power == -30.0
    assert parse(transport_data, seconds=0.1, network={"range": 1.5}).radio.range == 1.5
    assert not parse(transport_data, seconds=0.1).radio.active  # today's behaviour
    with pytest.raises(ConfigError, match=r"\[network\] range must be finite and > 0 m"):
        parse(_short(transport_data, range=-1.0))
    with pytest.raises(ConfigError, match="range must be finite"):
        parse(transport_data, network={"range": float("nan")})
    with pytest.raises(ConfigError, match="3 ranges for 4 robots"):
        parse(_short(transport_data, range=[1.0, 2.0, 3.0]))
    with pytest.raises(UnknownKey, match=r"unknown key 'rnage' in \[network\]; valid keys: .*"
                       r"line_of_sight.*range"):
        parse(_short(transport_data, rnage=2.0))
    with pytest.raises(UnknownKey, match=r"unknown key 'power' in \[network.path_loss\]; "
                       "valid keys: decorrelation, exponent"):
        parse(_short(transport_data, path_loss={"power": 1.0}))


def test_a_run_on_a_switching_radio_keeps_going_and_says_what_the_links_did(transport_data):
    """Range 0.72 m: the ring's links (0.72 m apart at the start) come and go as the robots
    settle; the run delivers its summary's ``radio`` and its log's radio arrays."""
    from robots.run import simulate_robots

    sc = parse(_short(transport_data, range=0.72, hysteresis=0.05, line_of_sight=True),
               seconds=2.0)
    run = simulate_robots(sc)
    assert run.stopped is None
    r = run.result.radio
    assert r["switches"] >= 2 and r["steps"] == 100
    assert 0.0 < r["rooted_share"] < 1.0
    assert r["copies_lost_range"] > 0 and r["broadcasts_forced_link_up"] > 0
    assert run.log["radio_hears"].shape == (100, 4, 4)
    assert set(r["uptime"]) == {"0<-1", "1<-0", "1<-2", "2<-1", "2<-3", "3<-2", "0<-3", "3<-0"}
    again = simulate_robots(sc)
    assert again.result.digest == run.result.digest  # reproducible from the seed


def test_several_payloads_are_checked_before_the_run(transport_data):
    base = scenarios.merged(transport_data, {"team": {"slots": [
        [0.4, 0.4], [-0.4, 0.4], [-0.4, -0.4], [0.4, -0.4]]}})

    def with_payloads(p):
        d = dict(base)
        d["payloads"] = p
        return d

    with pytest.raises(ConfigError, match=r"robot 1 is under payloads 0 and 1"):
        parse(with_payloads([{"robots": [0, 1]}, {"robots": [1, 2, 3]}]))
    with pytest.raises(ConfigError, match=r"robots \[3\] are under no payload"):
        parse(with_payloads([{"robots": [0, 1]}, {"robots": [2]}]))
    with pytest.raises(ConfigError, match="names robot 7, outside the team"):
        parse(with_payloads([{"robots": [0, 1, 2, 3, 7]}]))
    with pytest.raises(UnknownKey, match=r"unknown key 'weight' in \[payloads\[0\]\]"):
        parse(with_payloads([{"robots": [0, 1, 2, 3], "weight": 3.0}]))
    no_slots = dict(transport_data)
    no_slots["payloads"] = [{"robots": [0, 1, 2, 3]}]
    with pytest.raises(ConfigError, match=r"\[\[payloads\]\] needs \[team\] slots"):
        parse(no_slots)
    two = parse(with_payloads([{"robots": [0, 1], "offset": [0.0, 0.4]},
                               {"robots": [2, 3], "offset": [0.0, -0.4]}]), seconds=0.1)
    planks = two.plant_config.scene.planks()
    assert [p.robots for p in planks] == [(0, 1), (2, 3)]
    assert all(p.dims[0] >= 1.2 for p in planks)


def test_the_convoy_switches_links_and_keeps_its_formation():
    """The first 4 s of the convoy: its groups pass the first rocks, the links between them
    switch, the rear group is cut off from the leader for a while, both planks stay on
    their decks and the team in formation (measured: 106 switches, RMS error 0.052 m, worst
    final error 0.028 m, the groups 2.610 / 2.200 m apart, the planks 0.10 / 0.03 m off their
    robots' centres)."""
    from robots.run import simulate_robots
    from scenarios.robots import load_robot_scenario

    sc = load_robot_scenario("convoy", seconds=4.0)
    assert sc.n == 8 and sc.radio.line_of_sight and sc.radio.range == 3.4
    run = simulate_robots(sc)
    assert run.stopped is None
    r = run.result
    assert r.radio["switches"] >= 20
    assert r.radio["copies_lost_sight"] > 0 and r.radio["copies_lost_range"] > 0
    assert len(r.payloads) == 2
    assert run.log["payloads_xy"].shape == (200, 2, 2)
    assert r.team.rms_consensus_error < 0.12
    assert max(x.final_consensus_error for x in r.robots) < 0.15
    # the groups keep their places: 2.6 m apart along the route, 2.2 m across; each plank
    # rides on its own four robots (it may slide on the decks by some centimetres)
    pos = run.log["positions"][-1]
    groups = np.array([pos[:4].mean(axis=0), pos[4:].mean(axis=0)])
    np.testing.assert_allclose(groups[0] - groups[1], [2.6, 2.2], atol=0.06)
    slide = np.linalg.norm(run.log["payloads_xy"][-1] - groups, axis=1)
    assert np.all(slide < 0.2), slide


# -- the pictures --------------------------------------------------------------------------
def test_the_decor_draws_the_links_up_greys_the_dropped_and_marks_the_hits(transport_data):
    """One line per pair that hears each other (its colour says whether both ways), one grey
    line per recently dropped pair, one ball per ray hit: counted in the scene's geoms."""
    from robots.decor import (
        RADIO_DROPPED_RGBA,
        RADIO_HIT_RGBA,
        RADIO_LINK_RGBA,
        RADIO_ONE_WAY_RGBA,
        Decor,
        DecorState,
        max_decor_geoms,
    )
    from robots.run import build

    sc = parse(transport_data, seconds=0.1)
    plant, _ = build(sc)
    m, n = plant.model, sc.n
    tyres = [[m.geom(f"robot{i}_tyre_{s}").id for s in ("left", "right")] for i in range(n)]
    decor = Decor(m, tyres, sc.graph.adjacency, plant.terrain.height_at)
    hears = np.zeros((n, n), bool)
    hears[0, 1] = hears[1, 0] = True  # both ways
    hears[2, 1] = True                 # one way
    dropped = np.zeros((n, n), bool)
    dropped[0, 3] = True
    hits = np.array([[0.0, 0.0, 0.3], [0.5, 0.0, 0.3]])
    state = DecorState(points=plant.data.xpos[plant.chassis_ids].copy(), gust=np.zeros((n, 2)),
                       felt=np.zeros((n, 2)), estimate=np.zeros((n, 2)),
                       slip=np.zeros((n, 2)), leader=plant.goal, slots=np.zeros((n, 2)),
                       broadcast=np.zeros(n, bool), antennas=np.random.default_rng(0)
                       .normal(size=(n, 3)), hears=hears, dropped=dropped, hits=hits)
    scene = mujoco.MjvScene(m, maxgeom=max_decor_geoms(n) + 200)
    decor.draw_radio(scene, state)
    rgba = [tuple(np.round(scene.geoms[k].rgba, 3)) for k in range(scene.ngeom)]
    want = [RADIO_LINK_RGBA, RADIO_ONE_WAY_RGBA, RADIO_DROPPED_RGBA, RADIO_HIT_RGBA,
            RADIO_HIT_RGBA]
    assert sorted(rgba) == sorted(tuple(np.round(np.float32(w), 3)) for w in want)


def test_triggers_png_gains_the_links_strip(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from robots.figures import triggers_figure

    t = np.arange(100) * 0.02
    hears = np.ones((100, 3, 3), bool)
    hears[:, np.arange(3), np.arange(3)] = False
    hears[40:70, 2, :] = False  # robot 2 hears nobody for 0.6 s
    rooted = np.ones(100, bool)
    rooted[40:70] = False
    path = triggers_figure(t, [[0.0, 0.5], [0.0], [0.0, 1.0]], tmp_path / "triggers.png",
                           links=(hears, rooted))
    import imageio.v3 as iio

    img = iio.imread(path)
    plain = iio.imread(triggers_figure(t, [[0.0, 0.5], [0.0], [0.0, 1.0]],
                                       tmp_path / "plain.png"))
    assert img.shape[0] > plain.shape[0] + 100  # the strip is below
    # the red shading of the unrooted stretch is in the strip
    red = (img[..., 0] > 230) & (img[..., 1] < 215) & (img[..., 1] > 180)
    assert red[plain.shape[0]:].sum() > 200


def test_the_live_view_draws_a_segment_per_pair(fake_viewer):
    """A frame with links gives the scene one line segment per pair of robots, up ones
    between their antennas, and a short mark per ray hit."""
    from viewer.scene import DROPPED_RGB, HIT_RGB, LINK_RGB, ONE_WAY_RGB
    from viewer.source import Frame

    v = fake_viewer
    n = v.session.n
    f = v.runner.frame
    kw = {k: getattr(f, k) for k in f.__dataclass_fields__}
    ant = np.arange(3 * n, dtype=float).reshape(n, 3)
    hears = np.zeros((n, n), bool)
    hears[0, 1] = hears[1, 0] = True
    hears[2, 0] = True
    kw.update(seq=f.seq + 1, links=hears, antennas=ant, link_hits=np.array([[9.0, 9.0, 0.1]]))
    seg, col = v.scene.link_segments(Frame(**kw))
    pairs = n * (n - 1) // 2
    assert seg.shape == (2 * pairs, 2, 3)
    np.testing.assert_allclose(seg[0], ant[[0, 1]])          # 0-1, both ways
    assert tuple(col[0, 0]) == LINK_RGB
    assert tuple(col[1, 0]) == ONE_WAY_RGB                    # 0-2, one way
    np.testing.assert_allclose(seg[2, 0], seg[2, 1])          # 1-2: down, a point
    np.testing.assert_allclose(seg[pairs], [[9, 9, 0.1], [9, 9, 0.25]])
    assert tuple(col[pairs, 0]) == HIT_RGB
    hears[:] = False  # everything drops: the pairs that were up are drawn grey for a while
    kw.update(seq=f.seq + 2, links=hears, t=f.t + 0.1)
    seg, col = v.scene.link_segments(Frame(**kw))
    assert tuple(col[0, 0]) == DROPPED_RGB and not np.allclose(seg[0, 0], seg[0, 1])
    v.scene.update(Frame(**kw))  # and the node is made
    assert "/world/markers/links" in v.scene._nodes


def test_the_live_session_and_the_replay_carry_the_links(tmp_path):
    """The live view's frames and a replay of the run's log both hold the radio's links."""
    from robots.run import simulate_robots
    from scenarios.robots import load_robot_scenario
    from viewer.session import ReplaySession, SimSession

    live = SimSession(scenarios.load("convoy"))
    for _ in range(10):
        live.step()
    f = live.frame()
    assert f.links.shape == (8, 8) and f.links.any() and f.antennas.shape == (8, 3)
    run = simulate_robots(load_robot_scenario("convoy", seconds=0.2))
    run.save(tmp_path, figures=False)
    replay = ReplaySession(tmp_path / "log.npz")
    replay.seek(0.1)
    g = replay.frame()
    np.testing.assert_array_equal(g.links, run.log["radio_hears"][replay.k])
    assert live.frame().link_hits.ndim == 2


def test_a_team_out_of_reach_of_its_base_station_keeps_running(transport_data):
    """The leader's base station 50 m away: nobody hears the leader, the run goes on and the
    summary says for how long the leader was unreachable (the whole run)."""
    from robots.run import simulate_robots

    sc = parse(_short(transport_data, base=[50.0, 0.0, 0.5], base_range=5.0), seconds=0.5)
    run = simulate_robots(sc)
    assert run.stopped is None
    r = run.result.radio
    assert r["leader_unreachable_s"] == pytest.approx(0.5)
    assert r["rooted_share"] == 0.0 and r["longest_unrooted_s"] == pytest.approx(0.5)


def test_packet_errors_are_drawn_from_the_seed(transport_data):
    from robots.run import simulate_robots

    # half the copies lost at about 1 m (P_t - PL0 - S = 0 dB at d = 1 m): a lossy ring
    pl = {"tx_power": -55.0, "sensitivity": -95.0, "shadowing": 4.3}
    lost = []
    for net_seed in (None, None, 7):  # the run's seed, twice; then [network] seed = 7
        extra = {} if net_seed is None else {"seed": net_seed}
        d = _short(transport_data, range=5.0, path_loss=pl, **extra)
        run = simulate_robots(parse(d, seconds=1.0, mechanism="periodic"))
        lost.append((run.result.radio["copies_lost_channel"], run.result.digest))
    assert lost[0] == lost[1] and lost[0][0] > 0
    assert lost[2][1] != lost[0][1]  # the same world, other draws: another run


def test_a_radio_that_hears_everyone_is_the_perfect_radio_bit_for_bit():
    """The convoy with every robot in range and nothing cutting a link (range 4.5 m, line of
    sight off: all 56 links up at every step) runs on the switching network, the convoy
    without a radio on the fixed one: the two are the same run to the last bit (the weighted
    law, the trigger's disagreement and the closed hold's pull points are evaluated in the
    fixed graph's order), so the perfect-radio reference of the radio study is the radio's
    own limit and not a run that differs by rounding."""
    from controllers.network.switching import SwitchingNetwork
    from robots.run import build

    def loop_of(**network):
        d = scenarios.load("convoy")
        d["network"] = {**d["network"], "line_of_sight": False, **network}
        if network.get("range") is None:
            d["network"].pop("range")
        return build(parse(d, seconds=2.0))[1]

    fixed, radio = loop_of(), loop_of(range=4.5)
    assert isinstance(radio.network, SwitchingNetwork)
    assert not isinstance(fixed.network, SwitchingNetwork)
    fired = 0
    for _ in range(60):  # 1.2 s: the t = 0 broadcast, the dwell's first releases
        a, b = fixed.step(), radio.step()
        fired += int(a.fire.sum())
        for field in ("fire", "u", "held", "xhat", "dhat", "y", "trigger_state"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (a.t, field)
    assert fired > 8  # broadcasts after the first instant's happened and were compared
    assert np.array_equal(fixed.plant.data.qpos, radio.plant.data.qpos)
