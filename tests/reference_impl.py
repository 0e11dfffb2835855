"""Plain references of the fast paths in ``controllers/``: for the tests only.

Each function here is written straight from the paper's equations, per agent where that is
clearest: slow and obviously correct. None calls the fast code it checks; they share only the
model, the graph, the gains and the parameters they are given, the one RK4 step
(:func:`controllers.sim.integrate.rk4_step`) and the flat state's layout (which entry is which).

The references, and the fast path each one checks:

- :func:`observer_rhs`: the observer's equations (3.4)-(3.5) themselves (checked against the
  matrix exponential in tests/test_observer.py), on which observer_step and flat_loop_rhs build;
- :func:`observer_step`: :meth:`controllers.observer.adaptive.Observer.step_inplace`;
- :func:`law_input`, :func:`agent_input`: :meth:`controllers.law.consensus.ConsensusLaw.__call__`;
- :func:`agent_input_views`: :meth:`controllers.law.consensus.ConsensusLaw.with_views`;
- :func:`cancellation`: :meth:`controllers.law.consensus.ConsensusLaw.cancellation`;
- :func:`dynamic_step_state`: :meth:`controllers.triggers.DynamicTrigger.step_state`;
- :func:`sampled_check`: :meth:`controllers.triggers.Trigger.check_inplace` (its quiet-instant
  path, bit for bit);
- :func:`packed_observer_step`: :meth:`controllers.observer.adaptive.Observer.step_inplace` term by
  term in Python floats (its evaluation, bit for bit);
- :func:`flat_loop_rhs`: :meth:`controllers.sim.flat_loop.FlatLoop.rhs`;
- :func:`simulate_switching_reference`: :func:`controllers.sim.events.simulate` under a switching
  schedule (plain RK4 on :func:`flat_loop_rhs`, one fixed-graph loop per interval);
- :func:`agent_input` on a directed graph: the law's sum over the followers agent i hears.

:func:`plain_loop` builds a sampled loop whose observer, law and trigger step are these
references (the small subclasses :class:`PlainObserver`, :class:`PlainLaw` and
:class:`PlainDynamicTrigger`), through the loop's own constructor: nothing is patched into a
live object.

Shapes: N agents, ``n1`` state, ``n2`` measurement, ``m`` disturbance size; times in seconds.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.law.consensus import ConsensusLaw
from controllers.model.leader import Leader
from controllers.model.system import LinearSystem
from controllers.observer.adaptive import Observer, ObserverGains, _product_terms
from controllers.portable import exp, exp_scalar
from controllers.sim.integrate import rk4_step
from controllers.sim.loop import SampledLoop
from controllers.triggers import DynamicTrigger, Trigger


# -- the observer --------------------------------------------------------------------------
def observer_rhs(system: LinearSystem, gains: ObserverGains, xhat: np.ndarray,
                 dhat: np.ndarray, Dhat: np.ndarray, y: np.ndarray,
                 u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time derivatives ``(xhat', dhat', Dhat')`` of the observers, (3.4)-(3.5) as printed
    (with the dot on the ``Dhat`` law, docs/paper.md, reading 1).

    Args:
        xhat: (N, n1), dhat: (N, m), Dhat: (N, m, m) the estimates.
        y: (N, n2) the measurements; u: (N, n1) the inputs.

    Returns:
        Arrays of the shapes of ``xhat``, ``dhat``, ``Dhat``.
    """
    ytil = y - xhat @ system.C.T - dhat @ system.E2.T
    dx = xhat @ system.A.T + u + dhat @ system.E1.T + np.einsum("iab,ib->ia", gains.G1, ytil)
    dd = np.einsum("iab,ib->ia", Dhat, dhat) + np.einsum("iab,ib->ia", gains.G2, ytil)
    dD = np.einsum("iab,ib->ia", gains.P, ytil)[:, :, None] * dhat[:, None, :]
    return dx, dd, dD


def observer_step(observer: Observer, y: np.ndarray, u: np.ndarray, dt: float,
                  substeps: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xhat, dhat, Dhat)`` after ``dt`` [s] with ``y (N, n2)`` and ``u (N, n1)`` held:
    ``substeps`` classical RK4 steps of :func:`observer_rhs` (new arrays; ``observer`` is
    not changed)."""
    h = dt / substeps

    def f(_t, state):
        return observer_rhs(observer.system, observer.gains, *state, y, u)

    state = (observer.xhat.copy(), observer.dhat.copy(), observer.Dhat.copy())
    for _ in range(substeps):
        state = rk4_step(f, 0.0, state, h)
    return state


def packed_observer_step(observer: Observer, y: np.ndarray, u: np.ndarray, dt: float,
                         substeps: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xhat, dhat, Dhat)`` after ``dt`` [s]: the packed RK4 of ``step_inplace`` written out
    in Python floats, one derivative entry and one agent at a time (new arrays; ``observer``
    is not changed).

    Every entry of ``s = [xhat, dhat, vec(Dhat)]``, the all-zero ones included, is the sum in
    order of its terms ``(coef * step) * E[a] * E[b]`` (``E = [stage state, y, u, 1]``, the
    term table of :func:`controllers.observer.adaptive._product_terms`, zero padding included); the
    stages are ``s``, ``s + k1``, ``s + k2``, ``s + k3`` with each ``k`` already times its step
    (h/2, h/2, h, h/6); the increment is ``((k1/3 + 2 k2/3) + k3/3) + k4``. The same
    IEEE operations as numpy's elementwise ones, so the same bits.
    """
    n, sysm = observer.n, observer.system
    n1, n2, m = sysm.n1, sysm.n2, sysm.m
    S = n1 + m + m * m
    a, b, coef = _product_terms(observer._MT, n1, n2, m, n)
    a, b, coef = a.tolist(), b.tolist(), coef.tolist()  # (R, S), (R, S), (R, S, N)
    rows = range(len(a))
    h = dt / substeps
    fixed = np.asarray(y, float).T.tolist() + np.asarray(u, float).T.tolist() + [[1.0] * n]

    def scaled_rhs(state, step):
        E = state + fixed
        return [[_sum_in_order([(coef[r][e][i] * step) * E[a[r][e]][i] * E[b[r][e]][i]
                                for r in rows]) for i in range(n)] for e in range(S)]

    def plus(x, k):
        return [[xi + ki for xi, ki in zip(xr, kr, strict=True)] for xr, kr in
                zip(x, k, strict=True)]

    s = observer._sT.tolist()
    for _ in range(substeps):
        k1 = scaled_rhs(s, 0.5 * h)
        k2 = scaled_rhs(plus(s, k1), 0.5 * h)
        k3 = scaled_rhs(plus(s, k2), h)
        k4 = scaled_rhs(plus(s, k3), h / 6)
        incr = [[((w1 * (1.0 / 3.0) + w2 * (2.0 / 3.0)) + w3 * (1.0 / 3.0)) + w4 * 1.0
                 for w1, w2, w3, w4 in zip(*rows4, strict=True)]
                for rows4 in zip(k1, k2, k3, k4, strict=True)]
        s = plus(s, incr)
    sT = np.array(s)
    return sT[:n1].T.copy(), sT[n1:n1 + m].T.copy(), sT[n1 + m:].T.reshape(n, m, m).copy()


def _sum_in_order(terms: list) -> float:
    acc = terms[0]
    for t in terms[1:]:
        acc = acc + t
    return acc


class PlainObserver(Observer):
    """An :class:`~controllers.observer.adaptive.Observer` stepped by :func:`observer_step`."""

    @classmethod
    def like(cls, observer: Observer) -> PlainObserver:
        """A plain observer with the model, gains and present estimates of ``observer``."""
        return cls(observer.system, observer.gains, observer.xhat, observer.dhat,
                   observer.Dhat)

    def step_inplace(self, y: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> None:
        """Advance all estimates by ``dt`` [s] (:func:`observer_step`)."""
        self.set_state(*observer_step(self, y, u, dt, substeps))


# -- the consensus law ---------------------------------------------------------------------
def cancellation(law: ConsensusLaw, dhat: np.ndarray) -> np.ndarray:
    """(N, n1) the term ``E1 dhat_i`` the law subtracts, each row capped at the law's
    ``compensation_limit`` in norm when it has one; ``dhat`` is (N, m)."""
    c = dhat @ law.system.E1.T
    if law.compensation_limit is not None:
        norm = np.linalg.norm(c, axis=1, keepdims=True)
        c = c * np.minimum(1.0, law.compensation_limit / np.maximum(norm, 1e-300))
    return c


def law_input(law: ConsensusLaw, t: float, held: np.ndarray, x0: np.ndarray,
              dhat: np.ndarray) -> np.ndarray:
    """(N, n1) the inputs (3.15) at ``t``, vectorised as the equation reads:
    ``k_i(t) [sum_j a_ij (h_j - h_i) + gamma_i (x0 - h_i)] - E1 dhat_i``.

    Args:
        held: (N, n1) the broadcast estimates; x0: (n1,) the leader; dhat: (N, m).
    """
    g = law.graph
    z = (g.adjacency @ held - g.adjacency.sum(axis=1)[:, None] * held
         + g.pinning[:, None] * (x0[None, :] - held))
    u = law.gains(t)[:, None] * z
    if law.compensate:
        u = u - cancellation(law, dhat)
    return u


def agent_input(law: ConsensusLaw, i: int, t: float, held: np.ndarray, x0: np.ndarray,
                dhat_i: np.ndarray) -> np.ndarray:
    """(n1,) agent i's input from what agent i may read: a loop over its neighbours.

    Args:
        held: (N, n1) the broadcast estimates (only the neighbours' and its own are read);
        x0: (n1,) the leader (read when pinned); dhat_i: (m,) its own disturbance estimate.
    """
    a = law.graph.adjacency[i]
    acc = np.zeros(held.shape[1])
    for j in range(law.graph.n):
        if a[j] != 0.0:
            acc += a[j] * (held[j] - held[i])
    acc += law.graph.pinning[i] * (x0 - held[i])
    u = law.gains(t)[i] * acc
    if law.compensate:
        c = law.system.E1 @ dhat_i
        if law.compensation_limit is not None:
            nrm = float(np.sqrt(np.sum(c * c)))
            if nrm > law.compensation_limit:
                c = c * (law.compensation_limit / nrm)
        u = u - c
    return u


class PlainLaw(ConsensusLaw):
    """A :class:`~controllers.law.consensus.ConsensusLaw` evaluated by :func:`law_input` (the
    ideal channel: every receiver holds the same values)."""

    @classmethod
    def like(cls, law: ConsensusLaw) -> PlainLaw:
        """A plain law of the same model, graph, gains and compensation as ``law`` (the same
        graph and gains objects, so a closed-loop hold made for ``law`` predicts it too)."""
        return cls(law.system, law.graph, law.gains, law.compensate, law.compensation_limit)

    def __call__(self, t: float, held: np.ndarray, x0: np.ndarray,
                 dhat: np.ndarray) -> np.ndarray:
        """(N, n1) the inputs at ``t`` [s] (:func:`law_input`)."""
        return law_input(self, t, held, x0, dhat)

    def with_views(self, t, own, views, x0, dhat):
        """Not referenced here: the plain loop is for the ideal channel."""
        raise NotImplementedError("the plain law covers the ideal channel only")


def agent_input_views(law: ConsensusLaw, i: int, t: float, own: np.ndarray, views: np.ndarray,
                      x0: np.ndarray, dhat_i: np.ndarray) -> np.ndarray:
    """(n1,) agent i's input when it holds its own copies ``views[i, j]`` (N, N, n1) of the
    followers it hears (``a_ij != 0``, a loop over them) and its own held value ``own[i]``."""
    a = law.graph.adjacency[i]
    acc = np.zeros(own.shape[1])
    for j in range(law.graph.n):
        if a[j] != 0.0:
            acc += a[j] * (views[i, j] - own[i])
    acc += law.graph.pinning[i] * (x0 - own[i])
    u = law.gains(t)[i] * acc
    if law.compensate:
        u = u - cancellation(law, dhat_i[None, :])[0]
    return u


class PerAgentLaw(ConsensusLaw):
    """A :class:`~controllers.law.consensus.ConsensusLaw` evaluated one agent at a time
    (:func:`agent_input`, :func:`agent_input_views`): each agent sums over the followers it
    hears, which on a directed graph differ from those that hear it."""

    @classmethod
    def like(cls, law: ConsensusLaw) -> PerAgentLaw:
        return cls(law.system, law.graph, law.gains, law.compensate, law.compensation_limit)

    def __call__(self, t, held, x0, dhat):
        return np.array([agent_input(self, i, t, held, x0, dhat[i])
                         for i in range(self.graph.n)])

    def with_views(self, t, own, views, x0, dhat):
        return np.array([agent_input_views(self, i, t, own, views, x0, dhat[i])
                         for i in range(self.graph.n)])


# -- the dynamic trigger -------------------------------------------------------------------
def dynamic_step_state(trigger: DynamicTrigger, t: float, dt: float, state: np.ndarray,
                       eps_sq: np.ndarray) -> np.ndarray:
    """(N, 1) ``eta`` at ``t + dt`` by the exact solution of (3.17) with ``eps_sq (N,)`` held:
    ``eta(t+dt) = e^{-xi dt} eta + r1 eps_sq (1 - e^{-xi dt}) / xi + r2 psi``, with ``psi``
    the integral of ``e^{-xi (dt - s)} e^{-alpha (t + s)}`` over [0, dt] (``dt e^{-xi dt}
    e^{-alpha t}`` in the limit ``xi = alpha``); ``state`` is (N, 1)."""
    xi, a = trigger.xi, trigger.alpha
    # the portable exp (controllers/portable.py, checked against a 60-digit reference in
    # tests/test_portable.py): libm's and numpy's exp give other last bits on other CPUs
    # (AVX-512 among them), so a bitwise reference must not call them
    decay = exp(-xi * dt)
    diff = xi - a
    with np.errstate(divide="ignore", invalid="ignore"):
        psi0 = np.where(np.abs(diff) > 1e-12,
                        (exp_scalar(-a * dt) - decay) / np.where(np.abs(diff) > 1e-12, diff, 1.0),
                        dt * decay)
    phi = (1.0 - decay) / xi
    psi = psi0 * exp_scalar(-a * t)
    eta = decay * state[:, 0] + phi * trigger.r1 * eps_sq + trigger.r2 * psi
    return eta[:, None]


def sampled_check(trigger: Trigger, t: float, eps_sq: np.ndarray, z_sq: np.ndarray, dt: float,
                  force: np.ndarray | None = None) -> np.ndarray:
    """(N,) who broadcasts at ``t`` under ``trigger``'s sampled rule, every step taken in full
    as :meth:`controllers.triggers.Trigger.check_inplace` describes it (no quiet-instant
    shortcut); changes ``trigger`` as that method does. The dynamic rule's margin is written
    here from (3.16) at a float ``t`` (``exp(-alpha t)`` by the portable exp, as the sampled
    rule uses); the others use their own :meth:`rule_margin`; the state steps by the
    trigger's :meth:`step_state`."""
    tr = trigger
    if tr.continuous:
        fire = np.full(tr.n, t > 0)
    else:
        since = t - tr.last
        if isinstance(tr, DynamicTrigger):
            g = (tr.xi * tr.state[:, 0] - tr.r3 * exp_scalar(-tr.alpha * t)
                 - tr.r4 * eps_sq)
        else:
            g = tr.rule_margin(t, tr.state, eps_sq, z_sq, since)
        if tr.dwell:
            gate = tr.dwell - since - 1e-9 * max(1.0, tr.dwell)
            fire = np.maximum(g, gate) <= 0.0
            shut = gate > 0
            if t > 0:
                tr.dwell_delayed += fire & tr._asked & ~shut
            tr._asked = shut & (tr._asked | (g <= 0.0))
        else:
            fire = g <= 0.0
        if force is not None:
            fire |= force
        if t <= 0:
            fire[:] = False
    if tr.dwell:
        tr._asked &= ~fire
        tr._asked_any = bool(tr._asked.any())
    tr.fired += fire
    if fire.any():
        tr.last = np.where(fire, t, tr.last)
        eps_sq = np.where(fire, 0.0, eps_sq)
    tr.state = tr.step_state(t, dt, tr.state, eps_sq)
    return fire


class PlainDynamicTrigger(DynamicTrigger):
    """A :class:`~controllers.triggers.DynamicTrigger` whose state steps by
    :func:`dynamic_step_state` (no cached factors)."""

    def step_state(self, t, dt, state, eps_sq):
        """(N, 1) ``eta`` at ``t + dt`` (:func:`dynamic_step_state`)."""
        return dynamic_step_state(self, t, dt, state, eps_sq)


def plain_trigger(trigger: Trigger) -> Trigger:
    """A fresh trigger with the parameters of ``trigger``: a :class:`PlainDynamicTrigger` for
    the dynamic rule (the only one whose state has a fast step), a copy otherwise."""
    params = {f.name: getattr(trigger, f.name) for f in dataclasses.fields(trigger) if f.init}
    if isinstance(trigger, DynamicTrigger):
        return PlainDynamicTrigger(**params)
    return type(trigger)(**params)


# -- the sampled loop on the references -------------------------------------------------------
def plain_loop(loop: SampledLoop, per_agent: bool = False) -> SampledLoop:
    """A new sampled loop like ``loop`` (not yet stepped) whose observer, law and trigger step
    are the plain references; it drives ``loop``'s plant (so step one of the two only), with
    its own leader, and the same period, substeps, hold and channel. ``per_agent``: the law is
    :class:`PerAgentLaw` (one agent at a time, also over a lossy channel's copies), else
    :class:`PlainLaw`."""
    if loop.k:
        raise ValueError("plain_loop needs a loop that has not been stepped")
    leader = Leader(loop.leader.A, loop.leader.x0_init)
    law = (PerAgentLaw if per_agent else PlainLaw).like(loop.law)
    return SampledLoop(loop.plant, PlainObserver.like(loop.observer),
                       plain_trigger(loop.trigger), law, leader,
                       loop.ctrl_dt, loop.observer_substeps, hold=loop.network.hold,
                       channel=loop.network.channel_config)


# -- the linear plant's continuous loop on its flat state ------------------------------------
def _held_values(flat, y: np.ndarray) -> np.ndarray:
    """(N, n1) what the neighbours hold in the flat state ``y``: the live estimates under
    continuous communication, the held values ``h`` when they are state, else the constants
    of the zero-order hold."""
    if flat.continuous:
        return flat.layout.view(y, "xhat")
    return flat.layout.view(y, "h") if flat.moves else flat.held


def _trigger_state_rhs(trigger: Trigger, t: float, state: np.ndarray,
                       eps_sq: np.ndarray) -> np.ndarray:
    """(N, n_state) the trigger's internal dynamics: (3.17) for the dynamic rule,
    ``eta' = -xi eta + r1 eps_sq + r2 exp(-alpha t)`` (the other rules carry no state)."""
    assert isinstance(trigger, DynamicTrigger), trigger.name
    eta = state[:, 0]
    return (-trigger.xi * eta + trigger.r1 * eps_sq
            + trigger.r2 * math.exp(-trigger.alpha * t))[:, None]


def flat_loop_rhs(flat, t: float, y: np.ndarray) -> np.ndarray:
    """The right-hand side of the continuous loop ``flat`` (a
    :class:`controllers.sim.flat_loop.FlatLoop`) at ``(t, y)``, written from the model: the true
    followers ``x' = A x + u + E1 d``, the leader ``x0' = A x0``, the exosystems
    ``d_i' = D_i d_i``, the observers (:func:`observer_rhs` on ``y_i = C x_i + E2 d_i``), the
    trigger states, and under the model and closed holds ``h' = A h (+ k q (r - h))``,
    ``r' = A r``. ``y`` is (flat.layout.size,); returns the same shape."""
    lp, s, part = flat.loop, flat.loop.system, flat.layout.view
    x, x0, d = part(y, "x"), part(y, "x0"), part(y, "d")
    xhat, dhat, Dhat = part(y, "xhat"), part(y, "dhat"), part(y, "Dhat")
    held = _held_values(flat, y)
    u = law_input(flat.law, t, held, x0, dhat)
    meas = x @ s.C.T + d @ s.E2.T
    dxh, ddh, dDh = observer_rhs(s, lp.observer, xhat, dhat, Dhat, meas, u)
    eps = xhat - held
    out = np.empty_like(y)
    sl = flat.layout.slices
    out[sl["x"][0]] = (x @ s.A.T + u + d @ s.E1.T).ravel()
    out[sl["x0"][0]] = s.A @ x0
    out[sl["d"][0]] = np.array([lp.D[i] @ d[i] for i in range(lp.n)]).ravel()
    out[sl["xhat"][0]] = dxh.ravel()
    out[sl["dhat"][0]] = ddh.ravel()
    out[sl["Dhat"][0]] = dDh.ravel()
    if flat.trigger.n_state:
        st = part(y, "s")
        out[sl["s"][0]] = _trigger_state_rhs(flat.trigger, t, st, np.sum(eps * eps, 1)).ravel()
    if flat.moves:
        out[sl["h"][0]] = (held @ s.A.T).ravel()
    if flat.closes:
        r = part(y, "r")
        q = lp.graph.adjacency.sum(axis=1) + lp.graph.pinning
        kq = lp.coupling(t) * q
        out[sl["h"][0]] += (kq[:, None] * (r - held)).ravel()
        out[sl["r"][0]] = (r @ s.A.T).ravel()
    return out


# -- a graph that changes (controllers.network.switching, controllers.graphs.topology) -----
def weighted_agent_input(law: ConsensusLaw, i: int, t: float, own: np.ndarray,
                         views: np.ndarray, x0: np.ndarray, dhat_i: np.ndarray,
                         weights: np.ndarray, pins: np.ndarray) -> np.ndarray:
    """(n1,) agent i's input on the graph in force: a loop over the senders it hears now
    (``weights[i, j] > 0``), each read from i's own copy ``views[i, j]``."""
    acc = np.zeros(own.shape[1])
    for j in range(weights.shape[0]):
        if weights[i, j] != 0.0:
            acc += weights[i, j] * (views[i, j] - own[i])
    acc += pins[i] * (x0 - own[i])
    u = law.gains(t)[i] * acc
    if law.compensate:
        u = u - law.system.E1 @ dhat_i
    return u


def reachable_plain(hears: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    """(N,) bool: who the leader reaches, by a per-node search (i hears j: j -> i)."""
    n = len(pinned)
    reached = [bool(p) for p in pinned]
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if not reached[i] and any(hears[i, j] and reached[j] for j in range(n)):
                reached[i] = changed = True
    return np.array(reached)
# -- the continuous loop under a switching schedule -------------------------------------------
def _plain_broadcast(flat, y: np.ndarray, fire: np.ndarray) -> np.ndarray:
    """Agents ``fire (N,)`` publish their estimates: under the zero-order hold the constants
    ``flat.held`` change, under the model hold the held values ``h`` in the state are reset."""
    xhat = flat.layout.view(y, "xhat")
    if flat.moves:
        y = y.copy()
        flat.layout.view(y, "h")[fire] = xhat[fire]
        return y
    flat.set_held(np.where(fire[:, None], xhat, flat.held))
    return y


def simulate_switching_reference(loop, trigger: Trigger, t_end: float, h: float = 1e-4,
                                 dt_out: float = 1e-3):
    """Plain reference of :func:`controllers.sim.events.simulate` under ``loop.schedule``:
    fixed-step classical RK4 on :func:`flat_loop_rhs`, each graph's interval run as a loop of
    its own on that fixed graph (``loop`` with the graph and no schedule), from the state and
    the held values the previous interval ended in. Steps of ``h`` land on every switch time
    (each a multiple of ``h``); at a switch every agent whose margin under the new graph is
    not positive broadcasts. An event inside a step is located by bisection to 1e-12 s.

    Returns ``(t (K,), states (K, size), events)``: the flat state on the ``dt_out`` grid
    (the state after the switches and broadcasts at a grid time) and each agent's broadcast
    times (the first 0). Zero-order and model holds only (as the schedule allows).
    """
    from controllers.sim.flat_loop import FlatLoop

    sch = loop.schedule
    per = int(round(dt_out / h))
    nsteps = int(round(t_end / h))
    switch_steps = {}
    for k, ts in enumerate(sch.times[1:], start=1):
        step = int(round(ts / h))
        if abs(step * h - ts) > 1e-12:
            raise ValueError(f"switch time {ts} is not a multiple of h = {h}")
        if ts < t_end:
            switch_steps[step] = k

    def segment(k, held):
        flat = FlatLoop(dataclasses.replace(loop, graph=sch.graphs[k], schedule=None), trigger)
        flat.set_held(held)
        return flat

    flat = segment(0, loop.xhat_init.copy())
    y = flat.initial()
    last = np.zeros(loop.n)
    events = [[0.0] for _ in range(loop.n)]
    ts_out, ys_out = [0.0], [y.copy()]

    def rhs(t, state):
        return flat_loop_rhs(flat, t, state)

    def margins(t, state):
        return flat.margins(t, state, last)

    for k in range(nsteps):
        if k in switch_steps:  # the next graph from t = k h on
            flat = segment(switch_steps[k], flat.held)
            t = k * h
            fire = margins(t, y) <= 0.0
            if fire.any():
                y = _plain_broadcast(flat, y, fire)
                last = np.where(fire, t, last)
                for i in np.flatnonzero(fire):
                    events[i].append(t)
            if k % per == 0:
                ys_out[-1] = y.copy()  # the grid time at the switch: after it
        t0, t1 = k * h, (k + 1) * h
        ta, ya = t0, y
        while True:
            yb = rk4_step(rhs, ta, ya, t1 - ta)
            if not np.any(margins(t1, yb) <= 0.0):
                break
            lo, hi = ta, t1
            while hi - lo > 1e-12:
                mid = 0.5 * (lo + hi)
                if np.any(margins(mid, rk4_step(rhs, ta, ya, mid - ta)) <= 0.0):
                    hi = mid
                else:
                    lo = mid
            ya = rk4_step(rhs, ta, ya, hi - ta)
            fire = margins(hi, ya) <= 0.0
            ya = _plain_broadcast(flat, ya, fire)
            last = np.where(fire, hi, last)
            for i in np.flatnonzero(fire):
                events[i].append(hi)
            ta = hi
        y = yb
        if (k + 1) % per == 0:
            ts_out.append(t1)
            ys_out.append(y.copy())
    return np.array(ts_out), np.array(ys_out), [np.array(e) for e in events]


def friction_map(terrain, xy: np.ndarray) -> np.ndarray:
    """(K,) the ground's friction at the points ``xy`` (K, 2) [m], plainly: the base friction,
    overwritten by every patch (in the file's order) whose :meth:`Patch.contains` holds."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    mu = np.full(len(xy), terrain.config.base_friction)
    for p in terrain.config.patches:
        mu[p.contains(xy)] = p.friction
    return mu
