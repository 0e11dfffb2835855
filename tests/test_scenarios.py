"""Scenario files: the paper preset holds Section 4 exactly; bad files fail at parse time."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import tomli_w

import scenarios
from controllers.errors import ConfigError
from scenarios import HERE, builtin_names, load
from scenarios.linear import load_linear_scenario, parse

PAPER_TOML = HERE / "paper.toml"


@pytest.fixture()
def paper_dict():
    data = load("paper")
    data.pop("_source")
    return copy.deepcopy(data)


def _write(tmp_path, data, name="case.toml"):
    path = tmp_path / name
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


def test_paper_scenario_holds_section4_values():
    sc = load_linear_scenario("paper")
    assert sc.n == 5
    np.testing.assert_array_equal(sc.graph.laplacian, [
        [1, 0, -1, 0, 0],
        [0, 2, -1, 0, -1],
        [-1, -1, 2, 0, 0],
        [0, 0, 0, 1, -1],
        [0, -1, 0, -1, 2],
    ])
    np.testing.assert_array_equal(sc.graph.pinning, [1, 0, 1, 1, 0])
    s = sc.system
    assert (s.A.tolist(), s.E1.tolist(), s.E2.tolist(), s.C.tolist()) == (
        [[-12.0]], [[1.17]], [[14.2628]], [[-8.9142]])
    np.testing.assert_array_equal(sc.observer.G1[:, 0, 0],
                                  [1.2191, 0.0269, 0.0172, 0.5123, 0.4087])
    np.testing.assert_array_equal(sc.observer.G2[:, 0, 0],
                                  [1.1819, 1.1721, 0.7539, 0.6348, 0.8924])
    np.testing.assert_array_equal(sc.D[:, 0, 0], [0.803, 0.912, 0.7943, 0.7215, 0.8562])
    np.testing.assert_array_equal(sc.observer.P[:, 0, 0],
                                  [0.5609, 0.0897, 0.2531, 0.3726, 0.2149])
    assert sc.coupling.expressions == ["sin(t)/2", "sin(t)/2", "cos(t)/4", "cos(t)/4",
                                       "cos(t)/4"]
    np.testing.assert_allclose(sc.coupling(1.0), [np.sin(1) / 2] * 2 + [np.cos(1) / 4] * 3,
                               rtol=1e-15)
    dyn = sc.trigger("dynamic")
    np.testing.assert_array_equal(dyn.xi, [2.0] * 5)
    assert (dyn.r1, dyn.r2, dyn.r3, dyn.r4) == (-1.0, 0.6, -0.5, 1.0)
    # the readings the project takes where the paper is silent (docs/paper.md, reading 3)
    assert dyn.alpha == 3.0 and np.all(dyn.eta0 == 0.1)
    assert sc.initial == {"low": -2.0, "high": 2.0, "xhat": 0.0, "dhat": 0.0, "Dhat": 0.0}
    assert sc.compensate is True
    assert sc.run.method == "Radau" and sc.run.seed == 1 and sc.run.t_end == 10.0


def test_builtin_names_and_unknown_scenario():
    assert "paper" in builtin_names()
    with pytest.raises(ConfigError, match=r"no scenario 'papr': not a file, and the built-in "
                                          r"scenarios are .*paper"):
        load("papr")


def test_file_path_round_trip(tmp_path, paper_dict):
    sc = load_linear_scenario(_write(tmp_path, paper_dict))
    ref = load_linear_scenario("paper")
    np.testing.assert_array_equal(sc.graph.h_matrix, ref.graph.h_matrix)
    np.testing.assert_array_equal(sc.observer.G1, ref.observer.G1)
    assert sc.name == "paper"


def test_invalid_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[system\nA = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(path)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda d: d.update(foo=1),
         r"unknown key 'foo' in \[scenario\]; valid keys: .*coupling, description, disturbance, "
         r"graph, initial, name, network, observer, plant, run, system, trigger"),
        (lambda d: d["observer"].update(G3=[1.0] * 5),
         r"unknown key 'G3' in \[observer\]; valid keys: G1, G2, P"),
        (lambda d: d["trigger"]["dynamic"].update(r5=1.0),
         r"unknown key 'r5' in \[trigger.dynamic\]; valid keys: alpha, dwell, eta0, r1, r2, r3, "
         r"r4, xi"),
        (lambda d: d["trigger"].update(dynamo={}),
         r"unknown key 'dynamo' in \[trigger\]; valid keys: continuous, dynamic, periodic, "
         r"relative, static"),
        (lambda d: d["run"].update(tend=1.0),
         r"unknown key 'tend' in \[run\]; valid keys: atol, dt_out, method, rtol, seed, t_end"),
        (lambda d: d["graph"].update(lapalcian=[]),
         r"unknown key 'lapalcian' in \[graph\]; valid keys: adjacency, directed, edges, "
         r"laplacian, n, pinning, schedule, weights"),
        (lambda d: d["system"].pop("C"), r"\[system\] is missing the key 'C'"),
    ],
)
def test_unknown_or_missing_keys_are_named(tmp_path, paper_dict, edit, pattern):
    edit(paper_dict)
    with pytest.raises(ConfigError, match=pattern):
        load_linear_scenario(_write(tmp_path, paper_dict))


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda d: d["observer"].update(G1=[1.2191, 0.0269, 0.0172, 0.5123]),
         r"G1 must have shape \(5, 1, 1\) \(one per agent\) or \(1, 1\) \(shared\), "
         r"got shape \(4,\)"),
        (lambda d: d["observer"].update(P=[[0.1, 0.2]]),
         r"P must have shape \(5, 1, 1\) .* got shape \(1, 2\)"),
        (lambda d: d["disturbance"].update(D=[0.8] * 6),
         r"disturbance.D must have shape \(5, 1, 1\) \(one per agent\) or \(1, 1\) \(shared\), "
         r"got shape \(6,\)"),
        (lambda d: d["system"].update(E2=[[1.0, 2.0]]),
         r"E2 must have shape \(1, 1\), got shape \(1, 2\)"),
        (lambda d: d["system"].update(A=[[-12.0, 0.0], [0.0, -12.0]]),
         r"C must have shape \(1, 2\), got shape \(1, 1\)"),
        (lambda d: d["graph"].update(pinning=[1, 0, 1, 1]),
         r"pinning must have shape \(5,\) for 5 followers, got \(4,\)"),
        (lambda d: d["coupling"].update(k=["1"] * 4), r"k lists 4 gains for 5 followers"),
    ],
)
def test_wrong_shapes_name_matrix_and_shapes(tmp_path, paper_dict, edit, pattern):
    edit(paper_dict)
    with pytest.raises(ConfigError, match=pattern):
        load_linear_scenario(_write(tmp_path, paper_dict))


DISCONNECTED_L = [[1, -1, 0, 0, 0], [-1, 1, 0, 0, 0], [0, 0, 1, -1, 0], [0, 0, -1, 2, -1],
                  [0, 0, 0, -1, 1]]


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda d: d["graph"].update(laplacian=DISCONNECTED_L),
         r"not connected: components \[\[0, 1\], \[2, 3, 4\]\]"),
        (lambda d: d["graph"].update(pinning=[0, 0, 0, 0, 0]), r"no follower is pinned"),
        (lambda d: d["trigger"]["dynamic"].update(xi=-2.0), r"xi must be > 0"),
        (lambda d: d["trigger"]["dynamic"].update(r1=0.0), r"r1 must be < 0"),
        (lambda d: d["trigger"]["dynamic"].update(r1=0.5), r"r1 must be < 0.*got r1 = 0.5"),
        (lambda d: d["trigger"]["dynamic"].update(r3=0.1), r"r3 must be < 0"),
        (lambda d: d["trigger"]["static"].update(threshold=0.0), r"static threshold must be > 0"),
        (lambda d: d["coupling"].update(k=["1"] * 4 + ["os.system(t)"]),
         r"k\[4\] = 'os.system\(t\)'"),
        (lambda d: d["run"].update(method="Euler"),
         r"\[run\] method 'Euler' is unknown; valid: Radau, DOP853"),
        (lambda d: d["run"].update(t_end=-1.0), r"\[run\] t_end must be > 0"),
        (lambda d: d["run"].update(seed=1.5), r"\[run\] seed must be a whole number"),
        (lambda d: d["initial"].update(high=-3.0), r"\[initial\] high = -3.0 < low = -2.0"),
        (lambda d: d.update(plant="robots"), r"not a linear-plant scenario"),
    ],
)
def test_invalid_values_fail_at_parse_time(tmp_path, paper_dict, edit, pattern):
    edit(paper_dict)
    path = _write(tmp_path, paper_dict)
    data = load(path)  # reading the file is fine ...
    with pytest.raises(ConfigError, match=pattern):
        parse(data)  # ... the parse (before any run) rejects it


def test_text_edit_of_paper_toml(tmp_path):
    """Editing the shipped text (not a dict): a negative xi in [trigger.dynamic]."""
    text = PAPER_TOML.read_text()
    assert "xi = 2.0" in text
    path = tmp_path / "neg_xi.toml"
    path.write_text(text.replace("xi = 2.0", "xi = -2.0"))
    with pytest.raises(ConfigError, match="xi must be > 0"):
        load_linear_scenario(path)
    path.write_text(text.replace("G1 = [1.2191, 0.0269, 0.0172, 0.5123, 0.4087]",
                                 "G1 = [1.2191, 0.0269, 0.0172, 0.5123]"))
    with pytest.raises(ConfigError, match=r"G1 must have shape \(5, 1, 1\).*got shape \(4,\)"):
        load_linear_scenario(path)


def test_defaults_and_alternative_graph_forms(tmp_path, paper_dict):
    L = np.array(paper_dict["graph"].pop("laplacian"), float)
    paper_dict["graph"]["adjacency"] = (np.diag(np.diag(L)) - L).tolist()
    del paper_dict["run"], paper_dict["initial"]
    sc = load_linear_scenario(_write(tmp_path, paper_dict, "adj.toml"))
    np.testing.assert_array_equal(sc.graph.laplacian, L)
    assert (sc.run.t_end, sc.run.dt_out, sc.run.method, sc.run.seed) == (10.0, 1e-3, "Radau", 1)
    assert sc.initial["low"] == -2.0 and sc.initial["high"] == 2.0
    g = paper_dict["graph"]
    del g["adjacency"]
    g.update(n=5, edges=[[0, 2], [1, 2], [1, 4], [3, 4]])
    sc2 = load_linear_scenario(_write(tmp_path, paper_dict, "edges.toml"))
    np.testing.assert_array_equal(sc2.graph.laplacian, L)
    del g["edges"]
    with pytest.raises(ConfigError, match="needs one of laplacian, adjacency or edges"):
        load_linear_scenario(_write(tmp_path, paper_dict, "none.toml"))


def test_trigger_overrides_and_closed_loop_seed():
    sc = load_linear_scenario("paper")
    assert sc.trigger("dynamic", r4=3.0).r4 == 3.0 and sc.trigger("dynamic").r4 == 1.0
    with pytest.raises(ConfigError, match="has no parameter 'r9'"):
        sc.trigger("dynamic", r9=1.0)
    a, b = sc.continuous_loop(), sc.continuous_loop(sc.run.seed)
    np.testing.assert_array_equal(a.x_init, b.x_init)
    assert sc.continuous_loop(compensate=False).compensate is False


def test_extends_merges_tables_and_replaces_the_rest(tmp_path):
    base = scenarios.load("transport")
    (tmp_path / "variant.toml").write_text(
        'extends = "transport"\nname = "variant"\n[push]\namplitude = 3.0\n'
        '[[patches]]\nkind = "ice"\ncenter = [0.0, 0.0]\nradius = 0.2\n')
    data = scenarios.load(tmp_path / "variant.toml")
    assert data["name"] == "variant" and "extends" not in data
    # a table merges key by key: the base's frequency and phase survive
    assert data["push"] == {**base["push"], "amplitude": 3.0}
    # an array of tables replaces the base's
    assert data["patches"] == [{"kind": "ice", "center": [0.0, 0.0], "radius": 0.2}]
    assert data["coupling"] == base["coupling"]
    assert data["_source"] == str(tmp_path / "variant.toml")
    # a parent with a suffix is looked up beside the file, never in the working directory
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "v.toml").write_text('extends = "variant.toml"\n')
    with pytest.raises(ConfigError, match="no file .*sub/variant.toml"):
        scenarios.load(tmp_path / "sub" / "v.toml")
    # a relative path works too, and the variant parses as a robot scenario
    (tmp_path / "second.toml").write_text('extends = "variant.toml"\n[run]\nseed = 5\n')
    second = scenarios.load(tmp_path / "second.toml")
    assert second["push"]["amplitude"] == 3.0 and second["run"]["seed"] == 5
    from scenarios.robots import parse

    assert parse(second).seed == 5


def test_extends_errors_are_named(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="extends forms a cycle"):
        scenarios.load(tmp_path / "a.toml")
    (tmp_path / "c.toml").write_text("extends = 3\n")
    with pytest.raises(ConfigError, match="extends must be a scenario name or path, got 3"):
        scenarios.load(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('extends = "nowhere"\n')
    with pytest.raises(ConfigError,
                       match="extends = 'nowhere': no file .*nowhere, and the built-in"):
        scenarios.load(tmp_path / "d.toml")


def test_out_of_step_preset_spreads_the_phases():
    from scenarios.robots import parse

    sc = parse(scenarios.load("transport_out_of_step"), robots=6)
    _, _, phase, _ = sc.plant_config.push.arrays(6)
    np.testing.assert_allclose(phase, 2 * np.pi * np.arange(6) / 6)
    assert sc.plant_config.push.amplitude == 20.0
    # the gusts of the default scenario are in phase
    base = parse(scenarios.load("transport"))
    np.testing.assert_array_equal(base.plant_config.push.arrays(4)[2], np.zeros(4))


def test_station_preset_holds_still_on_plain_ground():
    from scenarios.robots import parse

    sc = parse(scenarios.load("station"))
    scene = sc.plant_config.scene
    assert scene.start == scene.goal == (-2.5, 0.0)
    # the team's footprint (slots within ~0.5 m of the centre) is clear of every patch
    for p in scene.terrain.patches:
        reach = (p.radius if p.radius else p.half_size[0]) + 0.8  # along x
        assert abs(p.center[0] - scene.start[0]) > reach, p
