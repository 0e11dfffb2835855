"""Which primitive operations give different bits under which kernel setting?

Hashes each candidate operation's result on fixed random inputs of the per-step shapes, in a
subprocess per setting of :data:`benchmarks.kernels.SETTINGS`, and prints a table::

    python -m benchmarks.kernel_prims

(``-`` the same bits as under the machine's own kernels, ``differs`` not). The evidence
behind :mod:`controllers.portable`: which operations it replaces, and that its own give the
same bits under every setting.
"""

# ruff: noqa: B905, E501, E702
from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import warnings

import numpy as np


def probe() -> dict:
    """{operation: digest of its results} under this process's kernels."""
    import scipy.linalg
    import scipy.signal

    R = {}

    def h(name, x):
        if isinstance(x, (list, tuple)):
            x = np.concatenate([np.asarray(v, dtype=np.complex128 if np.iscomplexobj(v) else
                                           float).ravel().view(np.uint8) for v in x])
        R[name] = hashlib.sha1(np.ascontiguousarray(x).tobytes()).hexdigest()[:16]

    rng = np.random.default_rng(12345)
    K = 2000  # repetitions for the small products
    # BLAS-backed products of the per-step shapes
    a44, b42 = rng.standard_normal((K, 4, 4)), rng.standard_normal((K, 4, 2))
    h("matmul (4,4)@(4,2) [law: lap @ held]", [a @ b for a, b in zip(a44, b42)])
    a42, b22 = rng.standard_normal((K, 4, 2)), rng.standard_normal((K, 2, 2))
    h("matmul (4,2)@(2,2) [drive, hold, A x]", [a @ b for a, b in zip(a42, b22)])
    a64, b642 = rng.standard_normal((200, 64, 64)), rng.standard_normal((200, 64, 2))
    h("matmul (64,64)@(64,2)", [a @ b for a, b in zip(a64, b642)])
    A = rng.standard_normal((22, 132))
    X = rng.standard_normal((K, 132, 4))
    h("matmul (22,132)@(132,4) [observer stage]", [A @ x for x in X])
    w14, k4 = rng.standard_normal((1, 4)), rng.standard_normal((K, 4, 88))
    h("matmul (1,4)@(4,88) [observer RK4 weights]", [w14 @ k for k in k4])
    m22, v2 = rng.standard_normal((K, 2, 2)), rng.standard_normal((K, 2))
    h("matvec (2,2)@(2,) [leader]", [m @ v for m, v in zip(m22, v2)])
    h("np.dot (4,)@(4,)", [np.dot(a, b) for a, b in zip(rng.standard_normal((K, 4)), rng.standard_normal((K, 4)))])
    h("batched matmul (N,4,4)@(N,4,1) [observer reference]",
      np.matmul(rng.standard_normal((K, 4, 4)), rng.standard_normal((K, 4, 1))))
    # numpy reductions / einsum
    x2 = rng.standard_normal((100000, 2))
    h("einsum ij,ij->i (n,2)", np.einsum("ij,ij->i", x2, x2))
    x3 = rng.standard_normal((100000, 3))
    h("einsum ki,ki->k (n,3)", np.einsum("ki,ki->k", x3, x3))
    x4 = rng.standard_normal((100000, 4))
    h("einsum ij,ij->i (n,4)", np.einsum("ij,ij->i", x4, x4))
    h("einsum kj,kjn->kn", np.einsum("kj,kjn->kn", rng.standard_normal((64, 64)), rng.standard_normal((64, 64, 2))))
    for n in (2, 3, 4, 8, 9, 16, 33, 128, 1000, 100000):
        v = rng.standard_normal((max(1, 200000 // n), n))
        h(f"add.reduce last axis, length {n}", np.add.reduce(v, axis=-1))
    v = rng.standard_normal(1000003)
    h("np.sum 1e6 contiguous", np.sum(v))
    h("np.add.reduce axis 0 (1000, 64)", np.add.reduce(rng.standard_normal((1000, 64)), axis=0))
    h("np.linalg.norm axis 1 (n,3)", np.linalg.norm(x3, axis=1))
    h("np.linalg.norm axis -1 (n,2)", np.linalg.norm(x2, axis=-1))
    h("np.mean axis 0 (1000,4)", np.mean(rng.standard_normal((1000, 4)) ** 2, axis=0))
    h("np.mean 1e5", np.mean(v[:100000]))
    h("np.cross (n,3)", np.cross(x3, x3[::-1]))
    h("max(axis=1) abs", np.abs(x4).max(axis=1))
    # elementwise (expected exact)
    y2 = rng.standard_normal(100000)
    h("elementwise a*b+c", x2[:, 0] * x2[:, 1] + y2)
    h("sqrt", np.sqrt(np.abs(y2)))
    h("divide", x2[:, 0] / (np.abs(x2[:, 1]) + 1))
    # complex
    zc = x2[:, 0] + 1j * x2[:, 1]
    wc = y2 + 1j * x2[::-1, 0]
    h("complex multiply [drive]", zc * wc)
    h("complex multiply, length 4", [zc[i:i + 4] * wc[i:i + 4] for i in range(0, 8000, 4)])
    h("np.exp(-1j*theta) [drive]", np.exp(-1j * y2))
    # transcendental ufuncs, float64
    t = rng.uniform(-10, 10, 200000)
    h("np.sin", np.sin(t))
    h("np.cos", np.cos(t))
    h("np.exp", np.exp(t))
    h("np.log", np.log(np.abs(t) + 1e-3))
    h("np.arctan2", np.arctan2(t, t[::-1]))
    h("np.arccos", np.arccos(np.clip(t / 10, -1, 1)))
    h("np.sin length 4", [np.sin(t[i:i + 4]) for i in range(0, 8000, 4)])
    h("np.exp length 4", [np.exp(t[i:i + 4]) for i in range(0, 8000, 4)])
    h("np.arctan2 length 4", [np.arctan2(t[i:i + 4], t[i + 4:i + 8]) for i in range(0, 8000, 4)])
    h("np.exp scalar", [np.exp(float(x)) for x in t[:20000]])
    h("np.degrees", np.degrees(t))
    h("np.power(x, 2.0)", np.power(t, 2.0))
    h("x ** 0.5", np.abs(t) ** 0.5)
    # math module (glibc libm)
    h("math.sin", np.array([math.sin(x) for x in t[:100000]]))
    h("math.cos", np.array([math.cos(x) for x in t[:100000]]))
    h("math.exp", np.array([math.exp(x) for x in t[:100000]]))
    h("math.atan2", np.array([math.atan2(x, y) for x, y in zip(t[:100000], t[100000:])]))
    h("math.acos", np.array([math.acos(x / 10) for x in t[:100000]]))
    h("math.log", np.array([math.log(abs(x) + 1e-3) for x in t[:100000]]))
    h("math.pow", np.array([math.pow(abs(x), 1.7) for x in t[:100000]]))
    # scipy / numpy.linalg at start-up
    h("scipy expm 2x2 diagonal", [scipy.linalg.expm(-0.2 * np.eye(2) * dt) for dt in np.linspace(0.001, 2, 500)])
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    h("scipy expm 2x2 rotation", [scipy.linalg.expm(0.2 * J * dt) for dt in np.linspace(0.001, 2, 500)])
    h("scipy expm 2x2 random", [scipy.linalg.expm(m) for m in m22[:500]])
    h("scipy expm 6x6 random", [scipy.linalg.expm(m) for m in rng.standard_normal((200, 6, 6))])
    h("np.linalg.solve 6x6", [np.linalg.solve(m, v) for m, v in zip(rng.standard_normal((500, 6, 6)), rng.standard_normal((500, 6)))])
    h("np.linalg.eigvals 6x6", [np.sort_complex(np.linalg.eigvals(m)) for m in rng.standard_normal((200, 6, 6))])
    h("leggauss(5)", np.concatenate(np.polynomial.legendre.leggauss(5)))
    # the default scenario's observer design
    a, w = 0.2, 0.5
    As = -a * np.eye(2)
    C = np.vstack([np.eye(2), As])
    E1 = np.hstack([np.eye(2), np.zeros((2, 2))])
    E2 = np.vstack([np.zeros((2, 4)), np.hstack([np.eye(2), np.zeros((2, 2))])])
    D0 = np.zeros((4, 4)); D0[0, 2] = D0[1, 3] = w; D0[2, 0] = D0[3, 1] = -w
    Aaug = np.block([[As, E1], [np.zeros((4, 2)), D0]])
    Caug = np.hstack([C, E2])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pp = scipy.signal.place_poles(Aaug.T, Caug.T, [-4.0, -5.0, -6.0, -7.0, -8.0, -9.0])
    h("scipy place_poles (the default observer)", pp.gain_matrix)
    # the terrain's heights
    k = rng.standard_normal((16, 2)); ph = rng.standard_normal(16); amp = rng.random(16)
    xy = rng.uniform(-5, 5, (5000, 2))
    h("terrain: xy @ k.T", xy @ k.T)
    h("terrain: cos(..) @ amp", np.cos(xy @ k.T + ph) @ amp)
    # their replacements (controllers.portable)
    from controllers import portable as P

    h("portable.sin_cos", P.sin_cos(t))
    h("portable.exp", P.exp(t))
    h("portable.atan2 / acos_scalar", [P.atan2(t[:20000], t[20000:40000]),
                                        [P.acos_scalar(v / 10) for v in t[:20000].tolist()]])
    h("portable.expm 2x2 random / 6x6", [P.expm(m) for m in m22[:500]]
      + [P.expm(m) for m in rng.standard_normal((50, 6, 6))])
    h("portable.mat (4,2)@(2,2), mat_t (4,4)@(4,2)",
      [P.mat(a, b) for a, b in zip(a42, b22)] + [P.mat_t(a, b) for a, b in zip(a44, b42)])
    h("portable.SmallMatrix (dense 2x2)", [P.SmallMatrix(b)(a) for a, b in zip(a42, b22)])
    return R


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--probe":
        json.dump(probe(), sys.stdout)
        return
    from benchmarks.kernels import ROOT, SETTINGS, environment

    res = {}
    for name, extra in SETTINGS.items():
        out = subprocess.run([sys.executable, "-m", "benchmarks.kernel_prims", "--probe"],
                             env=environment(extra), check=True, capture_output=True,
                             text=True, cwd=ROOT).stdout
        res[name] = json.loads(out)
    names = list(SETTINGS)[1:]
    print(f"{'operation':56s} " + " ".join(f"{n.split('=')[-1][:10]:>10s}" for n in names))
    ref = res["machine"]
    for op in ref:
        print(f"{op:56s} " + " ".join(f"{'differs' if res[n][op] != ref[op] else '-':>10s}"
                                      for n in names))


if __name__ == "__main__":
    main()
