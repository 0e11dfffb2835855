"""Event-trigger rules: when does follower i broadcast its estimate?

Every rule is written as a *margin* ``g_i`` that is positive while agent i stays silent; agent
i broadcasts at the first instant its margin reaches zero. The continuous-time simulator of
the linear plant locates that instant by root finding on ``g_i``; the sampled loop (robots)
checks it at every control instant. Quantities, per agent i:

* ``eps_i = xhat_i - h_i``: the estimate minus ``h_i``, what agent i's neighbours hold of it
  (:mod:`controllers.network.holds`), under any hold; for the paper's zero-order hold ``h_i`` is
  the last broadcast ``xhat_i(t_k^i)``, so ``eps_i`` is the error since agent i last broadcast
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

from controllers.errors import BadShape, BadValue, ConfigError, UnknownKey
from controllers.portable import exp_scalar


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


def no_dwell(name: str) -> ConfigError:
    """The error for a dwell given to a rule that takes none, naming the built-in rules that
    take one (:mod:`controllers.triggers.registry` lists them)."""
    from controllers.triggers.registry import RULES

    takers = ", ".join(k for k, cls in RULES.items() if cls.takes_dwell)
    return UnknownKey(f"trigger {name!r} takes no dwell (it is a clock or always "
                      f"broadcasts); dwell applies to: {takers}")


@dataclass
class Trigger:
    """Base class. Subclasses define :meth:`rule_margin` and, if they carry state, its
    dynamics; :meth:`margin` applies the dwell to it.

    The state array ``state`` has shape (N, n_state); ``last`` (N,) is each agent's last event
    time [s] (0 at the start). The record of all event instants and counts is the network's
    (:class:`controllers.network.fixed.Network`), the one place broadcasts are kept.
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

    def __post_init__(self):
        if int(self.n) < 1:
            raise BadValue(f"a trigger needs at least one agent, got n = {self.n}")
        dwell = float(self.dwell)
        if not (math.isfinite(dwell) and dwell >= 0):
            raise BadValue(f"trigger {self.name!r}: dwell must be a finite number of "
                              f"seconds >= 0, got {self.dwell!r}")
        if dwell and not self.takes_dwell:
            raise no_dwell(self.name)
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
