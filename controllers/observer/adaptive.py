"""Adaptive state and disturbance observer, (3.4)-(3.5), vectorised over agents.

For every follower i::

    yhat_i  = C xhat_i + E2 dhat_i
    xhat_i' = A xhat_i + u_i + E1 dhat_i + G_i1 (y_i - yhat_i)
    dhat_i' = Dhat_i dhat_i + G_i2 (y_i - yhat_i)
    Dhat_i' = P_i (y_i - yhat_i) dhat_i^T

The last line is the update law of the exosystem estimate; the paper prints it without the
dot, but its proof (3.12) differentiates ``tr(Dtilde^T Dtilde)`` with it (docs/paper.md, reading 1).
Shapes: ``xhat (N, n1)``, ``dhat (N, m)``, ``Dhat (N, m, m)``, ``y (N, n2)``, ``u (N, n1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.model.system import LinearSystem, as_matrix, per_agent
from controllers.portable import mat


@dataclass(frozen=True)
class ObserverGains:
    """Per-agent observer gains.

    Attributes:
        G1: (N, n1, n2) state-injection gains ``G_i1``.
        G2: (N, m, n2) disturbance-injection gains ``G_i2``.
        P: (N, m, n2) adaptation gains ``P_i`` of the ``Dhat_i`` law.
    """

    G1: np.ndarray
    G2: np.ndarray
    P: np.ndarray

    @classmethod
    def from_values(cls, system: LinearSystem, n_agents: int, G1, G2, P) -> ObserverGains:
        """Accept per-agent stacks, one matrix shared by all, or per-agent scalars (n = 1)."""
        n1, n2, m = system.n1, system.n2, system.m
        return cls(
            per_agent("G1", G1, n_agents, (n1, n2)),
            per_agent("G2", G2, n_agents, (m, n2)),
            per_agent("P", P, n_agents, (m, n2)),
        )

    @property
    def n(self) -> int:
        return self.G1.shape[0]


def mat_vec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched ``M_i v_i``: (N, a, b) x (N, b) -> (N, a)."""
    return np.matmul(M, v[..., None])[..., 0]


class Observer:
    """The observers of all N followers, stepped in discrete time.

    Used by the sampled control loop (robots): between two control instants the measurement
    ``y`` and the input ``u`` are held (zero-order hold) and the observer ODE is integrated by
    ``substeps`` classical Runge-Kutta steps. The linear plant's continuous-time simulation
    builds the same equations into its flat ODE (:mod:`controllers.sim.flat_loop`).

    :meth:`step_inplace` is the fast path: the estimates live in one packed state
    ``s = [xhat, dhat, vec(Dhat)]``, stored agent-last as ``(n1 + m + m^2, N)``, and the
    right-hand side is a precomputed linear map of the features ``[s, y, u, dhat (x) [s, y]]``
    (:func:`packed_rhs_matrix`; the observer is affine in them with y and u held), evaluated
    as a few short sums of products per entry in a fixed order (:func:`_product_terms`: no
    BLAS, so the same bits on every machine), in five numpy calls per RK4 stage on
    preallocated buffers. The tests check it against the same RK4 written plainly from the
    equations above (tests/reference_impl.py); both agree to floating-point rounding.
    ``xhat``, ``dhat``, ``Dhat`` are (writable) views of the packed state; every step makes a
    new one, so arrays read before a step keep their values.
    """

    def __init__(
        self,
        system: LinearSystem,
        gains: ObserverGains,
        xhat0: np.ndarray,
        dhat0: np.ndarray,
        Dhat0: np.ndarray,
    ):
        n = gains.n
        n1, m = system.n1, system.m
        self.system = system
        self.gains = gains
        self._n1, self._m = n1, m
        self.set_state(
            as_matrix("xhat0", xhat0, (n, n1)),
            as_matrix("dhat0", dhat0, (n, m)),
            as_matrix("Dhat0", Dhat0, (n, m, m)),
        )
        M = packed_rhs_matrix(system, gains)  # (K, S) shared or (N, K, S) per agent
        self._shared = M.ndim == 2
        self._MT = np.ascontiguousarray(M.T if self._shared else np.swapaxes(M, 1, 2))
        self._buffers = None

    # -- state -------------------------------------------------------------------------------
    def __getstate__(self) -> dict:
        # the buffers and the estimate views are views of each other: rebuilt, not copied
        return {k: v for k, v in self.__dict__.items()
                if k not in ("_buffers", "_xhat", "_dhat", "_Dhat")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._buffers = None
        self._adopt(self._sT)

    def set_state(self, xhat: np.ndarray, dhat: np.ndarray, Dhat: np.ndarray) -> None:
        """Replace every estimate at once: ``xhat (N, n1)``, ``dhat (N, m)``, ``Dhat (N, m, m)``
        are copied into a new packed state (arrays read before keep their values)."""
        n, n1, m = xhat.shape[0], self._n1, self._m
        sT = np.empty((n1 + m + m * m, n))
        sT[:n1], sT[n1 : n1 + m] = np.transpose(xhat), np.transpose(dhat)
        sT[n1 + m :] = np.reshape(Dhat, (n, m * m)).T
        self._adopt(sT)

    def _adopt(self, sT: np.ndarray) -> None:
        n1, m, n = self._n1, self._m, sT.shape[1]
        self._sT = sT
        self._xhat, self._dhat = sT[:n1].T, sT[n1 : n1 + m].T
        self._Dhat = sT[n1 + m :].T.reshape(n, m, m)  # a view: the row axis is contiguous

    @property
    def xhat(self) -> np.ndarray:
        """(N, n1) state estimates."""
        return self._xhat

    @xhat.setter
    def xhat(self, value) -> None:
        self.set_state(np.asarray(value, float), self._dhat, self._Dhat)

    @property
    def dhat(self) -> np.ndarray:
        """(N, m) disturbance estimates."""
        return self._dhat

    @dhat.setter
    def dhat(self, value) -> None:
        self.set_state(self._xhat, np.asarray(value, float), self._Dhat)

    @property
    def Dhat(self) -> np.ndarray:
        """(N, m, m) exosystem estimates."""
        return self._Dhat

    @Dhat.setter
    def Dhat(self, value) -> None:
        self.set_state(self._xhat, self._dhat, np.asarray(value, float))

    def all_finite(self) -> bool:
        """True while every estimate is finite (one check over the packed state)."""
        return np.count_nonzero(np.isfinite(self._sT)) == self._sT.size  # (no reduction)

    @property
    def n(self) -> int:
        return self._sT.shape[1]

    # -- dynamics ----------------------------------------------------------------------------
    def _make_buffers(self) -> dict:
        n, n1, n2, m = self.n, self._n1, self.system.n2, self._m
        S = n1 + m + m * m
        a_idx, b_idx, coef = _product_terms(self._MT, n1, n2, m, n)
        R = coef.shape[0]
        # Entries whose every term is the zero padding (0 * 1 * 1 = +0: an exosystem entry
        # that no agent adapts) have the derivative +0 at every stage. The trailing block of
        # them is left out of the products; their rows of the stages (and of the increment)
        # stay the zeros they start as, so the state gets + 0 there, as the padding's
        # products would give.
        live = np.flatnonzero(np.any(coef != 0.0, axis=(0, 2)))
        A = int(live[-1]) + 1 if live.size else 0  # the entries 0 .. A - 1 are computed
        a_idx, b_idx, coef = a_idx[:, :A], b_idx[:, :A], coef[:, :A]
        E = np.zeros((S + n2 + n1 + 1, n))  # [stage state, y, u, 1] x agents
        E[-1] = 1.0
        K4 = np.zeros((4, S, n))  # the RK4 stages, each times its step (h/2, h/2, h, h/6)
        b = {
            "n": n, "E": E, "Es": E[:S], "Ey": E[S : S + n2].T, "Eu": E[S + n2 : -1].T,
            "ab": np.concatenate([a_idx.ravel(), b_idx.ravel()]), "coef": coef,
            "G": np.empty((2 * R * A, n)), "T": np.empty((R, A, n)), "RS": R * A,
            "stages": None, "prev": None,
            "K4": K4, "K4a": K4[:, :A], "h": None, "scratch": np.empty((S, n)),
            # RK4: s + h/6 (k1 + 2 k2 + 2 k3 + k4) from the scaled stages (h/2 k1, h/2 k2,
            # h k3, h/6 k4), summed in this order
            "W4": np.broadcast_to(np.array([1.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, 1.0])[:, None, None],
                                  (4, A, n)).copy(),
            "incr": np.zeros((S, n)), "WK": np.empty((4, A, n)),
        }
        b["incra"] = b["incr"][:A]
        b["live"], b["a_idx"], b["b_idx"] = A, a_idx, b_idx
        b["GA"], b["GB"], b["Tflat"] = b["G"][: R * A], b["G"][R * A :], b["T"].reshape(R * A, n)
        return b

    def _stage_buffers(self, h: float) -> dict:
        """The step's buffers (made for this team on first use) with each RK4 stage's
        coefficients scaled for the substep ``h`` [s] (made again when ``h`` changes)."""
        b = self._buffers
        if b is None or b["n"] != self.n:
            b = self._buffers = self._make_buffers()
        if b["h"] != h:
            b["h"] = h
            RS, K4 = b["RS"], b["K4"]
            # per stage: (the stage's scaled coefficients, flat; where its derivative goes)
            Ka = b["K4a"]
            b["stages"] = [((b["coef"] * a).reshape(RS, -1), Ka[i])
                           for i, a in enumerate((0.5 * h, 0.5 * h, h, h / 6))]
            b["prev"] = (None, K4[0], K4[1], K4[2])
        return b

    def step_inplace(self, y: np.ndarray, u: np.ndarray, dt: float,
                     substeps: int = 1) -> bool | None:
        """Advance all estimates by ``dt`` [s] with ``y (N, n2)`` and ``u (N, n1)`` held.

        Returns None (its compiled twin, :mod:`controllers.kernels.observer`, returns whether
        every new estimate is finite, which it knows already).

        Each RK4 stage's derivative, already multiplied by its step, is the packed map
        :func:`packed_rhs_matrix` written as a short sum per derivative entry of
        ``coefficient * factor * factor`` (:func:`_product_terms`), evaluated with a gather,
        two elementwise products and a sum over the terms in a fixed order: no BLAS, so the
        same bits on every machine.
        """
        b = self._stage_buffers(dt / substeps)
        E, Es, G, T, ab = b["E"], b["Es"], b["G"], b["T"], b["ab"]
        GA, GB, Tflat = b["GA"], b["GB"], b["Tflat"]
        W4, K4a, WK, incr, incra = b["W4"], b["K4a"], b["WK"], b["incr"], b["incra"]
        take, mul, add, reduce = E.take, np.multiply, np.add, np.add.reduce
        b["Ey"][...] = y
        b["Eu"][...] = u
        s = self._sT
        for j in range(substeps):
            for (coef, k_out), k_prev in zip(b["stages"], b["prev"], strict=True):
                if k_prev is None:
                    np.copyto(Es, s)
                else:  # the stage's state s + a k_prev, in place
                    add(s, k_prev, out=Es)
                take(ab, 0, G)  # both factors of every term
                mul(coef, GA, out=Tflat)
                mul(Tflat, GB, out=Tflat)
                reduce(T, 0, None, k_out)  # over the terms, in order
            mul(W4, K4a, out=WK)
            reduce(WK, 0, None, incra)
            # the last substep writes a fresh array: estimates read before keep their values
            s = add(s, incr) if j == substeps - 1 else add(s, incr, out=b["scratch"])
        self._adopt(s)


def _product_terms(MT: np.ndarray, n1: int, n2: int, m: int, n: int):
    """The packed map ``f = M^T features`` (:func:`packed_rhs_matrix`, given as ``MT``: (S, K)
    shared or (N, S, K) per agent) as terms ``coef * E[a] * E[b]`` per derivative entry.

    ``E = [s, y, u, 1]`` (rows; agents along the columns). A feature that is an entry of
    ``s``, ``y`` or ``u`` is ``E[k] * 1``; the product feature ``dhat_j [s, y]_c`` is
    ``E[n1 + j] * E[c]``. Every entry gets the same number R of terms (its nonzero
    coefficients in feature order, then zeros). Returns ``a, b`` (R, S) int and
    ``coef`` (R, S, N).
    """
    S = n1 + m + m * m
    head = S + n2 + n1
    one = S + n2 + n1
    Ms = MT[None] if MT.ndim == 2 else MT  # (A, S, K), A = 1 or N
    used = np.any(Ms != 0.0, axis=0)  # (S, K)
    R = max(1, int(used.sum(axis=1).max()))
    a = np.full((R, S), one)
    b_ = np.full((R, S), one)
    coef = np.zeros((R, S, n))
    for row in range(S):
        for r, k in enumerate(np.flatnonzero(used[row]).tolist()):
            if k < head:
                a[r, row], b_[r, row] = k, one
            else:
                j, c = divmod(k - head, S + n2)
                a[r, row], b_[r, row] = n1 + j, c
            coef[r, row] = Ms[:, row, k]
    return a, b_, coef


def packed_rhs_matrix(system: LinearSystem, gains: ObserverGains) -> np.ndarray:
    """The observer's right-hand side as one linear map of ``[s, y, u, dhat (x) [s, y]]``.

    ``s = [xhat, dhat, vec(Dhat)]`` (width ``S = n1 + m + m^2``, ``vec`` row-major); the
    features are ``s``, the held ``y`` and ``u``, then the products ``dhat_j [s, y]_c``
    ordered by ``(j, c)``. With ``ytilde = y - C xhat - E2 dhat``::

        xhat' = A xhat + u + E1 dhat + G1 ytilde          (linear in the features)
        dhat' = G2 ytilde + sum_j Dhat_ij dhat_j          (linear + products dhat_j Dhat_ij)
        Dhat_ij' = (P ytilde)_i dhat_j                    (products with dhat_j only)

    so ``f = features @ M``. Returns ``M`` as ``(K, S)`` when every agent has the same gains,
    else ``(N, K, S)``.
    """
    n1, n2, m = system.n1, system.n2, system.m
    S = n1 + m + m * m
    head = S + n2 + n1
    H = np.hstack([system.C, system.E2])  # (n2, n1 + m): yhat = H [x; d]
    G = np.concatenate([gains.G1, gains.G2, gains.P], axis=1)  # (N, n1 + 2m, n2)
    shared = bool(np.all(G == G[:1]))
    Gs = G[:1] if shared else G
    out = np.zeros((Gs.shape[0], head + m * (S + n2), S))
    for a in range(Gs.shape[0]):
        G1, G2, P = Gs[a, :n1], Gs[a, n1 : n1 + m], Gs[a, n1 + m :]
        M = out[a]  # rows: features; columns: derivative entries
        M[: n1 + m, :n1] = (np.hstack([system.A, system.E1]) - mat(G1, H)).T
        M[S : S + n2, :n1] = G1.T
        M[S + n2 : head, :n1] = np.eye(n1)
        M[: n1 + m, n1 : n1 + m] = (-mat(G2, H)).T
        M[S : S + n2, n1 : n1 + m] = G2.T
        PH = mat(P, H)
        for j in range(m):
            base = head + j * (S + n2)  # the features dhat_j * [s, y]
            for i in range(m):
                col = n1 + m + i * m + j  # Dhat_ij'
                M[base + n1 + m + i * m + j, n1 + i] += 1.0  # dhat_i' += Dhat_ij dhat_j
                M[base : base + n1 + m, col] = -PH[i]
                M[base + S : base + S + n2, col] = P[i]
    return out[0] if shared else out
