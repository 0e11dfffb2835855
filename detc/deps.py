"""What to say when a dependency is missing or broken.

``detc`` registers every subcommand without importing the heavy libraries (MuJoCo, viser,
matplotlib, ...); a command imports what it needs when it runs. An ``ImportError`` raised then
is turned into one line that names the package and the command that installs it, instead of a
traceback (or a subcommand that silently does not exist).
"""

from __future__ import annotations

#: the distributions whose import name is not their own (lower case, ``-`` as ``_``)
_IMPORTED_AS = {"pillow": "PIL"}
#: an import name a distribution brings besides its own (dask's extra ``distributed``)
_ALSO_IMPORTS = {"distributed": "dask"}


def _requirements() -> list[str]:
    """The project's runtime requirements, as pyproject.toml declares them: from the installed
    metadata, else (a source tree that is not installed) from pyproject.toml itself."""
    import re
    from importlib import metadata

    try:
        reqs = [r for r in (metadata.requires("detc") or []) if "extra ==" not in r]
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        path = Path(__file__).resolve().parents[1] / "pyproject.toml"
        reqs = tomllib.loads(path.read_text())["project"]["dependencies"]
    return [re.split(r"[<>=!~;\s]", r, maxsplit=1)[0] for r in reqs]


def distributions() -> dict[str, str]:
    """import name -> the name pip installs it under, for every runtime dependency of
    pyproject.toml (the one list of them)."""
    out = {}
    for req in _requirements():
        dist = req.split("[")[0].lower()
        out[_IMPORTED_AS.get(dist, dist.replace("-", "_"))] = req
    for name, dist in _ALSO_IMPORTS.items():
        out[name] = next((r for r in out.values() if r.split("[")[0].lower() == dist), dist)
    return out


INSTALL_HINT = ("install the project with `bash tools/setup.sh` (it makes ./.venv; then run "
                "`.venv/bin/detc ...`), or `python -m pip install -e .` inside an environment "
                "of your own")


PROJECT_PACKAGES = {"controllers", "robots", "models", "scenarios", "experiments", "viewer",
                    "benchmarks", "detc"}


def is_internal(exc: ImportError) -> bool:
    """A module of the project's own packages is missing: a bug to show as it is, not a
    dependency to install."""
    name = getattr(exc, "name", None) or ""
    return "." in name and name.split(".")[0] in PROJECT_PACKAGES


def dependency_message(exc: ImportError, command: str | None = None) -> str:
    """One line naming the missing or broken package of ``exc`` and how to install it."""
    name = (getattr(exc, "name", None) or "").split(".")[0]
    what = f"`detc {command}`" if command else "detc"
    if isinstance(exc, ModuleNotFoundError) and name:
        dist = distributions().get(name, name)
        if name in PROJECT_PACKAGES:
            return (f"{what} cannot find the project's own package {name!r}: run it from the "
                    f"project's environment; {INSTALL_HINT}")
        return f"{what} needs the Python package {dist!r}, which is not installed; {INSTALL_HINT}"
    if name:
        dist = distributions().get(name, name)
        return (f"{what}: the Python package {dist!r} is installed but cannot be imported "
                f"({exc}); reinstall it: {INSTALL_HINT}")
    return f"{what}: a dependency cannot be imported ({exc}); {INSTALL_HINT}"
