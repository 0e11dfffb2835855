"""Where a command writes: refused before any work runs when it cannot be made or written.

Every command that writes (``paper``, ``run``, ``model``, ``sweep``, ``report``, ``claims``,
``results``) checks its output first, so that ``--out /etc/passwd/x`` ends with one line
(``error: --out /etc/passwd/x: /etc/passwd is a file, not a folder``, exit status 2) instead
of a traceback after minutes of simulation. The check makes nothing: the folder is made by the
job, and a refused command leaves no empty folder behind.

Like every module of :mod:`detc`, this one imports only the standard library at the top.
"""

from __future__ import annotations

import tempfile
from pathlib import Path


def _bad_output(message: str):
    from controllers.errors import BadOutput

    return BadOutput(message)


def _nearest_existing(path: Path) -> Path:
    """The absolute ``path`` itself when it exists, else its nearest ancestor that does."""
    path = path.absolute()
    return next((p for p in (path, *path.parents) if p.exists()), Path(path.anchor))


def _probe(folder: Path) -> OSError | None:
    """The error of writing a file in ``folder`` (None when it can be written): a real write,
    because permission bits do not say it all (a read-only mount, a special file system)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return exc
    return None


def _reason(error: OSError) -> str:
    return (error.strerror or str(error)).lower()


def _folder_problem(path: Path) -> str | None:
    """Why the folder ``path`` cannot be made or written, or None when it can."""
    existing = _nearest_existing(path)
    if not existing.is_dir():
        return f"{existing} is a file, not a folder"
    error = _probe(existing)
    if error is None:
        return None
    action = "cannot write in" if existing == path.absolute() else "cannot make a folder in"
    return f"{action} {existing}: {_reason(error)}"


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is a folder that can be written, or one that
    can be made (its nearest existing ancestor is a folder that can be written); else a
    :class:`controllers.errors.BadOutput` naming ``what`` (the option), the path and why."""
    path = Path(path)
    problem = _folder_problem(path)
    if problem is not None:
        raise _bad_output(f"{what} {path}: {problem}")
    return path


def check_out_file(path: str | Path, what: str = "--out") -> Path:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there (not a folder; an
    existing file that can be written, or a new one in a folder that :func:`check_out_dir`
    accepts); else a :class:`controllers.errors.BadOutput` naming ``what``, the path and why."""
    path = Path(path)
    if path.is_dir():
        raise _bad_output(f"{what} {path}: {path} is a folder, not a file")
    problem = _folder_problem(path.parent)
    if problem is not None:
        raise _bad_output(f"{what} {path}: {problem}")
    if path.exists():
        try:
            with open(path, "ab"):  # opened to append, nothing written: the file is unchanged
                pass
        except OSError as exc:
            raise _bad_output(f"{what} {path}: cannot write the file: {_reason(exc)}") from None
    return path
