"""Property tests: random mutations of the real presets and sweep files are either accepted by
the readers or refused with ConfigError, never another exception (hypothesis, fixed seed)."""

from __future__ import annotations

import copy
import math
import tomllib

import pytest
import tomli_w
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

import scenarios
from controllers.errors import ConfigError
from experiments.sweep.spec import load_sweep, parse_sweep
from scenarios.linear import parse as parse_linear
from scenarios.robots import parse as parse_robots

BAD_VALUES = st.one_of(
    st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.just(0), st.just(-1),
    st.just(10**30), st.just(True), st.just(""), st.text(max_size=8), st.just([]),
    st.lists(st.floats(allow_nan=True), min_size=50, max_size=400),
    st.just({"nested": 1.0}), st.just([[1.0, 2.0], [3.0]]), st.just([{"a": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
)
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _paths(node, prefix=()):
    """Every key path of a TOML document (through tables and arrays)."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for k, v in items:
        yield (*prefix, k)
        yield from _paths(v, (*prefix, k))


@st.composite
def mutated(draw, base: dict):
    """``base`` with one to three changes: a value replaced, a key deleted, or a key added."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if not (p and p[0] in ("_source", "name"))]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = copy.deepcopy(draw(BAD_VALUES))
        elif action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif isinstance(parent, dict):
            key = draw(st.text("abcdefgh_", min_size=1, max_size=6))
            parent[key] = copy.deepcopy(draw(BAD_VALUES))
    return doc


def _accepted_or_config_error(fn, *args):
    try:
        fn(*args)
    except ConfigError:
        pass


ROBOTS = scenarios.load("transport")
LINEAR = scenarios.load("paper")


@pytest.mark.slow
@seed(12)
@FUZZ
@given(mutated(ROBOTS))
def test_the_robot_reader_accepts_or_refuses_with_config_error(doc):
    _accepted_or_config_error(parse_robots, doc)


@seed(12)
@FUZZ
@given(mutated(LINEAR))
def test_the_linear_reader_accepts_or_refuses_with_config_error(doc):
    _accepted_or_config_error(parse_linear, doc)


def _toml_safe(doc: dict) -> dict:
    """What TOML can hold: drop the loader's own keys (TOML has NaN and inf, not None)."""
    return {k: v for k, v in doc.items() if not k.startswith("_")}


@seed(12)
@settings(FUZZ, max_examples=100)
@given(mutated(_toml_safe(ROBOTS)))
def test_a_file_that_extends_a_preset_loads_or_refuses_with_config_error(tmp_path_factory, doc):
    over = {k: v for k, v in doc.items() if k != "name"}
    path = tmp_path_factory.mktemp("fuzz") / "variant.toml"
    path.write_text('extends = "transport"\n' + tomli_w.dumps(over))
    try:
        parse_robots(scenarios.load(path))
    except ConfigError:
        pass


SWEEP = tomllib.loads((scenarios.HERE.parent / "experiments" / "sweeps" / "quick.toml")
                      .read_text())


@seed(12)
@FUZZ
@given(mutated(SWEEP))
def test_the_sweep_reader_accepts_or_refuses_with_config_error(doc):
    _accepted_or_config_error(parse_sweep, doc, "fuzz.toml", "fuzz")


def test_the_fuzzed_sweep_file_is_the_real_one():
    """The fuzzer mutates the file `detc sweep quick` reads: parsed, it is that sweep."""
    path = scenarios.HERE.parent / "experiments" / "sweeps" / "quick.toml"
    assert parse_sweep(copy.deepcopy(SWEEP), str(path), "quick") == load_sweep("quick")


def _with(doc: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(doc)
    node = out
    for k in path[:-1]:
        node = node.setdefault(k, {})
    node[path[-1]] = value
    return out


def test_what_a_longer_fuzz_found_is_refused_by_name(tmp_path):
    # found by 400 examples per preset (transport, station, loop, transport_out_of_step)
    # and per sweep file, with hypothesis's random seeds
    cases = [(("observer", "poles"), [math.nan] * 6, "poles must be finite and negative"),
             (("video", "camera"), ["follow"], "is not a camera; valid: follow"),
             (("leader", "A"), [[math.inf, 0.0], [0.0, -0.2]], "finite 2 x 2 matrix"),
             # scipy's place_poles missed this pole (and only warned); the closed-form design
             # places it, but no RK4 step of the observer could follow it
             (("observer", "poles"), [-4.0, -5.0, -6.0, -7.0, -8.0, -1e30],
              "is beyond what the observer's RK4 step"),
             (("observer", "nominal_frequency"), 0.0, "nominal_frequency = 0 cannot be placed"),
             (("trigger", "dynamic", "r2"), "", "r2 must be a finite number, got ''"),
             (("trigger", "dynamic", "r2"), math.nan, "r2 must be a finite number"),
             (("trigger", "dynamic", "xi"), [2.0, "x"], "xi must be a finite number or one per")]
    for path, value, message in cases:
        doc = _with(ROBOTS, path, value)
        if path == ("leader", "A"):
            doc.setdefault("leader", {}).pop("a", None)  # one of a, A, omega
        try:
            parse_robots(doc)
        except ConfigError as exc:
            assert message in str(exc), (path, str(exc))
        else:
            raise AssertionError(f"{path} = {value!r} was accepted")
    folder = tmp_path / "a_folder"
    folder.mkdir()
    try:
        scenarios.load(folder)
    except ConfigError as exc:
        assert "not a file" in str(exc)
    else:
        raise AssertionError("a folder was read as a scenario")


# -- documents known to be invalid: each must be refused, with the kind of error it is --------

def _tables(node, prefix=()):
    """Every table (dict) of a document, with its path: the root, [team], [[patches]][k]..."""
    if isinstance(node, dict):
        yield prefix, node
        for k, v in node.items():
            yield from _tables(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            yield from _tables(v, (*prefix, k))


def _numbers(node, prefix=()):
    """Every number of a document (in tables and lists), with its path."""
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for k, v in items:
        if isinstance(v, float | int) and not isinstance(v, bool):
            yield (*prefix, k)
        else:
            yield from _numbers(v, (*prefix, k))


def _set(doc: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(doc)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


#: keys whose value is one of a set of names, per reader
NAMED = {"robots": [("team", "graph"), ("video", "camera"), ("network", "hold"),
                    ("trigger", "mechanism")],
         "linear": [("run", "method"), ("network", "hold")]}
#: keys a table must give, per reader
REQUIRED = {"robots": [("patches", 0, "kind"), ("patches", 0, "center")],
            "linear": [("system", "A"), ("system", "E2"), ("graph", "pinning"),
                       ("observer", "G1"), ("coupling", "k"), ("disturbance", "D")]}


@st.composite
def invalid(draw, base: dict, reader: str):
    """``base`` with one change that no reader may accept, and the error type it must raise."""
    from controllers.errors import BadValue, MissingKey, UnknownKey, UnknownName

    kind = draw(st.sampled_from(["unknown key", "not finite", "unknown name", "missing"]))
    if kind == "unknown key":
        tables = [(p, t) for p, t in _tables(base)
                  if not (p and p[0] in ("_source",)) and not (p and p[-1] == "trigger")]
        path, table = draw(st.sampled_from(tables))
        key = "zz_" + draw(st.text("abcdefgh_", min_size=1, max_size=6))
        doc = copy.deepcopy(base)
        node = doc
        for k in path:
            node = node[k]
        node[key] = 1.0
        return doc, UnknownKey
    if kind == "not finite":
        path = draw(st.sampled_from([p for p in _numbers(base) if p[0] != "_source"]))
        return _set(base, path, draw(st.sampled_from([math.nan, math.inf, -math.inf]))), BadValue
    if kind == "unknown name":
        path = draw(st.sampled_from(NAMED[reader]))
        doc = copy.deepcopy(base)
        doc.setdefault(path[0], {})[path[1]] = "zz_" + draw(st.text("abc", max_size=4))
        return doc, UnknownName
    path = draw(st.sampled_from(REQUIRED[reader]))
    doc = copy.deepcopy(base)
    node = doc
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    return doc, MissingKey


def _refused_as(fn, doc, error):
    try:
        fn(doc)
    except error:
        return
    except ConfigError as exc:
        raise AssertionError(f"refused as {type(exc).__name__}, not {error.__name__}: "
                             f"{exc}") from None
    raise AssertionError(f"an invalid document was accepted (expected {error.__name__})")


@seed(21)
@FUZZ
@given(invalid(ROBOTS, "robots"))
def test_the_robot_reader_refuses_every_invalid_document_by_its_kind(case):
    _refused_as(parse_robots, *case)


@seed(21)
@FUZZ
@given(invalid(LINEAR, "linear"))
def test_the_linear_reader_refuses_every_invalid_document_by_its_kind(case):
    _refused_as(parse_linear, *case)
