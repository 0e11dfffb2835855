"""Continuous-time closed loop of the paper plant with exact event location.

Between two broadcasts the whole loop (true plant, leader, observers, trigger states) is an
ODE; a broadcast is the first zero of some agent's trigger margin. Two integrators share
one right-hand side:

* :func:`simulate` (the fast path): an adaptive solver from :mod:`scipy.integrate` stepped
  by hand; after every step the margins are probed on the step's dense output, the first
  crossing is located with Brent's method (``xtol`` 1e-10 s), the firing agents publish
  their estimates, and the solver restarts from the event. The default solver is ``Radau``
  (implicit, L-stable): the paper example is stiff because the adaptive law's gain grows
  with ``|dhat|^2`` while the disturbances grow like ``exp(0.8 t)`` (paper-notes item 5).
* :func:`simulate_reference` (the plain reference): fixed-step classical RK4, a Python loop
  over steps; an event inside a step is located by bisection on partial RK4 steps.

Both stop with :class:`~controllers.errors.SimulationDiverged`, naming the time and the
agent, when the state becomes non-finite; the exception's ``partial`` attribute holds the
trajectory computed so far.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate, linalg, optimize

from .consensus import ConsensusLaw
from .errors import ConfigError, SimulationDiverged
from .gains import CouplingGains
from .graph import Graph
from .observer import ObserverGains, mat_vec, observer_rhs
from .system import LinearSystem, as_matrix
from .triggers import Trigger


@dataclass(frozen=True)
class ClosedLoop:
    """Everything that defines a run of the paper plant except the trigger.

    Shapes: ``D (N, m, m)``, ``x_init (N, n1)``, ``d_init (N, m)``, ``x0_init (n1,)``,
    ``xhat_init (N, n1)``, ``dhat_init (N, m)``, ``Dhat_init (N, m, m)``.
    """

    system: LinearSystem
    graph: Graph
    observer: ObserverGains
    coupling: CouplingGains
    D: np.ndarray
    x_init: np.ndarray
    d_init: np.ndarray
    x0_init: np.ndarray
    xhat_init: np.ndarray
    dhat_init: np.ndarray
    Dhat_init: np.ndarray
    compensate: bool = True

    def __post_init__(self):
        n, s = self.graph.n, self.system
        for name, shape in (
            ("D", (n, s.m, s.m)), ("x_init", (n, s.n1)), ("d_init", (n, s.m)),
            ("x0_init", (s.n1,)), ("xhat_init", (n, s.n1)), ("dhat_init", (n, s.m)),
            ("Dhat_init", (n, s.m, s.m)),
        ):
            object.__setattr__(self, name, as_matrix(name, getattr(self, name), shape))
        if self.observer.n != n:
            raise ConfigError(f"observer gains for {self.observer.n} agents, graph has {n}")
        if self.coupling.n != n:
            raise ConfigError(f"{self.coupling.n} coupling gains for {n} followers")

    @property
    def n(self) -> int:
        return self.graph.n

    def law(self) -> ConsensusLaw:
        return ConsensusLaw(self.system, self.graph, self.coupling, self.compensate)


@dataclass
class Trajectory:
    """A run sampled on a uniform grid, plus its exact event times.

    Shapes (K samples): ``t (K,)``, ``x, xhat, held, u (K, N, n1)``, ``x0 (K, n1)``,
    ``d, dhat (K, N, m)``, ``Dhat (K, N, m, m)``, ``trigger_state (K, N, n_state)``.
    ``events[i]`` holds agent i's broadcast times, the first being 0.
    """

    mechanism: str
    t: np.ndarray
    x: np.ndarray
    x0: np.ndarray
    d: np.ndarray
    xhat: np.ndarray
    dhat: np.ndarray
    Dhat: np.ndarray
    trigger_state: np.ndarray
    held: np.ndarray
    u: np.ndarray
    events: list[np.ndarray]
    stats: dict = field(default_factory=dict)

    @property
    def counts(self) -> np.ndarray:
        """(N,) broadcasts after t = 0."""
        return np.array([len(e) - 1 for e in self.events])

    @property
    def consensus_error(self) -> np.ndarray:
        """(K, N, n1) ``x_i - x0``."""
        return self.x - self.x0[:, None, :]

    @property
    def state_error(self) -> np.ndarray:
        """(K, N, n1) ``x_i - xhat_i``."""
        return self.x - self.xhat

    @property
    def disturbance_error(self) -> np.ndarray:
        """(K, N, m) ``d_i - dhat_i``."""
        return self.d - self.dhat

    def min_inter_event_times(self) -> np.ndarray:
        """(N,) shortest time between two broadcasts (inf with fewer than two)."""
        return np.array([np.min(np.diff(e)) if len(e) > 1 else np.inf for e in self.events])


class _Loop:
    """The right-hand side and the margins of the closed loop on a flat state vector."""

    def __init__(self, loop: ClosedLoop, trigger: Trigger):
        if trigger.n != loop.n:
            raise ConfigError(f"trigger for {trigger.n} agents, the loop has {loop.n}")
        self.loop, self.trigger = loop, trigger
        s, n = loop.system, loop.n
        sizes = [
            ("x", (n, s.n1)), ("x0", (s.n1,)), ("d", (n, s.m)), ("xhat", (n, s.n1)),
            ("dhat", (n, s.m)), ("Dhat", (n, s.m, s.m)), ("s", (n, trigger.n_state)),
        ]
        self.slices, start = {}, 0
        for name, shape in sizes:
            size = int(np.prod(shape))
            self.slices[name] = (slice(start, start + size), shape)
            start += size
        self.size = start
        self.law = loop.law()
        self.continuous = trigger.continuous
        self.held = loop.xhat_init.copy()
        self.agent_of = np.full(self.size, -1)
        for name, (sl, shape) in self.slices.items():
            if name != "x0":
                self.agent_of[sl] = np.repeat(np.arange(n), int(np.prod(shape[1:])))
        self._build_linear()

    def pack(self, **parts) -> np.ndarray:
        y = np.empty(self.size)
        for name, (sl, _) in self.slices.items():
            y[sl] = np.ravel(parts[name])
        return y

    def initial(self) -> np.ndarray:
        lp = self.loop
        return self.pack(x=lp.x_init, x0=lp.x0_init, d=lp.d_init, xhat=lp.xhat_init,
                         dhat=lp.dhat_init, Dhat=lp.Dhat_init, s=self.trigger.initial_state())

    def xhat_view_all(self, ys: np.ndarray) -> np.ndarray:
        """(K, N, n1) the estimates in states ``ys (size, K)``."""
        sl, shape = self.slices["xhat"]
        return ys[sl].T.reshape((ys.shape[1], *shape))

    def view(self, y: np.ndarray, name: str) -> np.ndarray:
        sl, shape = self.slices[name]
        return y[sl].reshape(shape)

    def _build_linear(self) -> None:
        """Assemble the parts of the right-hand side that are linear in the state.

        Between events the loop is ``y' = M y + [u terms] + [bilinear observer terms] +
        [trigger state]``; ``M`` (size x size) is built once from Kronecker products, so one
        right-hand side costs a dozen small numpy calls instead of a hundred.
        """
        lp, s, n = self.loop, self.loop.system, self.loop.n
        G1, G2 = lp.observer.G1, lp.observer.G2
        M = np.zeros((self.size, self.size))

        def blk(row, col, mat):
            M[self.slices[row][0], self.slices[col][0]] += mat

        eye = np.eye(n)
        comp = 1.0 if lp.compensate else 0.0

        def bdiag(stack):
            return linalg.block_diag(*stack)

        blk("x", "x", np.kron(eye, s.A))
        blk("x", "d", np.kron(eye, s.E1))
        blk("x", "dhat", -comp * np.kron(eye, s.E1))
        blk("x0", "x0", s.A)
        blk("d", "d", bdiag(lp.D))
        blk("xhat", "x", bdiag(G1 @ s.C))
        blk("xhat", "d", bdiag(G1 @ s.E2))
        blk("xhat", "xhat", np.kron(eye, s.A) - bdiag(G1 @ s.C))
        blk("xhat", "dhat", (1.0 - comp) * np.kron(eye, s.E1) - bdiag(G1 @ s.E2))
        blk("dhat", "x", bdiag(G2 @ s.C))
        blk("dhat", "d", bdiag(G2 @ s.E2))
        blk("dhat", "xhat", -bdiag(G2 @ s.C))
        blk("dhat", "dhat", -bdiag(G2 @ s.E2))
        self.M = M
        # index pairs of the state-dependent Jacobian entries (see jac)
        sl = self.slices
        ia = np.arange(n * s.m)  # row (i, a) of dhat
        ib = np.arange(s.m)
        rows = sl["dhat"][0].start + np.repeat(ia, s.m)
        cols = sl["Dhat"][0].start + (ia[:, None] * s.m + ib[None, :]).ravel()
        self._j_dh_Dh = (rows, cols)
        self._j_Dh = {}
        for name, width in (("x", s.n1), ("xhat", s.n1), ("d", s.m), ("dhat", s.m)):
            r = sl["Dhat"][0].start + np.arange(n * s.m * s.m).reshape(n, s.m * s.m)
            c = sl[name][0].start + np.arange(n * width).reshape(n, width)
            rr = np.repeat(r[:, :, None], width, axis=2)
            cc = np.repeat(c[:, None, :], s.m * s.m, axis=1)
            self._j_Dh[name] = (rr.ravel(), cc.ravel())
        self.H = lp.graph.h_matrix
        self.gamma = lp.graph.pinning[:, None]
        self.set_held(self.held)

    def set_held(self, held: np.ndarray) -> None:
        """Publish new broadcast estimates (between events they are constant)."""
        self.held = np.array(held, dtype=float)
        self.z_held = -self.H @ self.held  # the neighbour part of z, constant between events

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """Right-hand side on the flat state (the fast path)."""
        sl, s, lp = self.slices, self.loop.system, self.loop
        x = y[sl["x"][0]].reshape(sl["x"][1])
        x0 = y[sl["x0"][0]]
        d = y[sl["d"][0]].reshape(sl["d"][1])
        xhat = y[sl["xhat"][0]].reshape(sl["xhat"][1])
        dhat = y[sl["dhat"][0]].reshape(sl["dhat"][1])
        Dhat = y[sl["Dhat"][0]].reshape(sl["Dhat"][1])
        out = self.M @ y
        if self.continuous:
            z = -self.H @ xhat + self.gamma * x0
            eps_sq = None
        else:
            z = self.z_held + self.gamma * x0
            eps = xhat - self.held
            eps_sq = np.einsum("ij,ij->i", eps, eps)
        u = self.law.gains(t)[:, None] * z
        out[sl["x"][0]] += u.ravel()
        out[sl["xhat"][0]] += u.ravel()
        out[sl["dhat"][0]] += mat_vec(Dhat, dhat).ravel()
        ytil = (x - xhat) @ s.C.T + (d - dhat) @ s.E2.T
        out[sl["Dhat"][0]] = (mat_vec(lp.observer.P, ytil)[:, :, None] * dhat[:, None, :]).ravel()
        if self.trigger.n_state:
            st = y[sl["s"][0]].reshape(sl["s"][1])
            out[sl["s"][0]] = self.trigger.state_rhs(t, st, eps_sq).ravel()
        return out

    def jac(self, t: float, y: np.ndarray) -> np.ndarray:
        """Analytic Jacobian of :meth:`rhs` (size x size); checked against differences in tests.

        With it an implicit solver restarts after an event for the price of one evaluation
        instead of a finite-difference Jacobian (one right-hand side per state).
        """
        sl, s, lp = self.slices, self.loop.system, self.loop
        n, n1, m = lp.n, s.n1, s.m
        x = y[sl["x"][0]].reshape(sl["x"][1])
        d = y[sl["d"][0]].reshape(sl["d"][1])
        xhat = y[sl["xhat"][0]].reshape(sl["xhat"][1])
        dhat = y[sl["dhat"][0]].reshape(sl["dhat"][1])
        Dhat = y[sl["Dhat"][0]].reshape(sl["Dhat"][1])
        J = self.M.copy()
        k = self.law.gains(t)
        ix, ix0, ixh = sl["x"][0], sl["x0"][0], sl["xhat"][0]
        idh = sl["dhat"][0]
        du_dx0 = np.kron((k * lp.graph.pinning)[:, None], np.eye(n1))  # (N n1, n1)
        J[ix, ix0] += du_dx0
        J[ixh, ix0] += du_dx0
        if self.continuous:
            du_dxh = -np.kron(k[:, None] * self.H, np.eye(n1))
            J[ix, ixh] += du_dxh
            J[ixh, ixh] += du_dxh
        # dhat_i' += Dhat_i dhat_i  (d/d dhat: Dhat_i; d/d Dhat_i[a, b]: dhat_i[b])
        J[idh, idh] += linalg.block_diag(*Dhat)
        J[self._j_dh_Dh] = np.repeat(dhat, m, axis=0).ravel()
        # Dhat_i' = (P_i ytil_i) dhat_i^T with ytil = C (x - xhat) + E2 (d - dhat)
        P = lp.observer.P
        ytil = (x - xhat) @ s.C.T + (d - dhat) @ s.E2.T
        py = mat_vec(P, ytil)  # (N, m)
        PC, PE2 = P @ s.C, P @ s.E2  # (N, m, n1), (N, m, m)
        blkx = (PC[:, :, None, :] * dhat[:, None, :, None]).reshape(n, m * m, n1)
        blkd = (PE2[:, :, None, :] * dhat[:, None, :, None]).reshape(n, m * m, m)
        own = np.einsum("ia,bc->iabc", py, np.eye(m)).reshape(n, m * m, m)
        rx, cx = self._j_Dh["x"]
        J[rx, cx] = blkx.ravel()
        rx, cx = self._j_Dh["xhat"]
        J[rx, cx] = -blkx.ravel()
        rx, cx = self._j_Dh["d"]
        J[rx, cx] = blkd.ravel()
        rx, cx = self._j_Dh["dhat"]
        J[rx, cx] = (own - blkd).ravel()
        if self.trigger.n_state:
            st = y[sl["s"][0]].reshape(sl["s"][1])
            eps = xhat - (xhat if self.continuous else self.held)
            d_state, d_eps = self.trigger.state_jac(t, st, np.einsum("ij,ij->i", eps, eps))
            ns = self.trigger.n_state
            i_s = sl["s"][0].start
            for i in range(n):
                rows = slice(i_s + i * ns, i_s + (i + 1) * ns)
                J[rows, i_s + i * ns : i_s + (i + 1) * ns] = d_state[i]
                J[rows, ixh.start + i * n1 : ixh.start + (i + 1) * n1] = (
                    2.0 * d_eps[i][:, None] * eps[i][None, :]
                )
        return J

    def rhs_plain(self, t: float, y: np.ndarray) -> np.ndarray:
        """The same right-hand side written plainly from the modules (the reference of rhs)."""
        lp, s = self.loop, self.loop.system
        x, x0, d = self.view(y, "x"), self.view(y, "x0"), self.view(y, "d")
        xhat, dhat, Dhat = self.view(y, "xhat"), self.view(y, "dhat"), self.view(y, "Dhat")
        held = xhat if self.continuous else self.held
        u = self.law(t, held, x0, dhat)
        meas = x @ s.C.T + d @ s.E2.T
        dxh, ddh, dDh = observer_rhs(s, lp.observer, xhat, dhat, Dhat, meas, u)
        eps = xhat - held
        out = np.empty_like(y)
        out[self.slices["x"][0]] = (x @ s.A.T + u + d @ s.E1.T).ravel()
        out[self.slices["x0"][0]] = s.A @ x0
        out[self.slices["d"][0]] = mat_vec(lp.D, d).ravel()
        out[self.slices["xhat"][0]] = dxh.ravel()
        out[self.slices["dhat"][0]] = ddh.ravel()
        out[self.slices["Dhat"][0]] = dDh.ravel()
        if self.trigger.n_state:
            st = self.view(y, "s")
            out[self.slices["s"][0]] = self.trigger.state_rhs(t, st, np.sum(eps * eps, 1)).ravel()
        return out

    def margins(self, t: float, y: np.ndarray, last: np.ndarray) -> np.ndarray:
        """(N,) trigger margins at ``t`` for state ``y``; agents fire where <= 0."""
        return self.margins_many(np.array([t]), y[:, None], last)[0]

    def margins_many(self, ts: np.ndarray, ys: np.ndarray, last: np.ndarray) -> np.ndarray:
        """(K, N) margins at times ``ts (K,)`` for states ``ys (size, K)``."""
        sl = self.slices
        k = len(ts)
        xhat = ys[sl["xhat"][0]].T.reshape(k, *sl["xhat"][1])
        x0 = ys[sl["x0"][0]].T  # (K, n1)
        st = ys[sl["s"][0]].T.reshape(k, *sl["s"][1])
        eps = xhat - self.held
        z = self.z_held + self.gamma * x0[:, None, :]
        tcol = ts[:, None]
        return self.trigger.margin(tcol, st, np.einsum("kij,kij->ki", eps, eps),
                                   np.einsum("kij,kij->ki", z, z), tcol - last)

    def check_finite(self, t: float, y: np.ndarray, recorder: _Recorder) -> None:
        if np.all(np.isfinite(y)):
            return
        k = int(np.flatnonzero(~np.isfinite(y))[0])
        agent = int(self.agent_of[k])
        name = next(nm for nm, (sl, _) in self.slices.items() if sl.start <= k < sl.stop)
        who = "the leader" if agent < 0 else f"agent {agent}"
        err = SimulationDiverged(
            f"the state became non-finite at t = {t:.6g} s ({name} of {who}); the example is "
            "stiff (paper-notes item 5): use a smaller step or an implicit method",
            t, None if agent < 0 else agent,
        )
        err.partial = recorder.finish(self, self.trigger.name, {})
        raise err


class _Recorder:
    """Collects samples on the output grid and the event times."""

    def __init__(self, n: int, t_end: float, dt_out: float):
        k = int(round(t_end / dt_out))
        if k < 1 or abs(k * dt_out - t_end) > 1e-9 * max(1.0, t_end):
            raise ConfigError(f"t_end = {t_end} must be a positive multiple of dt_out = {dt_out}")
        self.grid = np.linspace(0.0, t_end, k + 1)
        self.next = 0
        self.samples: list[np.ndarray] = []
        self.helds: list[np.ndarray] = []
        self.events = [[0.0] for _ in range(n)]

    def take(self, loop: _Loop, t_hi: float, evaluate, inclusive: bool = True) -> None:
        """Record every grid time in ``[next, t_hi]`` using ``evaluate(ts) -> (size, K)``."""
        hi = np.searchsorted(self.grid, t_hi + 1e-12, side="right" if inclusive else "left")
        if hi <= self.next:
            return
        ts = self.grid[self.next : hi]
        ys = evaluate(ts)
        held = loop.xhat_view_all(ys) if loop.continuous else np.repeat(
            loop.held[None], len(ts), 0
        )
        self.samples.append(ys.T)
        self.helds.append(held)
        self.next = hi

    def finish(self, loop: _Loop, mechanism: str, stats: dict) -> Trajectory:
        n_done = self.next
        ys = np.concatenate(self.samples, 0) if self.samples else np.zeros((0, loop.size))
        held = np.concatenate(self.helds, 0) if self.helds else np.zeros((0, *loop.held.shape))
        ts = self.grid[:n_done]
        parts = {nm: ys[:, sl].reshape((len(ts), *shape))
                 for nm, (sl, shape) in loop.slices.items()}
        law = loop.law
        u = np.array([law(t, h, x0, dh) for t, h, x0, dh in zip(ts, held, parts["x0"],
                                                                parts["dhat"], strict=True)])
        u = u.reshape(held.shape)
        return Trajectory(
            mechanism=mechanism, t=ts, x=parts["x"], x0=parts["x0"], d=parts["d"],
            xhat=parts["xhat"], dhat=parts["dhat"], Dhat=parts["Dhat"],
            trigger_state=parts["s"], held=held, u=u,
            events=[np.array(e) for e in self.events], stats=stats,
        )


def _constant(y: np.ndarray):
    """An 'interpolant' that returns ``y`` at every requested time: (size, K)."""
    return lambda ts: np.repeat(y[:, None], len(ts), axis=1)



SOLVERS = {"Radau": integrate.Radau, "DOP853": integrate.DOP853, "RK45": integrate.RK45,
           "BDF": integrate.BDF, "LSODA": integrate.LSODA}


def simulate(
    loop: ClosedLoop,
    trigger: Trigger,
    t_end: float,
    dt_out: float = 1e-3,
    method: str = "Radau",
    rtol: float = 1e-9,
    atol: float = 1e-11,
    probes: int = 3,
) -> Trajectory:
    """Simulate the closed loop on ``[0, t_end]`` [s] with events located by root finding.

    Args:
        loop: the plant, observers, graph and gains.
        trigger: the rule (its own ``instants`` are not used; events go in the result).
        t_end: final time, a multiple of ``dt_out`` [s].
        dt_out: output sampling step [s].
        method: one of ``SOLVERS``.
        rtol, atol: solver tolerances.
        probes: interior points of each step where the margins are probed, so that a margin
            that dips below zero and recovers within one step is not missed.

    Returns:
        The sampled :class:`Trajectory`; ``stats`` holds steps, right-hand-side evaluations,
        restarts and wall time.
    """
    if method not in SOLVERS:
        raise ConfigError(f"unknown method {method!r}; valid: {', '.join(SOLVERS)}")
    wall = _time.perf_counter()
    lp = _Loop(loop, trigger)
    rec = _Recorder(loop.n, t_end, dt_out)
    last = np.zeros(loop.n)
    y = lp.initial()
    t = 0.0
    first_step = None
    steps = restarts = 0
    nfev = 0
    cls = SOLVERS[method]
    frac = np.linspace(0.0, 1.0, probes + 2)[1:]
    solver = None
    while True:
        if solver is not None and method == "Radau" and _restart_radau(solver, t, y):
            pass  # continued in place: keeps the Jacobian, costs one evaluation
        else:
            kw = {"jac": lp.jac} if method in ("Radau", "BDF", "LSODA") else {}
            if solver is not None:
                nfev += solver.nfev
            solver = cls(lp.rhs, t, y, t_end, rtol=rtol, atol=atol, first_step=first_step, **kw)
        event = False
        while solver.status == "running":
            try:
                message = solver.step()
            except ValueError as exc:  # e.g. Radau's LU solve meeting a non-finite iterate
                if "inf" not in str(exc) and "nan" not in str(exc).lower():
                    raise
                solver.status, message = "failed", f"{exc}"
            steps += 1
            if solver.status == "failed":
                lp.check_finite(solver.t, solver.y, rec)
                k = int(np.argmax(np.abs(solver.y)))  # the state that blew up, most likely
                agent = int(lp.agent_of[k])
                name = next(nm for nm, (sl, _) in lp.slices.items() if sl.start <= k < sl.stop)
                who = "the leader" if agent < 0 else f"agent {agent}"
                err = SimulationDiverged(
                    f"the solver {method} failed at t = {solver.t:.6g} s: {message} (largest "
                    f"state: {name} of {who}, |value| = {abs(solver.y[k]):.3g})",
                    solver.t, None if agent < 0 else agent,
                )
                err.partial = rec.finish(lp, trigger.name, {})
                raise err
            lp.check_finite(solver.t, solver.y, rec)
            t_old, t_new = solver.t_old, solver.t
            sol = solver.dense_output()
            if not lp.continuous:
                ts = t_old + frac * (t_new - t_old)
                g = lp.margins_many(ts, sol(ts), last)
                crossed = np.any(g <= 0.0, axis=0)
                if crossed.any():
                    t_star, fire = _locate(lp, sol, t_old, ts, g, crossed, last)
                    rec.take(lp, t_star, sol, inclusive=False)
                    y = sol(t_star)
                    xhat = lp.view(y, "xhat")
                    lp.set_held(np.where(fire[:, None], xhat, lp.held))
                    last = np.where(fire, t_star, last)
                    for i in np.flatnonzero(fire):
                        rec.events[i].append(float(t_star))
                    rec.take(lp, t_star, _constant(y))
                    t = t_star
                    first_step = max(min(solver.step_size, t_end - t), 1e-12) if t < t_end else None
                    event = True
                    restarts += 1
                    break
            rec.take(lp, t_new, sol)
        if not event or t >= t_end:
            break
    nfev += solver.nfev
    if rec.next < len(rec.grid):  # the last grid point when the loop ended on an event
        rec.take(lp, t_end, _constant(y))
    stats = {"method": method, "steps": steps, "nfev": nfev, "restarts": restarts,
             "wall_s": _time.perf_counter() - wall, "rtol": rtol, "atol": atol}
    return rec.finish(lp, trigger.name, stats)


_RADAU_STATE = ("t", "y", "f", "sol", "h_abs", "h_abs_old", "error_norm_old", "current_jac",
                "LU_real", "LU_complex", "t_old", "status")


def _restart_radau(solver, t: float, y: np.ndarray) -> bool:
    """Continue a scipy ``Radau`` solver from ``(t, y)`` after an event, in place.

    The right-hand side jumps at an event (a held estimate changes), so the solver's history
    (dense output, step-size predictor, LU factors at the old step) is dropped and ``f`` is
    re-evaluated; the Jacobian is kept, marked stale, and recomputed by Radau itself if
    Newton's iteration slows down. This spares the constructor's work (initial evaluation,
    Jacobian, validation) at every event. Returns False (and changes nothing) when the
    solver does not have the attributes this relies on, and the caller builds a new one.
    """
    if not all(hasattr(solver, a) for a in _RADAU_STATE) or t >= solver.t_bound:
        return False
    solver.t = t
    solver.y = np.array(y, dtype=float)
    solver.f = solver.fun(t, solver.y)
    solver.sol = None
    solver.h_abs_old = None
    solver.error_norm_old = None
    solver.current_jac = False
    solver.LU_real = solver.LU_complex = None
    solver.t_old = None
    solver.status = "running"
    return True


def _locate(lp: _Loop, sol, t_old: float, ts, g, crossed, last):
    """Earliest margin zero among the crossing agents, and who fires there.

    Only the agents whose first non-positive probe is the earliest need a root: any other
    agent's zero lies after that probe, hence after theirs.
    """
    first = np.where(crossed, np.argmax(g <= 0.0, axis=0), len(ts))
    kmin = int(first.min())
    a = t_old if kmin == 0 else ts[kmin - 1]
    b = ts[kmin]
    roots = np.full(lp.loop.n, np.inf)
    for i in np.flatnonzero(first == kmin):
        def gi(tt, i=i):
            return lp.margins(tt, sol(tt), last)[i]

        ga = gi(a)
        roots[i] = a if ga <= 0.0 else optimize.brentq(
            gi, a, b, xtol=1e-10, rtol=1e-12)
    t_star = float(np.min(roots))
    fire = roots <= t_star + 1e-10
    return t_star, fire


def simulate_reference(
    loop: ClosedLoop, trigger: Trigger, t_end: float, h: float = 1e-4, dt_out: float = 1e-3
) -> Trajectory:
    """Plain reference: fixed-step RK4 (a Python loop over steps) with bisection events.

    ``dt_out`` must be a multiple of ``h``. An event inside a step is located by bisecting
    the step (each trial a partial RK4 step from the step's start) to 1e-12 s; the loop
    then steps to the event, broadcasts, and finishes the step to the grid.
    """
    wall = _time.perf_counter()
    lp = _Loop(loop, trigger)
    rec = _Recorder(loop.n, t_end, dt_out)
    per = int(round(dt_out / h))
    if per < 1 or abs(per * h - dt_out) > 1e-12:
        raise ConfigError(f"dt_out = {dt_out} must be a multiple of h = {h}")
    nsteps = int(round(t_end / h))
    last = np.zeros(loop.n)
    rhs = lp.rhs

    def rk4(t, y, dt):
        k1 = rhs(t, y)
        k2 = rhs(t + dt / 2, y + dt / 2 * k1)
        k3 = rhs(t + dt / 2, y + dt / 2 * k2)
        k4 = rhs(t + dt, y + dt * k3)
        return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    y = lp.initial()
    rec.take(lp, 0.0, _constant(y))
    events = 0
    for k in range(nsteps):
        t0, t1 = k * h, (k + 1) * h
        ta, ya = t0, y
        while True:
            yb = rk4(ta, ya, t1 - ta)
            lp.check_finite(t1, yb, rec)
            g = lp.margins(t1, yb, last) if not lp.continuous else np.ones(loop.n)
            if not np.any(g <= 0.0):
                break
            lo, hi = ta, t1  # margin > 0 at lo, <= 0 at hi
            while hi - lo > 1e-12:
                mid = 0.5 * (lo + hi)
                gm = lp.margins(mid, rk4(ta, ya, mid - ta), last)
                if np.any(gm <= 0.0):
                    hi = mid
                else:
                    lo = mid
            ya = rk4(ta, ya, hi - ta)
            fire = lp.margins(hi, ya, last) <= 0.0
            xhat = lp.view(ya, "xhat")
            lp.set_held(np.where(fire[:, None], xhat, lp.held))
            last = np.where(fire, hi, last)
            for i in np.flatnonzero(fire):
                rec.events[i].append(float(hi))
            events += 1
            ta = hi
        y = yb
        if (k + 1) % per == 0:
            rec.take(lp, t1, _constant(y))
    stats = {"method": f"RK4 h={h:g}", "steps": nsteps, "nfev": 4 * nsteps, "restarts": events,
             "wall_s": _time.perf_counter() - wall}
    return rec.finish(lp, trigger.name, stats)
