"""The stamp of a results page: what made it, when, where, with which versions and kernels.

A stamp says everything that decides a page's numbers and lets a reader on another machine
compare: the commit of the code (and whether the code folders differ from it), the date, the
exact command, the python / numpy / scipy / mujoco versions, the CPU model, and the kernel
settings in force: every BLAS library loaded (threadpoolctl's ``internal_api``, ``version``,
``architecture``, i.e. the OpenBLAS core type it chose, and ``num_threads``), numpy's SIMD
features (its baseline and which of its dispatch targets this CPU runs), and the environment
variables that change those choices (:data:`KERNEL_ENV`).

The *key* of a page (:func:`page_key`) is what decides whether a page is still current: the
content of the code (:func:`code_hash`: the files of the packages that compute results, not
the docs, the tests or the results themselves, so committing the pages or editing the README
does not make them stale), the versions, and the job's command; a benchmark's key also holds
the CPU model (its numbers are about the machine).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: the folders and files whose content makes the results (the code hash covers them)
CODE_DIRS = ("controllers", "models", "robots", "scenarios", "experiments", "benchmarks", "detc")
CODE_FILES = ("pyproject.toml",)
CODE_SUFFIXES = (".py", ".toml", ".xml")

#: environment variables that change which kernels numpy, OpenBLAS and glibc run
KERNEL_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "NPY_DISABLE_CPU_FEATURES",
              "GLIBC_TUNABLES")


def code_files(root: Path = ROOT) -> list[Path]:
    """The files of :data:`CODE_DIRS` (with a suffix of :data:`CODE_SUFFIXES`) and
    :data:`CODE_FILES`, relative to ``root``, sorted."""
    files = [Path(f) for f in CODE_FILES if (root / f).is_file()]
    for d in CODE_DIRS:
        files += [p.relative_to(root) for p in (root / d).rglob("*")
                  if p.suffix in CODE_SUFFIXES and p.is_file()
                  and "__pycache__" not in p.parts]
    return sorted(files, key=lambda p: p.as_posix())


def code_hash(root: Path = ROOT) -> str:
    """A SHA-256 of the code: every file of :func:`code_files`, its path and its content."""
    h = hashlib.sha256()
    for rel in code_files(root):
        h.update(rel.as_posix().encode() + b"\0")
        h.update(hashlib.sha256((root / rel).read_bytes()).digest())
    return h.hexdigest()


def _git(*args: str, root: Path = ROOT) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=20, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def git_state(root: Path = ROOT) -> dict:
    """``commit`` (HEAD, None outside a git checkout), ``dirty`` (whether the code folders
    differ from it, untracked files included; None when unknown) and ``changed`` (those
    paths, at most 20)."""
    head = _git("rev-parse", "HEAD", root=root)
    if head is None:
        return {"commit": None, "dirty": None, "changed": []}
    status = _git("status", "--porcelain", "--", *CODE_DIRS, *CODE_FILES, root=root)
    changed = [] if status is None else [ln[3:] for ln in status.splitlines() if ln.strip()]
    return {"commit": head.strip(), "dirty": None if status is None else bool(changed),
            "changed": changed[:20]}


def versions() -> dict[str, str]:
    """python, numpy, scipy, mujoco: the versions a run's numbers depend on (as in a run's
    summary.json)."""
    from robots.result import run_versions

    return run_versions()


def cpu() -> dict:
    """The CPU model (from /proc/cpuinfo), the cores, and whether it has AVX2 and AVX-512F."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key.strip() == "model name":
                    model = value.strip()
                elif key.strip() == "flags":
                    flags = set(value.split())
                    break
    except OSError:
        pass
    return {"model": model, "cores": os.cpu_count(), "avx2": "avx2" in flags if flags else None,
            "avx512f": "avx512f" in flags if flags else None}


def blas() -> list[dict]:
    """Every BLAS library loaded in this process (numpy's and scipy's), as threadpoolctl sees
    it: ``library`` (the package that ships it), ``internal_api``, ``version``,
    ``architecture`` (the core type OpenBLAS chose for this CPU), ``num_threads``."""
    import scipy.linalg  # noqa: F401  (loads scipy's own BLAS, so that it is listed)
    from threadpoolctl import threadpool_info

    out = []
    for lib in threadpool_info():
        if lib.get("user_api") != "blas":
            continue
        folder = Path(lib.get("filepath") or "").parent.name
        out.append({"library": folder.removesuffix(".libs") or lib.get("prefix"),
                    "internal_api": lib.get("internal_api"), "version": lib.get("version"),
                    "architecture": lib.get("architecture") or lib.get("corename"),
                    "num_threads": lib.get("num_threads")})
    return out


def simd() -> dict:
    """numpy's SIMD: its ``baseline`` (compiled in), and of its dispatch targets the ones this
    CPU runs (``dispatched``) and the ones it does not (``not_dispatched``), after
    ``NPY_DISABLE_CPU_FEATURES``."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as mu
    found = mu.__cpu_features__
    dispatch = list(mu.__cpu_dispatch__)
    return {"baseline": list(mu.__cpu_baseline__),
            "dispatched": [f for f in dispatch if found.get(f)],
            "not_dispatched": [f for f in dispatch if not found.get(f)]}


def kernel_env() -> dict[str, str | None]:
    """The values of :data:`KERNEL_ENV` in this process (None: unset)."""
    return {k: os.environ.get(k) for k in KERNEL_ENV}


def page_key(code: str, vers: dict, job: str, machine: str | None = None) -> dict:
    """What a page's numbers depend on: the code hash, the versions, the job's command, and
    for a benchmark the machine (its CPU model)."""
    key = {"code": code, "versions": dict(vers), "job": job}
    if machine is not None:
        key["machine"] = machine
    return key


@dataclass
class Stamp:
    """The stamp of one page (see the module docstring); ``where`` says where the runs ran."""

    command: str
    job: str
    where: str
    wall_s: float
    commit: str | None = None
    dirty: bool | None = None
    changed: list = field(default_factory=list)
    date: str = ""
    versions: dict = field(default_factory=dict)
    cpu: dict = field(default_factory=dict)
    blas: list = field(default_factory=list)
    simd: dict = field(default_factory=dict)
    env: dict = field(default_factory=dict)

    @classmethod
    def now(cls, command: str, job: str, where: str, wall_s: float,
            vers: dict | None = None) -> Stamp:
        """The stamp of a page finished now, in this process."""
        return cls(command=command, job=job, where=where, wall_s=float(wall_s),
                   **git_state(), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                   versions=vers if vers is not None else versions(), cpu=cpu(), blas=blas(),
                   simd=simd(), env=kernel_env())

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> Stamp:
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in data.items() if k in names})

    def code_line(self) -> str:
        if self.commit is None:
            return "not a git checkout (the code's hash is in the page's first line)"
        state = {None: "state unknown", False: "clean: the code folders equal the commit",
                 True: "dirty: " + ", ".join(f"`{p}`" for p in self.changed)
                 + " differ from the commit"}[self.dirty]
        return f"commit `{self.commit[:12]}` ({state})"

    def versions_line(self) -> str:
        first = [k for k in ("python", "numpy", "scipy", "mujoco") if k in self.versions]
        names = first + sorted(set(self.versions) - set(first))
        return ", ".join(f"{k} {self.versions[k]}" for k in names)

    def cpu_line(self) -> str:
        c = self.cpu

        def yes(v):
            return "?" if v is None else ("yes" if v else "no")

        return (f"{c.get('model', '?')}, {c.get('cores', '?')} cores (AVX2: "
                f"{yes(c.get('avx2'))}, AVX-512F: {yes(c.get('avx512f'))})")

    def blas_line(self) -> str:
        if not self.blas:
            return "none loaded"
        return "; ".join(f"{b['library']}: {b['internal_api']} {b['version']}, "
                         f"{b['architecture']}, {b['num_threads']} threads" for b in self.blas)

    def simd_line(self) -> str:
        s = self.simd
        return (f"baseline {' '.join(s.get('baseline', [])) or '-'}; dispatched on this CPU: "
                f"{' '.join(s.get('dispatched', [])) or 'none'}; not on it: "
                f"{' '.join(s.get('not_dispatched', [])) or 'none'}")

    def env_line(self) -> str:
        unset = [k for k, v in self.env.items() if v is None]
        set_ = [f"`{k}={v}`" for k, v in self.env.items() if v is not None]
        return "; ".join(set_ + ([", ".join(unset) + " unset"] if unset else []))

    def table(self) -> list[str]:
        """The stamp as a Markdown table (the first thing on a page)."""
        rows = [("made", f"{self.date} by `{self.command}`, in {self.wall_s:.0f} s"),
                ("job", f"`{self.job}`, {self.where}"),
                ("code", self.code_line()),
                ("versions", self.versions_line()),
                ("CPU", self.cpu_line()),
                ("BLAS", self.blas_line()),
                ("numpy SIMD", self.simd_line()),
                ("kernel environment", self.env_line())]
        return ["| stamp | |", "| --- | --- |"] + [f"| {k} | {v} |" for k, v in rows]

    def short(self) -> str:
        """One line for the index: commit, date, versions."""
        commit = "no commit" if self.commit is None else f"`{self.commit[:12]}`" + (
            " (dirty)" if self.dirty else "")
        return f"{commit}, {self.date}, {self.versions_line()}"
