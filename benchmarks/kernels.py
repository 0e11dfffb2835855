"""Does a robot run give the same bits under other kernels?

Runs ``detc run`` (seed 0, no video) in a subprocess under each kernel setting below, which a
process can only choose before it starts, and compares every array of ``log.npz`` with the
machine's own kernels', bit for bit; prints each setting's first differing step and arrays,
and the run's messages and RMS consensus error::

    python -m benchmarks.kernels                      # the default scenario, 6 s
    python -m benchmarks.kernels --seconds 20         # the 20 s default run
    python -m benchmarks.kernels --scenario loop      # another scenario
    python -m benchmarks.kernels --preload            # with MuJoCo's sincos fixed (below)

The settings: OpenBLAS's kernel forced to an old one (``Prescott``: OpenBLAS then runs its
SSE kernels, reported as Katmai) and to the one an AVX2 machine picks (``Haswell``); numpy's
AVX2/FMA dispatch off (``X86_V3``, the name of that feature group in numpy >= 2.4: only its
baseline loops); glibc's libm told that the CPU has neither AVX2 nor FMA (its SSE2/AVX
variants instead of the FMA ones). The AVX-512 paths (numpy's SVML loops, OpenBLAS's
SkylakeX kernels) cannot be forced on an AVX2 machine. :func:`in_force` reports what numpy
and OpenBLAS see under each setting, so a misspelt setting shows.

The run's own numbers come from kernel-independent operations (:mod:`controllers.portable`),
so the first four settings agree. Under the glibc setting MuJoCo's own ``sincos`` (its only
libm call on the path of ``mj_step`` here: the free joints' quaternion integration) gives
other bits. ``--preload`` compiles ``tools/det_sincos.c`` (gcc) and ``LD_PRELOAD``\\ s it, which
gives MuJoCo a sincos of ``controllers.portable``'s arithmetic: then all five settings agree.
A diagnosis, not a fix: a library preloaded by the environment is exactly the pin the project
avoids.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SETTINGS = {
    "machine": {},
    "OPENBLAS_CORETYPE=Prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "OPENBLAS_CORETYPE=Haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "NPY_DISABLE_CPU_FEATURES=X86_V3": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
    "GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"},
}
#: the setting under which MuJoCo's own sincos differs (module docstring)
MUJOCO_SINCOS = "GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA"
_KNOBS = ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES",
          "GLIBC_TUNABLES")
ROOT = Path(__file__).resolve().parent.parent


def environment(env_extra: dict) -> dict:
    """This process's environment without any kernel setting, plus ``env_extra``."""
    env = {k: v for k, v in os.environ.items() if k not in _KNOBS}
    env.update(env_extra)
    return env


def in_force(env_extra: dict) -> dict:
    """What a fresh interpreter with ``env_extra`` sees: numpy's X86_V3 (AVX2 + FMA) dispatch
    and OpenBLAS's kernel."""
    probe = ("import json, numpy\n"
             "from numpy._core._multiarray_umath import __cpu_features__ as f\n"
             "try:\n"
             "    from threadpoolctl import threadpool_info\n"
             "    arch = [i.get('architecture') for i in threadpool_info()]\n"
             "except ImportError:\n"
             "    arch = None\n"
             "print(json.dumps({'numpy_x86_v3': f.get('X86_V3'), 'openblas': arch}))\n")
    out = subprocess.run([sys.executable, "-c", probe], env=environment(env_extra), check=True,
                         capture_output=True, text=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def run_under(env_extra: dict, out: Path, seconds: float | None = 6.0,
              scenario: str = "transport") -> dict:
    """``detc run scenario`` (seed 0, video off) in a fresh interpreter with ``env_extra``;
    its summary."""
    cmd = [sys.executable, "-m", "detc", "run", scenario, "--no-video", "--quiet",
           "--out", str(out)]
    if seconds is not None:
        cmd += ["--seconds", str(seconds)]
    subprocess.run(cmd, check=True, env=environment(env_extra), capture_output=True, text=True,
                   cwd=ROOT)
    with open(out / "summary.json") as fh:
        return json.load(fh)


def first_difference(a: Path, b: Path) -> tuple[int | None, list[str]]:
    """The first step at which the two runs' ``log.npz`` differ in any per-step array (None:
    identical) and the arrays that differ (``name@step`` for per-step arrays)."""
    A, B = np.load(a / "log.npz"), np.load(b / "log.npz")
    steps = len(A["t"])
    first, names = None, []
    for k in A.files:
        x, y = A[k], B[k]
        if x.shape != y.shape:
            names.append(f"{k}:shape")
            continue
        if x.tobytes() == y.tobytes():
            continue
        if x.ndim and x.shape[0] == steps:
            at = next(i for i in range(steps) if x[i].tobytes() != y[i].tobytes())
            names.append(f"{k}@{at}")
            first = at if first is None else min(first, at)
        else:
            names.append(k)
    return first, names


def compile_preload(folder: Path) -> Path:
    """``tools/det_sincos.c`` compiled into ``folder`` (needs gcc)."""
    lib = folder / "libdetsincos.so"
    subprocess.run(["gcc", "-O2", "-ffp-contract=off", "-fno-builtin", "-shared", "-fPIC",
                    "-o", str(lib), str(ROOT / "tools" / "det_sincos.c"), "-lm"], check=True)
    return lib


def kernel_check(seconds: float | None = 6.0, scenario: str = "transport",
                 preload: bool = False, log=print) -> dict:
    """Every setting's run against the machine's: ``{setting: {identical, first_step, arrays,
    messages, rms_consensus_error, in_force}}``."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        extra = {"LD_PRELOAD": str(compile_preload(Path(tmp)))} if preload else {}
        ref = None
        for name, env in SETTINGS.items():
            d = Path(tmp) / str(len(out))
            team = run_under({**env, **extra}, d, seconds, scenario)["team"]
            if ref is None:
                ref, first, arrays = d, None, []
            else:
                first, arrays = first_difference(ref, d)
            out[name] = {"identical": not arrays, "first_step": first, "arrays": arrays,
                         "messages": team["transmissions_total"],
                         "rms_consensus_error": team["rms_consensus_error"],
                         "in_force": in_force({**env, **extra})}
            verdict = "identical" if not arrays else f"differs from step {first}"
            log(f"{name:44s} {verdict:>22s}  messages {team['transmissions_total']:4d}  "
                f"RMS {team['rms_consensus_error']!r}  {out[name]['in_force']}"
                + ("" if not arrays else f"\n    {' '.join(arrays)}"))
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m benchmarks.kernels", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--scenario", default="transport")
    p.add_argument("--preload", action="store_true",
                   help="LD_PRELOAD tools/det_sincos.c (a diagnosis of MuJoCo's sincos)")
    a = p.parse_args(argv)
    kernel_check(a.seconds, a.scenario, a.preload)


if __name__ == "__main__":
    main()
