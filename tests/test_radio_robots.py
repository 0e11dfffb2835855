"""The robots' radio in MuJoCo (robots.radio_link): antennas on masts, rays that only the
ground and the obstacles stop, the [network] radio keys, and a run on a radio that switches."""

from __future__ import annotations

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
    from controllers.radio import RadioConfig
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
    from controllers.radio import RadioConfig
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
    their decks and the team in formation (measured: 4 s, switches >= 40, RMS error
    <= 0.07 m)."""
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
    # the planks ride with their groups: 2.6 m apart along the route, 2.2 m across
    gap = run.log["payloads_xy"][-1, 0] - run.log["payloads_xy"][-1, 1]
    np.testing.assert_allclose(gap, [2.6, 2.2], atol=0.1)
