"""Event-trigger rules: when does follower i broadcast its estimate?

Every rule is written as a *margin* ``g_i`` that is positive while agent i stays silent; agent
i broadcasts at the first instant its margin reaches zero. The continuous-time simulator of
the linear plant locates that instant by root finding on ``g_i``; the sampled loop (robots)
checks it at every control instant. Quantities, per agent i:

* ``eps_i = xhat_i - h_i``: the estimate minus ``h_i``, what agent i's neighbours hold of it
  (:mod:`controllers.hold`), under any hold; for the paper's zero-order hold ``h_i`` is the last
  broadcast ``xhat_i(t_k^i)``, so ``eps_i`` is the error since agent i last broadcast
  (docs/paper.md, reading 11). Passed as ``eps_sq = |eps_i|^2`` with shape (N,);
* ``z_i = sum_j a_ij (h_j - h_i) + gamma_i (x0 - h_i)``: the local disagreement the law (3.15)
  acts on, passed as ``z_sq`` (N,);
* ``since`` (N,): time since agent i last broadcast [s].

Rules (docs/paper.md, reading 6, for the static ones, which the paper leaves undefined):

``dynamic`` (3.16)-(3.17)
    ``g_i = xi_i eta_i - r3 exp(-alpha t) - r4 eps_sq``, with
    ``eta_i' = -xi_i eta_i + r1 eps_sq + r2 exp(-alpha t)``, ``eta_i(0) = eta0 > 0``.
``static``
    the fixed absolute threshold: ``g_i = c - eps_sq`` (broadcast when ``|eps_i|^2 >= c``).
``relative``
    the classic relative rule with an offset that excludes Zeno behaviour:
    ``g_i = sigma z_sq + c0 - eps_sq``.
``periodic``
    ``g_i = period - since``: broadcast every ``period`` seconds.
``continuous``
    always broadcast: on the sampled loop, every control instant; in the continuous-time
    simulation, the law reads the live estimates (no transmissions are counted there).

``dwell`` (the event rules' common parameter, 0 = off)
    a minimum time between two broadcasts of one agent (time regularisation, as in Dolk,
    Borgers, Heemels 2017 for dynamic rules; a related idea, a rule checked only every h
    seconds, is the periodic event-triggered control of Heemels, Donkers, Teel 2013): within
    ``dwell`` of its last broadcast an agent stays silent whatever its rule says, and a rule
    that asked during the dwell is served at its end (:meth:`Trigger.margin`). It bounds the
    rate by construction (at most one broadcast per agent per ``dwell``: no Zeno behaviour;
    a heartbeat, ``force`` in :meth:`Trigger.check_inplace`, is the one thing that overrides
    it) and keeps a rule from talking at every step through a recovery. The paper's theorems
    do not cover it: while the gate is shut ``|eps_i|`` can exceed the rule's threshold, and
    the dynamic rule's ``eta_i`` follows (3.17) unchanged, so it may go below zero. Once
    ``xi_i eta_i < r3`` the rule's margin is negative even at ``eps_i = 0``: the agent then
    broadcasts at every dwell's end, a clock of period ``dwell``, until ``eta_i`` has
    recovered (rate ``xi_i``). On the robots that is what a robot stuck on the slush does for
    a few seconds (docs/transport.md, "The dwell"). In the continuous simulator a dwell ends
    1e-9 s early (the sampled loop's tolerance, see :meth:`Trigger.margin`). The sampled rule
    counts the broadcasts the dwell delayed (:attr:`Trigger.dwell_delayed`, in
    ``summary.json``), a count that changes no decision.

Every agent broadcasts at ``t = 0`` (``t_1^i = 0``); that broadcast is recorded as an instant
but is *not* counted as a transmission (docs/paper.md, reading 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import jit
from .errors import BadShape, BadValue, ConfigError, UnknownKey, UnknownName
from .portable import exp, exp_scalar

TRIGGER_NAMES = ("dynamic", "static", "relative", "periodic", "continuous")
#: The largest team whose dynamic rule steps a quiet instant in Python floats.
SMALL_RULE = 16


def _exp_neg(alpha: float, t):
    """``exp(-alpha t)``: at one sampling instant (a float ``t``: the sampled rule) in the same
    bits on every machine (:mod:`controllers.portable`); at the continuous simulator's arrays
    of instants numpy's, as that simulator depends on the machine's kernels anyway (scipy's
    Radau, on LAPACK)."""
    if isinstance(t, float):
        return exp_scalar(-alpha * t)
    return np.exp(-alpha * np.asarray(t))


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise BadValue(f"{name} must be > 0, got {value}")
    return value


def _per_agent(name: str, value, n: int) -> np.ndarray:
    """One value shared by all n agents, or one per agent, as an (n,) float array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape == (1,):
        return np.full(n, float(arr.reshape(-1)[0]))
    if arr.shape != (n,):
        raise BadShape(
            f"{name} must be one number or {n} (one per agent), got shape {arr.shape}"
        )
    return arr.copy()


@dataclass
class Trigger:
    """Base class. Subclasses define :meth:`rule_margin` and, if they carry state, its
    dynamics; :meth:`margin` applies the dwell to it.

    The state array ``state`` has shape (N, n_state); ``last`` (N,) is each agent's last event
    time [s] (0 at the start). The record of all event instants and counts is the network's
    (:class:`controllers.network.Network`), the one place broadcasts are kept.
    """

    n: int
    #: minimum time between two broadcasts of one agent [s], >= 0 (0: off). See
    #: :meth:`margin`; only the event rules (dynamic, static, relative) take it. Keyword only,
    #: so that a rule's own parameters keep their positions (``StaticTrigger(n, threshold)``).
    dwell: float = field(default=0.0, kw_only=True)
    #: whether the margin reads ``z_sq`` (callers may pass zeros otherwise)
    uses_disagreement = False
    n_state: int = field(init=False, default=0)
    continuous: bool = field(init=False, default=False)
    name: str = field(init=False, default="")
    #: whether the rule accepts a dwell (the clocks and the continuous baseline do not)
    takes_dwell = True
    #: whether :meth:`rule_margin` reads ``since`` (the sampled rule passes None otherwise)
    reads_since = True
    #: the compiled :meth:`check_inplace` of a rule that has one (:class:`DynamicTrigger`),
    #: None for the others (and when compiled kernels are off: :mod:`controllers.jit`)
    _jit = None

    def __post_init__(self):
        if int(self.n) < 1:
            raise BadValue(f"a trigger needs at least one agent, got n = {self.n}")
        dwell = float(self.dwell)
        if not (math.isfinite(dwell) and dwell >= 0):
            raise BadValue(f"trigger {self.name!r}: dwell must be a finite number of "
                              f"seconds >= 0, got {self.dwell!r}")
        if dwell and not self.takes_dwell:
            raise _no_dwell(self.name)
        self.dwell = dwell
        self.reset()

    # -- pure pieces used by the continuous-time simulator ---------------------------------
    def initial_state(self) -> np.ndarray:
        """(N, n_state) state at t = 0."""
        return np.zeros((self.n, self.n_state))

    def state_rhs(self, t: float, state: np.ndarray, eps_sq: np.ndarray) -> np.ndarray:
        """(N, n_state) time derivative of the internal state."""
        return np.zeros_like(state)

    def state_jac(self, t, state, eps_sq):
        """Derivatives of :meth:`state_rhs`: ``(N, n_state, n_state)`` w.r.t. the state and
        ``(N, n_state)`` w.r.t. ``eps_sq``."""
        return np.zeros((self.n, self.n_state, self.n_state)), np.zeros((self.n, self.n_state))

    def margin(self, t, state, eps_sq, z_sq, since) -> np.ndarray:
        """(N,) margin ``g_i``: the agent broadcasts when it reaches 0.

        The rule's own margin (:meth:`rule_margin`) with the dwell applied:
        ``max(g_i, dwell - since_i)``. Within ``dwell`` of agent i's last broadcast that is
        positive, so it stays silent; at the dwell's end it is ``max(g_i, 0)``, so a rule that
        asked to broadcast during the dwell broadcasts then; afterwards it has the sign of
        ``g_i`` (the same zeros, so the same events as the rule). It is continuous in t
        wherever ``g_i`` is, so the continuous simulator's root finder needs no special case.

        Also vectorised over leading sample axes: ``t`` and ``since`` (K, 1) or (K, N),
        ``state (K, N, n_state)``, ``eps_sq, z_sq (K, N)`` give (K, N)."""
        g = self.rule_margin(t, state, eps_sq, z_sq, since)
        if self.dwell:
            g = np.maximum(g, self._gate(since))
        return g

    def _gate(self, since):
        """The dwell's term of :meth:`margin`, ``dwell - since``: positive while the gate is
        shut. The tolerance makes a dwell that is a multiple of the sampling step end on it."""
        return self.dwell - since - 1e-9 * max(1.0, self.dwell)

    def rule_margin(self, t, state, eps_sq, z_sq, since) -> np.ndarray:
        """The rule's margin without the dwell; shapes as :meth:`margin`."""
        raise NotImplementedError

    def max_dt(self) -> float:
        """Largest sampling step for which the sampled rule keeps its guarantees [s]."""
        return math.inf

    # -- the sampled (discrete-time) rule ---------------------------------------------------
    def reset(self) -> None:
        """Forget all events and restore the initial state."""
        self.state = self.initial_state()
        self.last = np.zeros(self.n)
        #: (N,) broadcasts the sampled rule decided after t = 0 (heartbeats included)
        self.fired = np.zeros(self.n, dtype=np.int64)
        #: (N,) of those, the ones the dwell delayed: the rule's own margin had reached zero
        #: at a sampling instant inside the dwell, and the agent broadcast at the dwell's
        #: end (the first instant the gate was open). A count only: it changes no decision.
        self.dwell_delayed = np.zeros(self.n, dtype=np.int64)
        self._asked = np.zeros(self.n, dtype=bool)  # the rule asked while the gate was shut
        self._asked_any = False  # whether any _asked is set (the fast path of check_inplace)

    def check_inplace(
        self, t: float, eps_sq: np.ndarray, z_sq: np.ndarray, dt: float,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Decide at the sampling instant ``t`` who broadcasts, then advance the state to t + dt.

        Args:
            t: current time [s].
            eps_sq: (N,) ``|xhat_i(t) - h_i(t)|^2``, ``h_i`` what the neighbours hold of i.
            z_sq: (N,) squared local disagreement.
            dt: time to the next sampling instant [s].
            force: (N,) bool, agents that broadcast now whatever the rule says (a heartbeat);
                their state advances as after any broadcast.

        Returns:
            (N,) boolean mask of the agents that broadcast now. At t = 0 nobody fires here
            (the initial broadcast is implicit).
        """
        if self._jit is not None:  # the dynamic rule's compiled check (same bits), if it runs
            fire = self._compiled_check(t, eps_sq, dt, force)
            if fire is not None:
                return fire
        if self.continuous:
            fire = np.full(self.n, t > 0)
        else:
            # The common instant: no margin at or below zero, no heartbeat, no request left
            # from the dwell. Then nobody fires, the counts and the dwell's requests stay as
            # they are, and only the state moves: the full rule below would do exactly that.
            if force is None and not self._asked_any:
                fire = self._quiet_instant(t, eps_sq, z_sq, dt)
                if fire is not None:
                    return fire
            since = t - self.last
            g = self.rule_margin(t, self.state, eps_sq, z_sq, since)
            if self.dwell:  # the same margin as margin(), its two terms kept for the count
                gate = self._gate(since)
                fire = np.maximum(g, gate) <= 0.0
                shut = gate > 0
                if t > 0:
                    self.dwell_delayed += fire & self._asked & ~shut
                self._asked = shut & (self._asked | (g <= 0.0))
            else:
                fire = g <= 0.0
            if force is not None:
                fire |= force
            if t <= 0:
                fire[:] = False
        if self.dwell:
            self._asked &= ~fire  # a broadcast (a heartbeat too) starts a new dwell
            self._asked_any = bool(self._asked.any())
        self.fired += fire
        if fire.any():
            self.last = np.where(fire, t, self.last)
            eps_sq = np.where(fire, 0.0, eps_sq)
        self.state = self.step_state(t, dt, self.state, eps_sq)
        return fire

    def _quiet_instant(self, t, eps_sq, z_sq, dt) -> np.ndarray | None:
        """At an instant with no heartbeat and no request left from the dwell: None if some
        margin is at or below zero (the full rule decides), else nobody fires: the state is
        stepped and the (N,) False mask returned. (Python's min over the list: a NaN margin
        either comes out, and the full rule decides, or is passed over; it never fires.)"""
        since = t - self.last if self.reads_since else None
        if min(self.rule_margin(t, self.state, eps_sq, z_sq, since).tolist()) > 0.0:
            self.state = self.step_state(t, dt, self.state, eps_sq)
            return np.zeros(self.n, dtype=bool)
        return None

    def step_state(self, t: float, dt: float, state: np.ndarray, eps_sq: np.ndarray) -> np.ndarray:
        """State at ``t + dt`` with ``eps_sq`` held over the step."""
        return state


@dataclass
class DynamicTrigger(Trigger):
    """The paper's dynamic rule (3.16)-(3.17); ``xi`` may be a scalar or one value per agent."""

    reads_since = False

    xi: float | np.ndarray = 2.0
    r1: float = -1.0
    r2: float = 0.6
    r3: float = -0.5
    r4: float = 1.0
    alpha: float = 0.5
    eta0: float | np.ndarray = 1.0

    def __post_init__(self):
        self.name = "dynamic"
        self.n_state = 1
        xi, eta0 = (_per_agent(nm, v, int(self.n)) for nm, v in (("xi", self.xi),
                                                                  ("eta0", self.eta0)))
        if not np.all(np.isfinite(xi)) or np.any(xi <= 0):
            raise BadValue(f"xi must be > 0 for every agent, got {xi.tolist()}")
        if not np.all(np.isfinite(eta0)) or np.any(eta0 <= 0):
            raise BadValue(f"eta(0) must be > 0 for every agent, got {eta0.tolist()}")
        if not self.r1 < 0:
            raise BadValue(f"r1 must be < 0 (constraint under (3.16)), got r1 = {self.r1}")
        if not self.r3 < 0:
            raise BadValue(f"r3 must be < 0 (constraint under (3.16)), got r3 = {self.r3}")
        if not self.r4 > 0:
            raise BadValue(f"r4 must be > 0 (constraint under (3.16)), got r4 = {self.r4}")
        if not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise BadValue(f"alpha must be >= 0, got {self.alpha}")
        self.xi, self.eta0 = xi, eta0
        self._dt_cache = None
        self._exp_memo = None  # (-alpha t, exp(-alpha t)) of the last sampling instant
        self._jit = jit.compiled(dynamic_check)  # None when compiled kernels are off
        super().__post_init__()

    def __getstate__(self) -> dict:
        # the compiled kernel is this process's: not pickled (nor copied), got again
        return {k: v for k, v in self.__dict__.items() if k != "_jit"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._jit = jit.compiled(dynamic_check)

    def _compiled_check(self, t, eps_sq, dt, force) -> np.ndarray | None:
        """:meth:`Trigger.check_inplace` in one call of the compiled :func:`dynamic_check`, for
        a float ``t`` (the portable ``exp(-alpha t)``, :meth:`_exp_at`), float arrays of the
        team's shapes and a rule whose margin, step and quiet instant are this class's; None
        otherwise (the numpy path decides then). The same bits as the numpy path: the
        returned (N,) mask, a new (N, 1) ``state``, ``last`` (a new array when someone
        broadcast), ``fired``, ``dwell_delayed`` and ``_asked`` (in place) and ``_asked_any``.
        """
        ok = _COMPILES.get(type(self))
        if ok is None:
            ok = _COMPILES[type(self)] = _compiles(type(self))
        n = self.n
        if not (ok and isinstance(t, float) and type(eps_sq) is np.ndarray
                and eps_sq.dtype is _F64 and self.state.dtype is _F64
                and self.last.dtype is _F64):
            return None
        if force is None:
            force = _NO_FORCE
        elif not (type(force) is np.ndarray and force.dtype is _BOOL and force.shape == (n,)):
            return None
        packed = self._factors(dt)[6]
        ex = self._exp_at(t)
        dwell = self.dwell
        fire = np.empty(n, dtype=bool)
        eta = np.empty((n, 1))
        # the scalars as the numpy path makes them (``r3 exp(-alpha t)`` and the dwell's
        # tolerance in Python, of the parameters' own types), then as doubles: the value the
        # numpy path subtracts from its float arrays
        flags = self._jit(t, ex, float(self.r3 * ex), float(self.r2), float(self.r4),
                          float(dwell), float(1e-9 * max(1.0, dwell)), n <= SMALL_RULE,
                          self._asked_any, packed, self.state, eps_sq, self.last, self.fired,
                          self.dwell_delayed, self._asked, force, fire, eta)
        if flags < 0:  # shapes the kernel does not take: nothing was changed
            return None
        if dwell:
            self._asked_any = bool(flags & 2)
        if flags & 1:
            self.last = np.where(fire, t, self.last)
        self.state = eta
        return fire

    def initial_state(self) -> np.ndarray:
        return self.eta0.reshape(-1, 1).copy()

    def state_rhs(self, t, state, eps_sq):
        return (-self.xi * state[:, 0] + self.r1 * eps_sq + self.r2 * math.exp(-self.alpha * t))[
            :, None
        ]

    def state_jac(self, t, state, eps_sq):
        return -self.xi.reshape(-1, 1, 1), np.full((self.n, 1), self.r1)

    def rule_margin(self, t, state, eps_sq, z_sq, since):
        if isinstance(t, float):  # a sampling instant: the same value, fewer numpy calls
            # r4 = 1 multiplies exactly (1 x = x), so the product is left out then
            e = eps_sq if self.r4 == 1.0 else self.r4 * eps_sq
            return self.xi * state[..., 0] - self.r3 * self._exp_at(t) - e
        return self.xi * state[..., 0] - self.r3 * _exp_neg(self.alpha, t) - self.r4 * eps_sq

    def _quiet_instant(self, t, eps_sq, z_sq, dt) -> np.ndarray | None:
        """:meth:`Trigger._quiet_instant` in Python floats for up to :data:`SMALL_RULE`
        agents at a sampling instant: the margin ``xi_i eta_i - r3 exp(-alpha t) - r4 eps_i``
        and the step of :meth:`step_state`, the same operations in the same order, so the same
        bits (a subclass with its own margin or step takes the arrays)."""
        cls = type(self)
        if (self.n > SMALL_RULE or not isinstance(t, float)
                or cls.step_state is not DynamicTrigger.step_state
                or cls.rule_margin is not DynamicTrigger.rule_margin):
            return super()._quiet_instant(t, eps_sq, z_sq, dt)
        rows = self._factors(dt)[5]
        xi, decay, phi_r1, psi0, r2_psi0 = rows
        e = self._exp_at(t)
        floor, r4 = self.r3 * e, self.r4
        eta = self.state.ravel().tolist()
        eps = eps_sq.tolist()
        for x, h, q in zip(xi, eta, eps, strict=True):
            if not (x * h - floor - (q if r4 == 1.0 else r4 * q)) > 0.0:
                return None  # at or below zero (or NaN): the full rule decides
        r2 = self.r2
        forcing = r2_psi0 if e == 1.0 else [r2 * (p * e) for p in psi0]
        self.state = np.array([[dk * h + pk * q + fk] for dk, h, pk, q, fk in
                               zip(decay, eta, phi_r1, eps, forcing, strict=True)])
        return np.zeros(self.n, dtype=bool)

    def _exp_at(self, t: float) -> float:
        """``exp(-alpha t)`` at the sampling instant ``t`` (:func:`_exp_neg` of a float), kept
        for the next call: the margin and the state's step at one instant both need it."""
        arg = -self.alpha * t
        memo = self._exp_memo
        if memo is None or memo[0] != arg:  # exp(+0) = exp(-0) = 1 exactly, so == will do
            memo = self._exp_memo = (arg, exp_scalar(arg))
        return memo[1]

    def _zoh_factors(self, dt):
        """Factors of the exact update over ``dt`` that do not depend on t or the state.

        ``decay = exp(-xi dt)``, ``phi = (1 - decay) / xi`` and ``psi0``, the integral of
        ``exp(-xi (dt - s)) exp(-alpha s)`` over [0, dt]; each (N,).
        """
        xi, a = self.xi, self.alpha
        decay = exp(-xi * dt)
        diff = xi - a
        with np.errstate(divide="ignore", invalid="ignore"):
            psi0 = np.where(
                np.abs(diff) > 1e-12,
                (exp_scalar(-a * dt) - decay) / np.where(np.abs(diff) > 1e-12, diff, 1.0),
                dt * decay,
            )
        return decay, (1.0 - decay) / xi, psi0

    def _factors(self, dt: float):
        """``(key, decay, phi r1, psi0, r2 psi0, the same as lists with xi first, the same as
        one (5, N) array with xi first)`` for the step ``dt``, each (N,) but the last, made
        once per ``dt`` and parameters (:meth:`_zoh_factors`); ``r2 psi0`` is the forcing
        when ``exp(-alpha t) = 1`` (alpha = 0: every step), as ``psi0 * 1 = psi0`` exactly.
        The (5, N) array is :func:`dynamic_check`'s ``packed``."""
        # the key holds xi's values, so an in-place change of xi (or a new array) is seen
        key = (dt, self.alpha, self.r1, self.r2, self.xi.tobytes())
        c = self._dt_cache
        if c is None or c[0] != key:
            decay, phi, psi0 = self._zoh_factors(dt)
            phi_r1, r2_psi0 = phi * self.r1, self.r2 * psi0
            rows = (self.xi, decay, phi_r1, psi0, r2_psi0)
            c = self._dt_cache = (key, decay, phi_r1, psi0, r2_psi0,
                                  tuple(a.tolist() for a in rows), np.array(rows, dtype=float))
        return c

    def step_state(self, t, dt, state, eps_sq):
        """Exact solution of (3.17) over [t, t+dt] with ``eps_sq`` held (zero-order hold).

        The factors that depend only on ``dt`` (and the parameters) are computed once per
        ``dt``; the result is the same, bit for bit, as the formula evaluated afresh (the
        tests' plain reference, tests/reference_impl.py).
        """
        _, decay, phi_r1, psi0, r2_psi0, _, _ = self._factors(dt)
        e = self._exp_at(t)
        forcing = r2_psi0 if e == 1.0 else self.r2 * (psi0 * e)
        eta = decay * state[:, 0] + phi_r1 * eps_sq + forcing
        return eta[:, None]

    def max_dt(self) -> float:
        """A step that keeps ``eta > 0`` for the sampled rule (Proposition 2, sampled), as long
        as the rule is not gated by a dwell (with one, ``eta`` may go below zero: module
        docstring).

        Between events ``r4 eps_sq < xi eta - r3 exp(-alpha t)``; the exact update then stays
        positive if ``exp(-xi dt) (1 + rho) > rho`` with ``rho = -r1 / r4`` and
        ``r2 exp(-alpha dt) >= r1 r3 / r4``.
        """
        rho = -self.r1 / self.r4
        bound1 = float(np.min(np.log((1.0 + rho) / rho) / self.xi))
        ratio = self.r1 * self.r3 / (self.r4 * self.r2) if self.r2 > 0 else math.inf
        if ratio >= 1.0:
            return 0.0
        bound2 = math.inf if self.alpha == 0 or ratio <= 0 else -math.log(ratio) / self.alpha
        return min(bound1, bound2)

    def constraints(self, c2: float | None = None) -> list[tuple[str, bool, float]]:
        """The constraints written under (3.16), each ``(text, holds, margin)``.

        ``r1 + 1/c2 < r4`` needs the ``c2`` of Theorem 3; it is left out when ``c2`` is None.
        """
        r1, r2, r3, r4 = self.r1, self.r2, self.r3, self.r4
        out = [
            ("xi_i > 0", bool(np.all(self.xi > 0)), float(np.min(self.xi))),
            ("r1 < 0", r1 < 0, -r1),
            ("r3 < 0", r3 < 0, -r3),
            ("r4 > 0", r4 > 0, r4),
            ("r3 > r2 r4 / r1", r3 > r2 * r4 / r1, r3 - r2 * r4 / r1),
            ("eta_i(0) > 0", bool(np.all(self.eta0 > 0)), float(np.min(self.eta0))),
        ]
        if c2 is not None:
            out.append(("r1 + 1/c2 < r4", r1 + 1.0 / c2 < r4, r4 - r1 - 1.0 / c2))
        return out


_F64 = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)
_NO_FORCE = np.zeros(0, dtype=bool)  # no heartbeat, for the kernel (a length-0 mask)
#: the dynamic rule's classes whose check compiles (:func:`_compiles`), by class
_COMPILES: dict = {}


def _compiles(cls) -> bool:
    """Whether ``cls`` (a :class:`DynamicTrigger`) has the margin, the step and the quiet
    instant that :func:`dynamic_check` reproduces: none of them overridden."""
    return all(getattr(cls, m) is getattr(DynamicTrigger, m) for m in (
        "rule_margin", "step_state", "_quiet_instant", "_gate", "_exp_at", "_factors",
        "_zoh_factors", "_compiled_check"))


def dynamic_check(t, ex, floor, r2, r4, dwell, tol, small, asked_any, packed, state, eps, last,
                  fired, delayed, asked, force, fire, eta):
    """The sampled dynamic rule at the instant ``t``: :meth:`Trigger.check_inplace` of a
    :class:`DynamicTrigger` (quiet instant, full rule with the dwell, state step), per agent.

    Args:
        t: the sampling instant [s]; ``ex``: ``exp(-alpha t)`` (:meth:`DynamicTrigger._exp_at`).
        floor: ``r3 ex``; r2, r4: the rule's constants; ``dwell`` [s] and ``tol``,
            ``1e-9 max(1, dwell)``.
        small: ``N <= SMALL_RULE`` (which quiet-instant test applies); ``asked_any``:
            :attr:`Trigger._asked_any` before the check.
        packed: (5, N) ``[xi, decay, phi r1, psi0, r2 psi0]`` (:meth:`DynamicTrigger._factors`).
        state: (N, 1) ``eta`` at ``t``; eps: (N,) ``eps_sq``; last: (N,) the last broadcasts.
        fired, delayed: (N,) int counts, asked: (N,) bool, updated in place.
        force: (N,) bool heartbeat, or length 0 for none.
        fire: (N,) bool, written: who broadcasts. eta: (N, 1), written: ``eta`` at ``t + dt``.

    Returns:
        -1 (and nothing written) when a shape is not the team's; else bit 0: someone
        broadcast (the caller then sets ``last``), bit 1: some ``asked`` is left set.

    The same bits as the numpy path, operation by operation: the margin
    ``(xi eta - r3 ex) - e`` with ``e = eps`` when ``r4 == 1`` (the product left out) else
    ``r4 eps``; the quiet instant (no heartbeat, no request left: for ``small`` teams every
    margin ``> 0``, else Python's ``min`` over the list ``> 0``, which passes over a NaN after
    the first entry): nobody fires, only the state moves. Otherwise the full rule:
    ``gate = (dwell - (t - last)) - tol``; ``maximum(g, gate) <= 0`` is ``g <= 0 and
    gate <= 0`` (False when either is NaN, as maximum's NaN compares False); the count
    ``fire & asked & ~shut`` if ``t > 0`` before the heartbeat; ``asked = shut & (asked |
    (g <= 0))``, the heartbeat, nobody at ``t <= 0``, ``asked &= ~fire``; no dwell (``dwell
    == 0``, Python's falsy): ``g <= 0`` and ``asked`` untouched. The step
    ``(decay eta + phi r1 q) + forcing``, ``q = +0.0`` for a broadcast (``np.where(fire,
    0.0, eps)``) else ``eps``, ``forcing = r2 psi0`` if ``ex == 1`` else ``r2 (psi0 ex)``.
    """
    n = eps.shape[0]
    has_force = force.shape[0] != 0
    if (state.shape[0] != n or state.shape[1] != 1 or packed.shape[0] != 5
            or packed.shape[1] != n or last.shape[0] != n or fired.shape[0] != n
            or delayed.shape[0] != n or asked.shape[0] != n or fire.shape[0] != n
            or eta.shape[0] != n or eta.shape[1] != 1 or (has_force and force.shape[0] != n)):
        return -1
    plain = r4 == 1.0
    one = ex == 1.0
    quiet = not has_force and not asked_any
    if quiet:
        low = 0.0
        for i in range(n):
            q = eps[i]
            g = packed[0, i] * state[i, 0] - floor - (q if plain else r4 * q)
            if small:
                if not g > 0.0:
                    quiet = False
                    break
            elif i == 0 or g < low:
                low = g
        if not small and not low > 0.0:
            quiet = False
    flags = 0
    gated = dwell != 0.0
    for i in range(n):
        q = eps[i]
        f = False
        a = False
        if not quiet:
            g = packed[0, i] * state[i, 0] - floor - (q if plain else r4 * q)
            if gated:
                gate = dwell - (t - last[i]) - tol
                f = g <= 0.0 and gate <= 0.0
                shut = gate > 0
                a = asked[i]
                if t > 0 and f and a and not shut:
                    delayed[i] += 1
                a = shut and (a or g <= 0.0)
            else:
                f = g <= 0.0
            if has_force and force[i]:
                f = True
            if t <= 0:
                f = False
            if gated:
                a = a and not f
                asked[i] = a
                if a:
                    flags |= 2
            if f:
                fired[i] += 1
                flags |= 1
                q = 0.0
        fire[i] = f
        forcing = packed[4, i] if one else r2 * (packed[3, i] * ex)
        eta[i, 0] = packed[1, i] * state[i, 0] + packed[2, i] * q + forcing
    return flags


@dataclass
class StaticTrigger(Trigger):
    """Fixed absolute threshold: broadcast when ``|eps_i|^2 >= threshold``."""

    reads_since = False

    threshold: float = 0.1

    def __post_init__(self):
        self.name = "static"
        self.threshold = _positive("static threshold", self.threshold)
        super().__post_init__()

    def rule_margin(self, t, state, eps_sq, z_sq, since):
        return self.threshold - eps_sq


@dataclass
class RelativeTrigger(Trigger):
    """Relative rule: broadcast when ``|eps_i|^2 >= sigma |z_i|^2 + offset``."""

    reads_since = False

    sigma: float = 0.05
    offset: float = 1e-4
    uses_disagreement = True

    def __post_init__(self):
        self.name = "relative"
        self.sigma = _positive("relative sigma", self.sigma)
        self.offset = _positive("relative offset", self.offset)
        super().__post_init__()

    def rule_margin(self, t, state, eps_sq, z_sq, since):
        return self.sigma * z_sq + self.offset - eps_sq


@dataclass
class PeriodicTrigger(Trigger):
    """Broadcast every ``period`` seconds."""

    period: float = 0.1
    takes_dwell = False

    def __post_init__(self):
        self.name = "periodic"
        self.period = _positive("period", self.period)
        super().__post_init__()

    def rule_margin(self, t, state, eps_sq, z_sq, since):
        # tolerance: a period that is a multiple of the sampling step fires on that step
        return self.period - since - 1e-9 * max(1.0, self.period)


@dataclass
class ContinuousTrigger(Trigger):
    """Always broadcast (the event-free baseline)."""

    takes_dwell = False

    def __post_init__(self):
        self.name = "continuous"
        self.continuous = True
        super().__post_init__()

    def rule_margin(self, t, state, eps_sq, z_sq, since):
        return np.full(np.shape(eps_sq), -1.0)


#: The rule classes by name (their fields are the parameters and their defaults).
TRIGGER_CLASSES = {
    "dynamic": DynamicTrigger,
    "static": StaticTrigger,
    "relative": RelativeTrigger,
    "periodic": PeriodicTrigger,
    "continuous": ContinuousTrigger,
}
_PARAMS = {
    "dynamic": ("xi", "r1", "r2", "r3", "r4", "alpha", "eta0", "dwell"),
    "static": ("threshold", "dwell"),
    "relative": ("sigma", "offset", "dwell"),
    "periodic": ("period",),
    "continuous": (),
}


def _no_dwell(name: str) -> ConfigError:
    """The error for a dwell given to a rule that takes none, naming those that do."""
    takers = ", ".join(k for k, cls in TRIGGER_CLASSES.items() if cls.takes_dwell)
    return UnknownKey(f"trigger {name!r} takes no dwell (it is a clock or always "
                       f"broadcasts); dwell applies to: {takers}")


def make_trigger(name: str, n: int, **params) -> Trigger:
    """Build a trigger by name, rejecting unknown names and parameters with a clear message."""
    if name not in TRIGGER_CLASSES:
        raise UnknownName(f"unknown trigger {name!r}; valid triggers: "
                          f"{', '.join(TRIGGER_NAMES)}", name=name, valid=TRIGGER_NAMES)
    extra = set(params) - set(_PARAMS[name])
    if "dwell" in extra:
        raise _no_dwell(name)
    if extra:
        raise UnknownKey(
            f"trigger {name!r} has no parameter {sorted(extra)[0]!r}; valid: "
            + (", ".join(_PARAMS[name]) or "none")
        )
    for key, value in params.items():
        _check_number(name, key, value)
    return TRIGGER_CLASSES[name](n=n, **params)


#: parameters that may also be given one per agent
PER_AGENT = ("xi", "eta0")


def _check_number(trigger: str, key: str, value) -> None:
    """ConfigError unless ``value`` is a finite real number (or, for :data:`PER_AGENT`
    parameters, a flat list of them)."""
    def real(v):
        return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                and math.isfinite(v))

    if real(value):
        return
    if key in PER_AGENT and isinstance(value, (list, tuple, np.ndarray)) and len(value) and all(
            real(v) for v in np.ravel(np.asarray(value, dtype=object))) and np.ndim(value) == 1:
        return
    what = "a finite number" + (" or one per agent" if key in PER_AGENT else "")
    raise BadValue(f"trigger {trigger!r}: {key} must be {what}, got {value!r}")


def trigger_params(name: str) -> tuple[str, ...]:
    """Parameter names accepted by trigger ``name``."""
    if name not in _PARAMS:
        raise UnknownName(f"unknown trigger {name!r}; valid triggers: "
                          f"{', '.join(TRIGGER_NAMES)}", name=name, valid=TRIGGER_NAMES)
    return _PARAMS[name]


def trigger_parameters(trigger: Trigger) -> dict:
    """The parameters ``trigger`` runs with, in the order of :func:`trigger_params`, ready for
    JSON (per-agent arrays as lists): the one record of a run's rule, in ``summary.json`` of
    ``detc run`` and ``detc paper`` and in the sweep's rows. Units as the rule's fields
    (``period`` and ``dwell`` [s])."""
    out = {}
    for key in trigger_params(trigger.name):
        value = getattr(trigger, key)
        out[key] = value.tolist() if isinstance(value, np.ndarray) else value
    return out
