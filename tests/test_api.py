"""The Python API (detc.load, detc.run, detc.paper, detc.sweep): its page's examples run, and
it validates as the command line does."""

from __future__ import annotations

import doctest
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import detc
from controllers.errors import BadOutput, BadValue, UnknownKey, UnknownName

ROOT = Path(__file__).resolve().parents[1]


def test_the_examples_of_docs_api_md_run_as_written():
    res = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                           optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 10 and res.failed == 0, res


def test_importing_detc_loads_neither_numpy_nor_mujoco_nor_viser_nor_numba():
    code = ("import sys, detc; print(sorted(m for m in "
            "('numpy', 'mujoco', 'viser', 'scipy', 'numba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    assert out == "[]"


def test_run_with_out_none_writes_no_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = detc.run("transport", seconds=0.2)
    assert list(tmp_path.iterdir()) == []
    assert run.log["t"].shape == (10,) and run.summary()["seconds_simulated"] == pytest.approx(0.2)


@pytest.mark.slow
def test_run_with_out_writes_what_the_command_writes(tmp_path):
    run = detc.run("transport", seconds=0.4, out=tmp_path / "r")
    names = {p.name for p in (tmp_path / "r").iterdir()}
    assert {"log.npz", "summary.json", "triggers.png"} <= names and "video.mp4" not in names
    saved = np.load(tmp_path / "r" / "log.npz")
    assert np.array_equal(saved["xhat"], run.log["xhat"])


@pytest.mark.parametrize("call, error", [
    (lambda: detc.load("no-such-scenario"), UnknownName),
    (lambda: detc.load("transport", bogus=1), UnknownKey),
    (lambda: detc.load("transport", team={"robot": 3}), UnknownKey),
    (lambda: detc.load("paper", seed=3), UnknownKey),
    (lambda: detc.load("transport", push={"amplitude": -1.0}), BadValue),
    (lambda: detc.run("paper"), BadValue),
    (lambda: detc.run("transport", trigger="sometimes"), UnknownName),
    (lambda: detc.run("transport", seconds=0.2, video=True), BadValue),
    (lambda: detc.run("transport", seconds=0.2, out="/etc/passwd/x"), BadOutput),
    (lambda: detc.sweep("no-such-sweep", "/tmp/never-made"), UnknownName),
])
def test_bad_input_is_refused_with_the_projects_error_type_before_anything_runs(call, error):
    with pytest.raises(error):
        call()
    assert not Path("/tmp/never-made").exists()
