"""Progress suits where it runs (robots/progress.py): a bar on a terminal, plain lines at each
tenth of the work elsewhere, and never a carriage return in a log file."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

from robots.progress import LineProgress, progress_bar

ROOT = Path(__file__).resolve().parents[1]


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_one_plain_line_per_tenth():
    out = io.StringIO()
    bar = progress_bar(1000, "step", "transport (dynamic)", stream=out)
    assert isinstance(bar, LineProgress)
    for k in range(1000):
        bar.update(1)
        if k == 500:
            bar.set_postfix_str("failed 0")
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in out.getvalue()
    assert [ln.split(":")[1].split()[0] for ln in lines] == [f"{100 * k}/1000"
                                                             for k in range(1, 11)]
    assert lines[0].startswith("transport (dynamic): 100/1000 steps, ")
    assert lines[-1].startswith("transport (dynamic): 1000/1000 steps, ")
    assert lines[-1].endswith(", failed 0") and not lines[0].endswith("failed 0")
    empty = io.StringIO()
    LineProgress(0, "run", "none", empty).update(3)
    assert empty.getvalue() == ""


def test_on_a_terminal_a_bar():
    tty = _Tty()
    bar = progress_bar(10, "run", "quick", stream=tty)
    bar.update(10)
    bar.close()
    assert type(bar).__name__ == "tqdm" and "\r" in tty.getvalue()


@pytest.mark.slow
def test_a_redirected_run_writes_no_carriage_returns(tmp_path):
    """`detc run` with stderr into a file: a few whole lines of progress, no bar updates."""
    err = tmp_path / "err.txt"
    with open(err, "w") as fh:
        r = subprocess.run([sys.executable, "-m", "detc", "run", "--no-video", "--seconds",
                            "1", "--robots", "3", "--out", str(tmp_path / "o")], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=fh, timeout=300)
    assert r.returncode == 0
    text = err.read_text()
    assert "\r" not in text
    assert sum("/50 steps" in line for line in text.splitlines()) == 10
