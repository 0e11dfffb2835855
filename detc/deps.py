"""What to say when a dependency is missing or broken.

``detc`` registers every subcommand without importing the heavy libraries (MuJoCo, viser,
matplotlib, ...); a command imports what it needs when it runs. An ``ImportError`` raised then
is turned into one line that names the package and the command that installs it, instead of a
traceback (or, as before, a subcommand that silently did not exist).
"""

from __future__ import annotations

#: import name -> the name pip installs it under (pyproject.toml's dependencies)
DISTRIBUTIONS = {
    "mujoco": "mujoco",
    "numpy": "numpy",
    "scipy": "scipy",
    "viser": "viser",
    "imageio": "imageio",
    "imageio_ffmpeg": "imageio-ffmpeg",
    "matplotlib": "matplotlib",
    "tqdm": "tqdm",
    "threadpoolctl": "threadpoolctl",
    "dask": "dask[distributed]",
    "distributed": "dask[distributed]",
    "PIL": "pillow",
}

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
        dist = DISTRIBUTIONS.get(name, name)
        if name in PROJECT_PACKAGES:
            return (f"{what} cannot find the project's own package {name!r}: run it from the "
                    f"project's environment; {INSTALL_HINT}")
        return f"{what} needs the Python package {dist!r}, which is not installed; {INSTALL_HINT}"
    if name:
        dist = DISTRIBUTIONS.get(name, name)
        return (f"{what}: the Python package {dist!r} is installed but cannot be imported "
                f"({exc}); reinstall it: {INSTALL_HINT}")
    return f"{what}: a dependency cannot be imported ({exc}); {INSTALL_HINT}"
