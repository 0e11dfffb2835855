"""The default 6 s rollout gives the same logged arrays, bit for bit, under other kernels:
OpenBLAS's kernel forced to Prescott and to Haswell, numpy's AVX2 dispatch
off, glibc's libm told the CPU has no AVX2 nor FMA; each in a subprocess
(benchmarks/kernels.py). Under the last setting MuJoCo's own sincos gives other bits, which no
code of ours can reach without an environment pin: that case is the known exception, marked
as such (a strict xfail: the day it passes, the mark must go)."""

from __future__ import annotations

import pytest

from benchmarks.kernels import MUJOCO_SINCOS, SETTINGS, first_difference, in_force, run_under

pytestmark = pytest.mark.slow

SECONDS = 6.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("kernels") / "machine"
    run_under(SETTINGS["machine"], out, SECONDS)
    return out


@pytest.mark.parametrize("setting", [
    pytest.param(name, marks=pytest.mark.xfail(
        strict=True, reason="MuJoCo's own sincos (quaternion integration in mj_step) is "
        "glibc's, whose variant this setting changes; with tools/det_sincos.c preloaded the "
        "runs agree (python -m benchmarks.kernels --preload)"))
    if name == MUJOCO_SINCOS else name
    for name in SETTINGS if name != "machine"])
def test_the_rollout_is_the_same_under_other_kernels(reference, tmp_path, setting):
    run_under(SETTINGS[setting], tmp_path / "run", SECONDS)
    first, arrays = first_difference(reference, tmp_path / "run")
    assert not arrays, f"differs from step {first}: {arrays}"


def test_the_settings_take_effect():
    """A misspelt setting would silently test nothing: numpy and OpenBLAS report them."""
    assert in_force(SETTINGS["NPY_DISABLE_CPU_FEATURES=X86_V3"])["numpy_x86_v3"] is False
    prescott = in_force(SETTINGS["OPENBLAS_CORETYPE=Prescott"])["openblas"]
    if prescott is not None:  # threadpoolctl is there to ask OpenBLAS
        assert in_force(SETTINGS["OPENBLAS_CORETYPE=Haswell"])["openblas"] == ["Haswell"]
        assert prescott != ["Haswell"]
