"""The command line: `python -m detc`, missing and broken dependencies, input refused early."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _detc(*args, env_extra=None, timeout=120):
    env = dict(os.environ)
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "detc", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _shadow(tmp_path: Path, module: str, error: str) -> dict:
    """A PYTHONPATH entry whose ``module`` raises ``error`` on import (a missing or broken
    installation), in front of the real one."""
    pkg = tmp_path / module
    pkg.mkdir()
    (pkg / "__init__.py").write_text(error)
    return {"PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}


def test_python_dash_m_detc_is_the_detc_command():
    r = _detc("--help")
    assert r.returncode == 0
    listed = r.stdout[r.stdout.index("{") + 1:r.stdout.index("}")].split(",")
    assert set(listed) == {"paper", "run", "view", "sweep", "claims", "bench", "check",
                           "model", "report", "results", "design"}


@pytest.mark.slow
def test_a_missing_dependency_names_itself_and_the_install_command(tmp_path):
    env = _shadow(tmp_path, "mujoco",
                  "raise ModuleNotFoundError(\"No module named 'mujoco'\", name='mujoco')\n")
    r = _detc("run", "--seconds", "0.1", "--no-video", "--out", str(tmp_path / "o"),
              env_extra=env)
    assert r.returncode == 5, r.stderr
    assert "needs the Python package 'mujoco'" in r.stderr
    assert "tools/setup.sh" in r.stderr and "Traceback" not in r.stderr
    # the commands that do not need it still work
    assert _detc("check", "paper", env_extra=env).returncode == 1  # a report: not certified


def test_a_broken_dependency_names_itself(tmp_path):
    env = _shadow(tmp_path, "mujoco", "raise ImportError('libGL.so.1: cannot open shared "
                                      "object file', name='mujoco')\n")
    r = _detc("model", "--out", str(tmp_path / "s.xml"), env_extra=env)
    assert r.returncode == 5
    assert "'mujoco' is installed but cannot be imported" in r.stderr
    assert "libGL.so.1" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("cmd", [["run", "--no-video"], ["paper"], ["model"],
                                 ["claims", "--seeds", "0"]])
@pytest.mark.slow
def test_a_negative_seed_is_refused_before_anything_runs(cmd, tmp_path):
    args = [cmd[0], *cmd[1:]]
    args += ["--seeds", "-1"] if cmd[0] == "claims" else ["--seed", "-1"]
    r = _detc(*args, "--out", str(tmp_path / "o"), timeout=60)
    assert r.returncode == 2
    assert "a seed is a whole number in 0..4294967295" in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_team_that_does_not_fit_under_the_payload_is_refused_with_the_limit(tmp_path):
    r = _detc("run", "--robots", "1000", "--no-video", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "1000 robots in the default slots need a payload of 22.75 x 22.75 m" in r.stderr
    assert "at most 64 robots" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("host", ["127.0.0.1", "127.8.9.1", "::1", "[::1]", "localhost",
                                  "LOCALHOST"])
def test_the_viewer_on_a_loopback_address_says_nothing(host):
    from detc.view_command import host_warning

    assert host_warning(host) is None


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "::", "fe80::1", "robots.lab"])
def test_the_viewer_on_any_other_address_warns_that_anyone_can_drive_it(host):
    from detc.view_command import host_warning

    text = host_warning(host)
    assert text.startswith("warning:") and repr(host) in text
    assert "anyone who can reach this port" in text and "drive the simulation" in text


def test_claims_refuses_two_scenarios_that_would_share_an_output_folder(tmp_path, capsys):
    from detc.cli import main

    assert main(["claims", "transport", "transport", "--out", str(tmp_path / "o")]) == 2
    assert ("would share an output folder OUT/NAME/ (transport, transport): give each "
            "scenario once") in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_command_modules_import_only_the_standard_library():
    # detc/ imports the rest inside the command that needs it (docs/architecture.md), so the
    # parser can always be built and a missing dependency named
    code = ("import sys\n"
            "before = set(sys.modules)\n"
            "import detc.args, detc.cli, detc.deps, detc.out, detc.robot_commands\n"
            "import detc.sweep_commands, detc.view_command\n"
            "print(' '.join(sorted({m.split('.')[0] for m in set(sys.modules) - before})))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    loaded = set(r.stdout.split())
    assert "detc" in loaded
    assert loaded - {"detc"} <= set(sys.stdlib_module_names)


@pytest.mark.parametrize(("text", "value"), [("0", 0), ("7", 7), ("4294967295", 2**32 - 1)])
def test_a_seed_argument_is_a_whole_number_in_the_portable_range(text, value):
    from detc.args import seed_arg

    assert seed_arg(text) == value


@pytest.mark.parametrize("text", ["-1", "4294967296", "1.5", "one", ""])
def test_a_seed_argument_out_of_range_or_not_whole_is_refused(text):
    import argparse

    from detc.args import seed_arg

    with pytest.raises(argparse.ArgumentTypeError, match="a seed is a whole number in 0.."):
        seed_arg(text)


@pytest.mark.parametrize(("text", "value"), [("max", math.inf), ("MAX ", math.inf), ("2", 2.0),
                                             ("0.25", 0.25)])
def test_a_speed_argument_is_a_positive_factor_or_max(text, value):
    from detc.args import speed_arg

    assert speed_arg(text) == value


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "fast"])
def test_a_speed_argument_that_is_not_a_positive_factor_is_refused(text):
    import argparse

    from detc.args import speed_arg

    with pytest.raises(argparse.ArgumentTypeError, match="a factor > 0 or 'max'"):
        speed_arg(text)


def test_a_robot_run_that_stops_early_exits_with_the_stopped_status(monkeypatch, tmp_path,
                                                                     capsys):
    import robots.run
    from detc.cli import main
    from detc.exits import EXIT_STOPPED

    def stops(sc, out, **kw):  # run_robots has written the partial results
        raise robots.run.RunStopped("t = 0.40 s: the payload fell", result=None)

    monkeypatch.setattr(robots.run, "run_robots", stops)
    out = tmp_path / "o"
    assert main(["run", "--no-video", "--quiet", "--out", str(out)]) == EXIT_STOPPED
    # the code the README gives for a run that stopped early
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"a robot run that stopped early (a dropped payload, a tipped robot) with " \
           f"{EXIT_STOPPED}," in readme
    # the command says what happened and where the results are, in one line
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: the run stopped: t = 0.40 s: the payload fell (logs and summary "
                   f"so far are in {out})"]


def test_a_stopped_run_prints_nothing_of_its_own(tmp_path, capsys, monkeypatch):
    """run_robots raises RunStopped and leaves the words to its caller (a sweep of many runs
    would otherwise print a line per stopped run)."""
    import robots.plant
    from robots.run import RunStopped, run_robots
    from scenarios.robots import load_robot_scenario

    monkeypatch.setattr(robots.plant.RobotPlant, "status", lambda self: "the payload fell")
    sc = load_robot_scenario("transport", seconds=0.1)
    with pytest.raises(RunStopped, match="the payload fell") as stop:
        run_robots(sc, tmp_path / "o", video=False, progress=False, figures=False)
    assert stop.value.result.stopped.endswith("the payload fell")
    assert (tmp_path / "o" / "summary.json").exists()  # the run so far is written
    assert capsys.readouterr().err == ""


@pytest.fixture
def unwritable(tmp_path) -> Path:
    """A folder in which no file can be written: read-only by its mode, or, for root (whom
    modes do not stop), /sys, a file system that takes no files."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o500)
    if not os.access(folder, os.W_OK):
        yield folder
    elif Path("/sys").is_dir() and _takes_no_file("/sys"):
        yield Path("/sys")
    else:
        pytest.skip("no folder here refuses a file")
    folder.chmod(0o700)


def _takes_no_file(folder: str) -> bool:
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            return False
    except OSError:
        return True


#: every command that writes, with an output (``{}``: the place to write) and its input
WRITERS = {
    "paper": ["paper", "--out", "{}"],
    "run": ["run", "--no-video", "--out", "{}"],
    "model": ["model", "--out", "{}/scene.xml"],
    "sweep": ["sweep", "quick", "--out", "{}"],
    "report": ["report", "{}"],
    "claims": ["claims", "--seeds", "0", "--out", "{}"],
    "claims of two": ["claims", "transport", "station", "--out", "{}"],
    "results": ["results", "--only", "paper", "--out", "{}"],
}


def _refused(argv, capsys) -> str:
    from detc.cli import main
    from detc.exits import EXIT_CONFIG

    assert main(argv) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err  # one line, no traceback
    return err


@pytest.mark.parametrize("command", WRITERS, ids=list(WRITERS))
def test_an_output_folder_that_cannot_be_made_is_refused_before_anything_runs(
        command, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    target = blocker / "x"
    argv = [a.format(target) for a in WRITERS[command]]
    err = _refused(argv, capsys)
    assert f"{blocker} is a file, not a folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing was written


@pytest.mark.parametrize("command", WRITERS, ids=list(WRITERS))
def test_an_output_folder_that_cannot_be_written_is_refused_before_anything_runs(
        command, unwritable, capsys):
    before = sorted(p.name for p in unwritable.iterdir())
    argv = [a.format(unwritable) for a in WRITERS[command]]
    err = _refused(argv, capsys)
    assert f" in {unwritable}: " in err  # cannot write in it, or make a folder in it
    assert sorted(p.name for p in unwritable.iterdir()) == before


def test_the_output_checks_raise_bad_output_and_make_nothing(tmp_path, unwritable):
    from controllers.errors import BadOutput
    from detc.out import check_out_dir, check_out_file

    new = tmp_path / "a" / "b"
    assert check_out_dir(new) == new and not (tmp_path / "a").exists()
    assert check_out_file(new / "scene.xml") == new / "scene.xml"
    assert check_out_dir(tmp_path) == tmp_path
    with pytest.raises(BadOutput, match="cannot make a folder in"):
        check_out_dir(unwritable / "new")
    with pytest.raises(BadOutput, match="is a folder, not a file"):
        check_out_file(tmp_path)
    existing = tmp_path / "scene.xml"
    existing.write_text("<mujoco/>")
    assert check_out_file(existing) == existing and existing.read_text() == "<mujoco/>"


def test_sweep_help_lists_every_builtin_sweep():
    from experiments.sweep import builtin_sweeps

    text = _detc("sweep", "--help").stdout
    assert "network" in builtin_sweeps()
    assert f"a built-in sweep ({', '.join(builtin_sweeps())})" in " ".join(text.split())


def test_a_missing_packages_install_name_comes_from_pyproject():
    """detc/deps.py names a missing package by pyproject.toml's dependency list (no copy of
    it): every runtime dependency, numba included, under its import name."""
    import re
    import tomllib

    from detc.deps import distributions

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {re.split(r"[<>=!~;\s]", r, maxsplit=1)[0] for r in declared}
    got = distributions()
    assert set(got.values()) == names
    assert got["PIL"] == "pillow" and got["numba"] == "numba"
    assert got["distributed"] == got["dask"] == "dask[distributed]"


def test_detc_check_in_this_process_prints_the_certificate(capsys):
    from detc.cli import main
    from detc.exits import EXIT_CONFIG, EXIT_NOT_CERTIFIED

    code = main(["check", "paper"])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "conditions of the paper for scenario 'paper' (two readings; " \
        "docs/theorems.md derives them):"
    verdict = next(line for line in out if line.startswith("certificate: the "))
    assert (code == 0) == verdict.endswith(": certified")
    assert code in (0, EXIT_NOT_CERTIFIED)
    assert main(["check", "no_such_scenario"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no_such_scenario" in err


@pytest.mark.parametrize("raised, code, words", [
    ("diverged", 3, "error: the run diverged: "),
    ("dependency", 5, "needs the Python package 'mujoco'"),
    ("interrupt", 130, "interrupted"),
])
def test_a_command_that_fails_exits_with_its_status_and_one_line(monkeypatch, capsys, raised,
                                                                  code, words):
    import detc.cli as cli
    from controllers.errors import SimulationDiverged

    def fails(args):
        if raised == "diverged":
            raise SimulationDiverged("x non-finite at t = 1 s", 1.0, 0)
        if raised == "dependency":
            raise ModuleNotFoundError("no module named mujoco", name="mujoco")
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_check", fails)
    assert cli.main(["check", "paper"]) == code
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
