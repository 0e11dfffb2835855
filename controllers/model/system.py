"""The linear agent model of the paper, (3.1)-(3.2), with shape checks.

Followers: ``x_i' = A x_i + u_i + E1 d_i``, ``y_i = C x_i + E2 d_i`` (input matrix B = I,
Remark 2); leader: ``x0' = A x0``. Dimensions: state ``n1``, output ``n2``, disturbance ``m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import BadShape, BadValue


def as_matrix(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Convert ``value`` to a finite float array, checking its shape.

    Scalars become 1x1 matrices when ``shape`` is 2-D, so the paper's scalar example can be
    written as ``A = -12``.

    Raises:
        ConfigError: naming ``name``, the expected and the actual shape, or the non-finite entry.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BadValue(f"{name}: cannot read {value!r} as a numeric array ({exc})") from None
    if shape is not None:
        if arr.ndim == 0 and len(shape) == 2 and shape[0] == shape[1] == 1:
            arr = arr.reshape(1, 1)
        elif arr.ndim == 0 and len(shape) == 1 and shape[0] == 1:
            arr = arr.reshape(1)
        want = tuple(s for s in shape)
        if arr.shape != want:
            raise BadShape(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise BadValue(f"{name} has a non-finite entry at index {tuple(int(i) for i in bad)}")
    return arr


def per_agent(name: str, value, n: int, shape: tuple[int, int]) -> np.ndarray:
    """(n, *shape) one matrix per agent, from a per-agent stack, one matrix shared by all, or
    (for 1 x 1 blocks) one scalar per agent or a single scalar.

    Raises:
        ConfigError: naming ``name``, the accepted shapes and the shape given, or a
            non-finite entry.
    """
    arr = as_matrix(name, value)
    if arr.shape == (n, *shape):
        return as_matrix(name, arr, (n, *shape))
    if arr.shape == shape:
        return np.broadcast_to(as_matrix(name, arr, shape), (n, *shape)).copy()
    if shape == (1, 1) and arr.shape == (n,):
        return as_matrix(name, arr, (n,)).reshape(n, 1, 1)
    if arr.ndim == 0 and shape == (1, 1):
        return np.full((n, 1, 1), float(as_matrix(name, arr)))
    raise BadShape(
        f"{name} must have shape ({n}, {shape[0]}, {shape[1]}) (one per agent) or "
        f"{shape} (shared), got shape {arr.shape}"
    )


@dataclass(frozen=True)
class LinearSystem:
    """Matrices of the agent model.

    Attributes:
        A: (n1, n1) state matrix, shared by leader and followers.
        C: (n2, n1) output matrix.
        E1: (n1, m) disturbance input matrix.
        E2: (n2, m) disturbance feed-through to the output.
    """

    A: np.ndarray
    C: np.ndarray
    E1: np.ndarray
    E2: np.ndarray

    @classmethod
    def from_values(cls, A, C, E1, E2) -> LinearSystem:
        """Build from nested lists or scalars, inferring n1 from A, n2 from C, m from E1."""
        A_ = np.atleast_2d(np.array(A, dtype=float)) if np.ndim(A) < 2 else np.array(A, float)
        n1 = A_.shape[0]
        A_ = as_matrix("A", A_, (n1, n1))
        C_ = np.array(C, dtype=float)
        C_ = C_.reshape(1, 1) if C_.ndim == 0 else C_
        if C_.ndim != 2:
            raise BadShape(f"C must be a matrix (n2, n1) = (?, {n1}), got shape {C_.shape}")
        n2 = C_.shape[0]
        C_ = as_matrix("C", C_, (n2, n1))
        E1_ = np.array(E1, dtype=float)
        E1_ = E1_.reshape(1, 1) if E1_.ndim == 0 else E1_
        if E1_.ndim != 2:
            raise BadShape(f"E1 must be a matrix (n1, m) = ({n1}, ?), got shape {E1_.shape}")
        m = E1_.shape[1]
        E1_ = as_matrix("E1", E1_, (n1, m))
        E2_ = as_matrix("E2", E2, (n2, m))
        return cls(A_, C_, E1_, E2_)

    @property
    def n1(self) -> int:
        return self.A.shape[0]

    @property
    def n2(self) -> int:
        return self.C.shape[0]

    @property
    def m(self) -> int:
        return self.E1.shape[1]
