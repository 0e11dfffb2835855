"""The dynamic rule's fast twin: the sampled check of
:class:`controllers.triggers.dynamic.DynamicTrigger` in one compiled call
(:func:`dynamic_check`) and, with compiled kernels off, its quiet instant in Python floats for
a small team. Both must equal the plain :meth:`controllers.triggers.base.Trigger.check_inplace`
of a :class:`DynamicTrigger` bit for bit (tests/test_triggers.py).
"""

from __future__ import annotations

import numpy as np

from controllers import kernels
from controllers.triggers.dynamic import DynamicTrigger

#: The largest team whose quiet instant is stepped in Python floats.
SMALL_RULE = 16
_F64 = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)
_NO_FORCE = np.zeros(0, dtype=bool)  # no heartbeat, for the kernel (a length-0 mask)


@kernels.twin_of(DynamicTrigger, attrs=("_kernel",))
class FastDynamicTrigger(DynamicTrigger):
    """:class:`DynamicTrigger` with its sampled check compiled (the same bits)."""

    def _attach(self) -> None:
        self._kernel = kernels.compiled(dynamic_check)  # None when compiled kernels are off

    def check_inplace(self, t, eps_sq, z_sq, dt, force=None):
        if self._kernel is not None:
            fire = self._compiled_check(t, eps_sq, dt, force)
            if fire is not None:
                return fire
        return super().check_inplace(t, eps_sq, z_sq, dt, force)

    def _compiled_check(self, t, eps_sq, dt, force) -> np.ndarray | None:
        """:meth:`Trigger.check_inplace` in one call of the compiled :func:`dynamic_check`, for
        a float ``t`` (the portable ``exp(-alpha t)``, :meth:`_exp_at`), float arrays of the
        team's shapes and a rule whose margin, step and quiet instant are this class's; None
        otherwise (the numpy path decides then). The same bits as the numpy path: the
        returned (N,) mask, a new (N, 1) ``state``, ``last`` (a new array when someone
        broadcast), ``fired``, ``dwell_delayed`` and ``_asked`` (in place) and ``_asked_any``.
        """
        n = self.n
        if not (isinstance(t, float) and type(eps_sq) is np.ndarray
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
        flags = self._kernel(t, ex, float(self.r3 * ex), float(self.r2), float(self.r4),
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

    def _quiet_instant(self, t, eps_sq, z_sq, dt) -> np.ndarray | None:
        """:meth:`Trigger._quiet_instant` in Python floats for up to :data:`SMALL_RULE`
        agents at a sampling instant: the margin ``xi_i eta_i - r3 exp(-alpha t) - r4 eps_i``
        and the step of :meth:`step_state`, the same operations in the same order, so the same
        bits ."""
        if self.n > SMALL_RULE or not isinstance(t, float):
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


