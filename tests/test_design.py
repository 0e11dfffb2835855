"""`detc design` (the SDP, an optional extra) and `detc check` of what it prints (numpy only)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
HAS_SOLVER = all(importlib.util.find_spec(m) is not None for m in ("cvxpy", "clarabel"))
needs_solver = pytest.mark.skipif(not HAS_SOLVER, reason="the optional extra `design` "
                                  "(cvxpy, clarabel) is not installed")

#: `detc design paper --gain 0.3`, as printed (margins 0.05; Clarabel 0.11, cvxpy 1.9)
PAPER_DESIGN = """\
[observer]
G1 = 0.092539935
G2 = 0.2680896
P = 0.093222999

[coupling]
k = 0.3

[check]
reading = "proof"
H1 = 3.0950579
"""


def _detc(*args, timeout=180, env=None):
    return subprocess.run([sys.executable, "-m", "detc", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


def _variant(tmp_path, body: str, name="designed") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'extends = "paper"\nname = "{name}"\n{body}')
    return path


@pytest.mark.slow
def test_committed_design_is_certified_by_numpy_alone(tmp_path):
    """The pasted design certifies the proof reading with no solver (cvxpy shadowed by a
    module that refuses to import); the printed reading of the same scenario is not
    certified (2 d ||H||^2) and says so."""
    shadow = tmp_path / "shadow" / "cvxpy"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('no solver here')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shadow.parent), str(ROOT)])}
    r = _detc("check", str(_variant(tmp_path, PAPER_DESIGN)), env=env)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "proof reading: 17 of 17 lines certified: certified" in out
    assert "printed reading:" in out and "printed reading: 10 of 17" in out
    assert "certificate: the proof reading ([check] reading): certified" in out
    assert "at the committed H_i1 = [[3.0951]]" in out


@pytest.mark.slow
def test_check_prints_both_readings_for_the_presets():
    for name in ("paper", "transport"):
        r = _detc("check", name)
        assert r.returncode == 1, r.stderr  # a report whose certificate fails: exit 1
        assert "[printed] Theorem 1 (3.8), follower 1" in r.stdout
        assert "[proof] Theorem 3 (3.27) matrix, every K in the gains' box" in r.stdout
        assert "printed reading: " in r.stdout and "proof reading: " in r.stdout
        assert "certificate: the proof reading (the default): NOT certified" in r.stdout


@pytest.mark.slow
def test_check_reading_key(tmp_path):
    r = _detc("check", str(_variant(tmp_path, '[check]\nreading = "printed"\n')))
    assert "certificate: the printed reading ([check] reading)" in r.stdout
    assert r.returncode == (0 if "([check] reading): certified" in r.stdout else 1)
    r = _detc("check", str(_variant(tmp_path, '[check]\nreading = "loose"\n')))
    assert r.returncode == 2 and "[check] reading = 'loose' is not a reading" in r.stderr
    r = _detc("check", str(_variant(tmp_path, "[check]\nH1 = [[1.0, 2.0]]\n")))
    assert r.returncode == 2 and "[check] H1" in r.stderr


@pytest.mark.slow
def test_a_committed_h_that_is_not_positive_is_not_certified(tmp_path):
    body = PAPER_DESIGN.replace("H1 = 3.0950579", "H1 = 0.01")
    r = _detc("check", str(_variant(tmp_path, body)))
    assert r.returncode == 1
    assert "the committed H_i has eigenvalue" in r.stdout
    assert "certificate: the proof reading ([check] reading): NOT certified" in r.stdout


def test_design_without_the_solver_names_the_packages(monkeypatch, capsys):
    from detc import cli, design_command

    monkeypatch.setattr(design_command, "missing_design_packages", lambda: ["cvxpy"])
    assert cli.main(["design", "paper"]) == cli.EXIT_DEPENDENCY
    err = capsys.readouterr().err
    assert "optional package 'cvxpy'" in err and "'.[design]'" in err


@needs_solver
def test_design_is_reproducible_and_matches_the_committed_one():
    from experiments.design import design, design_toml, problem_of

    texts = [design_toml(design(problem_of("paper", gain=0.3))) for _ in range(2)]
    assert texts[0] == texts[1]
    body = "\n".join(line for line in texts[0].splitlines() if not line.startswith("#"))
    got = [float(w) for w in body.replace("[", " ").replace("]", " ").replace(",", " ").split()
           if w[0].isdigit() or w[0] == "-"]
    want = [float(w) for w in PAPER_DESIGN.split() if w[0].isdigit() or w[0] == "-"]
    np.testing.assert_allclose(got, want, rtol=1e-5)


@needs_solver
def test_design_for_the_robots_needs_the_accelerometer():
    from experiments.design import DesignFailed, design, problem_of

    # today's y = [x; v - u]: P_i E2 cannot be >= I, so no H_i
    with pytest.raises(DesignFailed, match="--sensors imu"):
        design(problem_of("transport", gain=0.3))
    # the transport's k = 1: the trigger's r1 + 1/c2 < r4 and the matrix of (3.27) conflict
    with pytest.raises(DesignFailed, match=r"r1 \+ 1/c2 < r4"):
        design(problem_of("transport", sensors="imu"))
    des = design(problem_of("transport", sensors="imu", gain=0.3))
    # measured: c1 = c2 = 0.593 (0.641 at zero margin), the observer's decay rate 1.74
    assert des.c1 == pytest.approx(0.5926, abs=1e-3) and des.c2 == des.c1
    assert all(v > 0 for k, v in des.margins.items() if not k.startswith("P_i E2"))


def test_design_refuses_bad_options():
    from controllers.errors import BadValue
    from experiments.design import design, problem_of

    with pytest.raises(BadValue, match="margin"):
        design(problem_of("paper", gain=0.3), margin=0.0)
    with pytest.raises(BadValue, match="imu"):
        problem_of("paper", sensors="imu")


def test_design_refuses_a_directed_graph_and_a_schedule(tmp_path):
    from controllers.errors import BadValue
    from experiments.design import problem_of

    with pytest.raises(BadValue, match="has a switching schedule: the design certifies"):
        problem_of("paper_switching")
    path = tmp_path / "directed.toml"
    path.write_text('extends = "paper"\n[graph]\nn = 5\ndirected = true\n'
                    "edges = [[0, 2], [2, 1], [1, 4], [4, 3], [3, 2]]\n")
    with pytest.raises(BadValue, match="has a directed graph: .*not covered"):
        problem_of(str(path))
