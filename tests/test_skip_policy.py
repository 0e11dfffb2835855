"""The suite's skip policy (tests/conftest.py): under CI a skip fails the run unless the test
declares it may skip; outside CI a skip is a skip."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pytest(folder: Path, ci: bool) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(ROOT)
    if ci:
        env["CI"] = "true"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(folder)], cwd=folder, env=env, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.slow
def test_an_undeclared_skip_fails_ci_and_a_declared_one_does_not(tmp_path):
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    may_skip: allowed\n")
    (tmp_path / "test_a.py").write_text(
        "import pytest\n\n"
        "def test_runs():\n    assert True\n\n"
        "@pytest.mark.may_skip('no chromium here')\n"
        "def test_declared():\n    pytest.skip('no chromium here')\n")
    assert _pytest(tmp_path, ci=True).returncode == 0
    (tmp_path / "test_b.py").write_text(
        "import pytest\n\ndef test_undeclared():\n    pytest.skip('numba is missing')\n")
    r = _pytest(tmp_path, ci=True)
    assert r.returncode == 1
    assert "CI: 1 test(s) skipped without @pytest.mark.may_skip: test_b.py::test_undeclared" \
        in r.stdout
    assert _pytest(tmp_path, ci=False).returncode == 0
