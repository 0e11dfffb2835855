"""``detc results``: stamped pages written whole, kept while current, made again when their key
changes; bad input refused before anything runs; an interruption leaves no page that claims
to be complete. Tiny sections only (a 0.2 s default run, jobs that write a file): ``--quick``
itself is a command, not a test."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest

from controllers.errors import BadOutput, BadValue, UnknownName
from controllers.interrupt import Interrupted
from detc.cli import main
from detc.record import SECTION_NAMES, SECTIONS, Job, Page, run_results, select
from detc.record import stamp as st
from detc.record.pages import read_meta
from detc.record.sections import Context, Cost, _demote, _rebase, default_run


def _fake(calls: list, folder, ctx, fail: bool = False, expect: str | None = None):
    """A job that writes a figure into its folder (or, ``fail``, is interrupted after it)."""
    calls.append(sorted(p.name for p in folder.iterdir()))
    if expect is not None:
        assert (folder / expect).exists()  # what an interrupted call left: the job resumes
    (folder / "fig.png").write_bytes(b"not really a png")
    if fail:
        raise Interrupted()
    return f"The job's body, with ![fig]({folder.name}/fig.png).", "in this process"


def _section(name="one", calls=None, resumes=False, quick=True, **kw) -> Page:
    job = Job(f"fake job {name}", partial(_fake, calls if calls is not None else [], **kw))
    return Page(name, f"Page {name}", f"what {name} holds", job, job if quick else None,
                   Cost(0, "measured"), resumes=resumes)


def _run(out, sections, **kw):
    lines = []
    return run_results(out, sections=sections, command="detc results (test)",
                       log=lines.append, **kw)


def test_a_tiny_default_run_writes_a_stamped_page_with_its_digest_and_figures(tmp_path):
    calls = []

    def counted(folder, ctx):
        calls.append(folder)
        return default_run(folder, ctx, seconds=0.2, robots=2)

    tiny = Page("default-run", "The default run", "a 0.2 s run", Job("tiny run", counted),
                   None, Cost(3, "measured"))
    out = tmp_path / "results"
    (done,) = _run(out, [tiny])
    assert done.status == "made" and len(calls) == 1
    page = (out / "default-run.md").read_text()
    meta = read_meta(out / "default-run.md")
    summary = json.loads((out / "default-run" / "summary.json").read_text())
    # the stamp: commit, date, the exact command, versions, CPU, kernels
    stamp = meta["stamp"]
    assert stamp["command"] == "detc results (test)" and stamp["job"] == "tiny run"
    assert stamp["versions"] == summary["versions"] == st.versions()
    assert stamp["commit"] is None or len(stamp["commit"]) == 40
    assert any(b["internal_api"] and b["version"] and b["num_threads"] for b in stamp["blas"])
    assert set(stamp["env"]) == set(st.KERNEL_ENV) and stamp["simd"]["baseline"]
    for row in ("| made |", "| code |", "| versions |", "| CPU |", "| BLAS |",
                "| numpy SIMD |", "| kernel environment |"):
        assert row in page
    assert page.index("| stamp |") < page.index("Per robot")  # the page opens with it
    # the numbers are the run's own, the digest too; the figures sit beside the page
    assert summary["digest"] in page and f"| {summary['team']['transmissions_total']} |" in page
    assert not (out / "default-run" / "log.npz").exists()
    for png in ("consensus_error.png", "triggers.png"):
        assert (out / "default-run" / png).exists() and f"(default-run/{png})" in page
    index = (out / "index.md").read_text()
    assert "[default-run](default-run.md)" in index and "a 0.2 s run" in index


def test_a_current_page_is_kept_and_a_changed_key_makes_it_again(tmp_path, monkeypatch):
    calls, out = [], tmp_path / "r"
    sec = _section(calls=calls)
    _run(out, [sec])
    page = out / "one.md"
    mtime = page.stat().st_mtime_ns
    (kept,) = _run(out, [sec])
    assert kept.status == "kept" and len(calls) == 1 and page.stat().st_mtime_ns == mtime
    # other versions: made again, in an emptied folder (the old figures go)
    (out / "one" / "superseded.png").write_bytes(b"old")
    monkeypatch.setattr(st, "versions", lambda: {"python": "3.11", "numpy": "0.0"})
    (again,) = _run(out, [sec])
    assert again.status == "made" and len(calls) == 2
    assert calls[-1] == [".job-key.json"]  # the job started in an emptied folder
    assert not (out / "one" / "superseded.png").exists()
    assert read_meta(page)["key"]["versions"] == {"python": "3.11", "numpy": "0.0"}
    # other code: made again too
    monkeypatch.setattr(st, "code_hash", lambda root=st.ROOT: "another tree")
    assert _run(out, [sec])[0].status == "made" and len(calls) == 3
    # another job (its command): made again
    other = Page("one", "Page one", "x", Job("another command", sec.full.make), None,
                    Cost(0, "measured"))
    assert _run(out, [other])[0].status == "made" and len(calls) == 4
    # a page whose folder is gone, or lost its key, is not current (and is its own)
    import shutil

    shutil.rmtree(out / "one")
    assert _run(out, [other])[0].status == "made" and len(calls) == 5
    (out / "one" / ".job-key.json").unlink()
    assert _run(out, [other])[0].status == "made" and len(calls) == 6


def test_quick_keeps_a_current_page_of_the_full_job(tmp_path):
    calls = []
    full, quick = (Job(c, partial(_fake, calls)) for c in ("full job", "quick job"))
    sec = Page("s", "S", "s", full, quick, Cost(0, "measured"))
    out = tmp_path / "r"
    _run(out, [sec])
    assert _run(out, [sec], quick=True)[0].status == "kept" and len(calls) == 1
    _run(out / "q", [sec], quick=True)
    assert read_meta(out / "q" / "s.md")["key"]["job"] == "quick job"
    assert _run(out / "q", [sec])[0].status == "made"  # the full set replaces a quick page


def test_an_interrupted_section_leaves_no_page_claiming_to_be_complete(tmp_path, monkeypatch):
    out = tmp_path / "r"
    done_calls, calls = [], []
    first = _section("first", done_calls)
    _run(out, [first, _section("second", calls)])
    old = (out / "second.md").read_text()
    # the code changes; the second section's job is interrupted half-way
    monkeypatch.setattr(st, "code_hash", lambda root=st.ROOT: "changed")
    failing = _section("second", calls, fail=True)
    with pytest.raises(KeyboardInterrupt):
        _run(out, [first, failing])
    assert (out / "first.md").exists() and read_meta(out / "first.md")["key"]["code"] == (
        "changed")  # the section finished before it is kept, made by the new code
    assert not (out / "second.md").exists() and old  # the old page went before the job ran
    assert not list(out.glob(".*.tmp")) and not list(out.glob("*.tmp"))
    assert "| second | what second holds | *not made yet*" in (out / "index.md").read_text()
    # the next call finds nothing current for it and makes it whole
    assert [o.status for o in _run(out, [first, _section("second", calls)])] == ["kept",
                                                                                 "made"]
    assert (out / "second.md").exists()


def test_a_section_that_resumes_keeps_an_interrupted_calls_work_with_the_same_key(tmp_path):
    out, calls = tmp_path / "r", []
    with pytest.raises(KeyboardInterrupt):
        _run(out, [_section("sweep", calls, resumes=True, fail=True)])
    assert not (out / "sweep.md").exists() and (out / "sweep" / "fig.png").exists()
    _run(out, [_section("sweep", calls, resumes=True, expect="fig.png")])
    assert (out / "sweep.md").exists()
    # a section that does not resume starts afresh
    with pytest.raises(KeyboardInterrupt):
        _run(out, [_section("once", calls, fail=True)])
    _run(out, [_section("once", calls)])
    assert calls[-1] == [".job-key.json"]


def test_unknown_sections_and_unwritable_folders_are_refused_before_anything_runs(tmp_path):
    calls = []
    sec = _section(calls=calls)
    with pytest.raises(UnknownName, match="'nope'.*valid sections: one") as e:
        _run(tmp_path / "r", [sec], only=["nope"])
    assert e.value.valid == ("one",)
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    with pytest.raises(BadOutput, match="--out .*file/results"):
        _run(blocker / "results", [sec])
    with pytest.raises(BadValue, match="--workers"):
        _run(tmp_path / "r", [sec], workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(BadValue, match="--quick leaves out two"):
        _run(tmp_path / "r", [sec, _section("two", calls, quick=False)], quick=True,
             only=["two"])
    assert calls == [] and not (tmp_path / "r").exists()


def test_pages_and_folders_it_did_not_make_are_never_replaced(tmp_path):
    calls, out = [], tmp_path / "docs"
    out.mkdir()
    (out / "one.md").write_text("# A page of prose someone wrote\n")
    with pytest.raises(BadOutput, match="one.md was not made by detc results"):
        _run(out, [_section(calls=calls)])
    (out / "one.md").unlink()
    (out / "one").mkdir()
    (out / "one" / "notes.txt").write_text("mine")
    (out / "index.md").write_text("# my index\n")
    with pytest.raises(BadOutput, match="were not made"):
        _run(out, [_section(calls=calls)])
    assert calls == [] and (out / "one" / "notes.txt").exists()
    assert (out / "index.md").read_text() == "# my index\n"


def test_the_command_refuses_bad_input_by_name_with_exit_2(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["results", "--only", "nope", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'nope'" in err and "claims-loop" in err and "Traceback" not in err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["results", "--only", "paper", "--out", str(blocker / "r")]) == 2
    assert f"--out {blocker / 'r'}" in capsys.readouterr().err
    assert main(["results", "--quick", "--only", "network", "--out", str(out)]) == 2
    assert "--quick leaves out network" in capsys.readouterr().err
    assert main(["results", "--workers", "1", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(out)]) == 2
    assert not out.exists()


def test_the_table_runs_the_benchmarks_last_and_quick_is_a_subset():
    assert set(SECTION_NAMES) >= {"default-run", "paper", "claims-transport", "claims-station",
                                  "claims-loop", "sweep", "network", "bench-transport",
                                  "bench-paper"}
    order = [s.name for s in select(["bench-paper", "paper", "bench-transport"], False)]
    assert order == ["paper", "bench-transport", "bench-paper"]
    quick = [s.name for s in select(None, True)]
    assert "network" not in quick and "bench-transport" not in quick
    assert quick[-1] == "bench-paper" and quick[0] == "default-run"
    assert all(s.cost.how.startswith(("measured", "estimated")) for s in SECTIONS)
    assert sum(s.quick_cost_s or 0 for s in SECTIONS) < 300  # --quick: under 5 minutes


def test_the_code_hash_follows_the_code_and_not_the_docs(tmp_path):
    (tmp_path / "controllers").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "controllers" / "a.py").write_text("x = 1\n")
    h = st.code_hash(tmp_path)
    (tmp_path / "docs" / "results.md").write_text("a page")
    (tmp_path / "controllers" / "notes.md").write_text("not code")
    assert st.code_hash(tmp_path) == h
    (tmp_path / "controllers" / "a.py").write_text("x = 2\n")
    assert st.code_hash(tmp_path) != h


def test_the_stamp_names_the_kernel_settings_in_force(monkeypatch):
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Prescott")
    monkeypatch.delenv("NPY_DISABLE_CPU_FEATURES", raising=False)
    s = st.Stamp.now("detc results", "job", "in this process", 1.0)
    assert "`OPENBLAS_CORETYPE=Prescott`" in s.env_line()
    assert "NPY_DISABLE_CPU_FEATURES" in s.env_line()
    assert s.versions["numpy"] == np.__version__
    assert st.Stamp.from_json(json.loads(json.dumps(s.to_json()))) == s


def test_a_jobs_own_report_is_shown_with_its_links_beside_the_page():
    text = "# Sweep report\n\n![a](a.png) [csv](results.csv) [x](https://x.org/y)\n```\n# no\n```"
    assert _demote(_rebase(text, "sweep")) == (
        "## Sweep report\n\n![a](sweep/a.png) [csv](sweep/results.csv) "
        "[x](https://x.org/y)\n```\n# no\n```")


TINY_RADIO = """
name = "tiny-radio"
[[study]]
name = "range"
plant = "robots"
scenario = "transport"
seconds = 0.2
[study.grid]
seeds = [0]
range = [0.3, 2.0]
line_of_sight = [true]
[[study.mechanisms]]
name = "periodic"
period = [0.1]
[[study]]
name = "perfect"
plant = "robots"
scenario = "transport"
seconds = 0.2
[study.grid]
seeds = [0]
range = [inf]
line_of_sight = [false]
[[study.mechanisms]]
name = "periodic"
period = [0.1]
"""


@pytest.mark.slow
def test_the_radio_section_runs_the_radio_sweep_and_shows_its_radio_report(tmp_path):
    """`radio` sits beside `sweep` and `network`, runs `detc sweep radio --report` (left out
    by --quick: a smaller grid could not name the smallest range over seeds 0-11), and its
    page is the sweep's report with the radio section (here on a tiny file in its place)."""
    names = list(SECTION_NAMES)
    assert names.index("sweep") < names.index("network") < names.index("radio")
    radio = SECTIONS[names.index("radio")]
    assert radio.full.command == "detc sweep radio --report"
    assert radio.full.make.keywords == {"name": "radio"} and radio.resumes
    assert radio.quick is None and "radio" not in [s.name for s in select(None, True)]
    assert radio.cost.how.startswith(("measured", "estimated")) and radio.cost.full_s > 0
    path = tmp_path / "radio.toml"
    path.write_text(TINY_RADIO)
    folder = tmp_path / "radio"
    folder.mkdir()
    body, where = radio.full.make.func(folder, Context(workers=0), name=str(path))
    assert where == "in this process"
    assert "`detc sweep " + str(path) + "`: 3 runs" in body
    assert "### The radio: range and line of sight" in body  # demoted one level
    assert "![radio_range](radio/radio_range.png)" in body
    assert (folder / "radio_range.png").exists() and (folder / "results.csv").exists()
    assert "| perfect radio | - | `periodic(period=0.1)` | 1 |" in body
    assert "With `periodic(period=0.1)` and line of sight on, over 1 seed (0)" in body
