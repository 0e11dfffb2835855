"""The files of ``detc results``: a page with its stamp, written atomically, and the index.

A page's first line is an HTML comment holding its section, its key and its stamp as JSON
(:func:`read_meta` reads it back, to decide whether the page is current). A page is written
to a hidden temporary file beside it and renamed into place (:func:`write_atomic`), so a page
that exists is complete: an interrupted job leaves no page, or the old one, never half of one.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from .sections import Page, quick_note
from .stamp import Stamp

_META = re.compile(r"^<!-- detc results (\{.*\}) -->$")
INDEX = "index.md"
INDEX_MARK = "<!-- detc results index -->"


def temp_path(path: Path) -> Path:
    """The hidden file a page is written to before it is renamed into place."""
    return path.with_name(f".{path.name}.tmp")


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    tmp = temp_path(path)
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def page_text(section: Page, key: dict, stamp: Stamp, body: str) -> str:
    """A whole page: the meta line, the title, the stamp, the job's body."""
    meta = {"section": section.name, "key": key, "stamp": stamp.to_json()}
    return "\n".join([f"<!-- detc results {json.dumps(meta, sort_keys=True)} -->",
                      f"# {section.title}", "", *stamp.table(), "", body.rstrip(), ""])


def read_meta(path: Path) -> dict | None:
    """The meta line of a page made by ``detc results`` (None: no such page, or not one)."""
    try:
        with open(path) as fh:
            first = fh.readline().rstrip("\n")
        m = _META.match(first)
        return json.loads(m.group(1)) if m else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def index_text(out: Path, sections, current: dict, quick_keys: dict, stamp_line: str) -> str:
    """``index.md``: every page with its stamp and what it holds (or why it is missing), and
    what ``--quick`` omits and the full set costs. ``current`` and ``quick_keys`` map a
    section's name to the key of its full and quick job now (a page with neither is out of
    date)."""
    lines = [INDEX_MARK, "# Results", "",
             "Every page here is made by `detc results` from runs; its numbers are read from "
             "the jobs' own outputs (summary.json, results.csv, claims.md). Each opens with a "
             "stamp: the commit of the code that made it, the date, the exact command, the "
             "versions, the CPU and the kernel settings in force. A page made by other code, "
             "other versions or another job is made again by the next `detc results`; a "
             "current one is kept.", "",
             "| page | what it holds | made (commit, date, versions) | job | took |",
             "| --- | --- | --- | --- | --- |"]
    made = []
    for sec in sections:
        meta = read_meta(out / f"{sec.name}.md")
        if meta is None:
            why = ("*not made yet*" + ("" if sec.quick else " (`--quick` omits it)"))
            lines.append(f"| {sec.name} | {sec.holds} | {why} | `{sec.full.command}` | - |")
            continue
        st = Stamp.from_json(meta["stamp"])
        made.append(st.wall_s)
        state = "" if meta["key"] in (current.get(sec.name), quick_keys.get(sec.name)) else (
            " **out of date** (other code, versions or job)")
        lines.append(f"| [{sec.name}]({sec.name}.md) | {sec.holds} | {st.short()}{state} | "
                     f"`{st.job}` | {st.wall_s:.0f} s |")
    lines += ["", f"The pages present took {sum(made) / 60:.1f} min in all (measured: the sum "
              "of their stamps).", "",
              "## `--quick`, and what the full set costs", "", quick_note(sections), "",
              "| page | under `--quick` | full job | its cost on 2 cores |",
              "| --- | --- | --- | --- |"]
    for sec in sections:
        q = ("omitted" if sec.quick is None else "the same" if sec.quick is sec.full
             else f"`{sec.quick.command}`")
        lines.append(f"| {sec.name} | {q} | `{sec.full.command}` | {sec.cost.text()} |")
    lines += ["", stamp_line, ""]
    return "\n".join(lines)
