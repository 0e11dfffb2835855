"""An imperfect radio between the followers: packet loss, delay and a radio that fails.

The paper assumes every broadcast reaches every neighbour at once. :class:`ChannelConfig`
describes what a shared radio does instead, per directed link ``j -> i`` (sender j, receiver
i), with every draw from one seeded generator, in a fixed order, so a run is reproducible
from its seed:

* **loss**: each copy of a broadcast is lost independently per receiver with probability
  ``loss`` (``burst = 1``), or in bursts: a two-state Gilbert-Elliott channel per link whose
  bad state loses every packet and whose good state loses none, with stationary loss rate
  ``loss`` and mean burst length ``burst`` packets (``P(bad -> good) = 1 / burst``,
  ``P(good -> bad) = loss / (burst (1 - loss))``). The sender does not learn who missed it.
* **delay**: a copy arrives ``delay + U(0, jitter)`` seconds after it was sent; copies on
  one link never overtake each other (an arrival is never earlier than the previous one on
  that link). A copy is used only once it has arrived (in the sampled loop: from the first
  control instant at or after its arrival).
* **failure**: the radio of follower ``fail_robot`` stops transmitting at ``fail_time``: its
  broadcasts after that are not sent (not counted as sent, nobody hears them); it still
  receives, and keeps driving on its own observer and what it hears.

Messages carry their send time, so under the model hold a receiver propagates a late copy
from the instant it was sent (:mod:`controllers.network.holds`).

A sender never learns who missed its broadcast, so after a lost copy its trigger's ``eps_i``
(measured against what it sent) understates what that neighbour's stale copy is off by, until
its next event. ``heartbeat`` bounds that: a follower silent for ``heartbeat`` seconds
broadcasts anyway (off by default; the sampled loop applies it, :mod:`controllers.sim.loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import BadValue


@dataclass(frozen=True)
class ChannelConfig:
    """Loss, delay and failure of the followers' radio (all off by default: the paper's).

    Attributes:
        loss: probability in [0, 1) that a copy of a broadcast is lost on a link.
        burst: mean length of a run of lost copies [packets], >= 1; 1 = independent losses.
        delay: fixed delay of every copy [s], >= 0.
        jitter: bound of the extra uniform random delay [s], >= 0.
        fail_robot: index of the follower whose radio fails, or None.
        fail_time: when it fails [s], >= 0 (needed with ``fail_robot``).
        seed: seed of the loss and delay draws (a whole number >= 0).
        heartbeat: longest silence of a follower [s], > 0: one silent that long broadcasts
            at the next control instant whatever its trigger says; None = no heartbeat.
    """

    loss: float = 0.0
    burst: float = 1.0
    delay: float = 0.0
    jitter: float = 0.0
    fail_robot: int | None = None
    fail_time: float | None = None
    seed: int = 0
    heartbeat: float | None = None

    def __post_init__(self):
        def num(name, ok, valid):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or not ok(v):
                raise BadValue(f"[network] {name} must be {valid}, got {v!r}")
            object.__setattr__(self, name, float(v))

        num("loss", lambda v: 0 <= v < 1, "a probability in [0, 1)")
        num("burst", lambda v: v >= 1, "a mean burst length >= 1 packet")
        num("delay", lambda v: v >= 0, "a delay >= 0 s")
        num("jitter", lambda v: v >= 0, "a delay bound >= 0 s")
        if self.burst > 1 and self.loss > self.burst / (self.burst + 1):
            raise BadValue(
                f"[network] loss = {self.loss:g} with burst = {self.burst:g} is impossible for "
                f"a Gilbert-Elliott channel: loss must be <= burst / (burst + 1) = "
                f"{self.burst / (self.burst + 1):.3g}")
        if (self.fail_robot is None) != (self.fail_time is None):
            raise BadValue("[network] fail_robot and fail_time go together: give both or "
                              "neither")
        if self.fail_robot is not None:
            if isinstance(self.fail_robot, bool) or not isinstance(self.fail_robot, int) \
                    or self.fail_robot < 0:
                raise BadValue(f"[network] fail_robot must be a follower index >= 0, got "
                                  f"{self.fail_robot!r}")
            num("fail_time", lambda v: v >= 0, "a time >= 0 s")
        if self.heartbeat is not None:
            num("heartbeat", lambda v: v > 0, "a longest silence > 0 s (or absent: none)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise BadValue(f"[network] seed must be a whole number >= 0, got {self.seed!r}")

    def check_team(self, n: int) -> None:
        """Refuse a failing robot outside a team of ``n`` followers."""
        if self.fail_robot is not None and self.fail_robot >= n:
            raise BadValue(f"[network] fail_robot = {self.fail_robot} is outside the team "
                              f"0..{n - 1}")

    @property
    def ideal(self) -> bool:
        """No loss, no delay, no failure: every broadcast reaches every neighbour at once."""
        return (self.loss == 0 and self.delay == 0 and self.jitter == 0
                and self.fail_robot is None)


class Channel:
    """The per-link draws of a :class:`ChannelConfig` for N followers."""

    def __init__(self, config: ChannelConfig, n: int):
        config.check_team(n)
        self.config = config
        self.n = n
        self._rng = np.random.default_rng(config.seed)
        self._bad = np.zeros((n, n), dtype=bool)  # Gilbert-Elliott state per link [rx, tx]
        self._last_arrival = np.full((n, n), -np.inf)  # per link [rx, tx]
        c = config
        self._p_bg = 1.0 / c.burst
        self._p_gb = c.loss / (c.burst * (1.0 - c.loss)) if c.burst > 1 else 0.0

    def transmits(self, sender: int, t: float) -> bool:
        """Whether ``sender``'s radio still works at ``t`` [s]."""
        c = self.config
        return not (c.fail_robot == sender and t >= c.fail_time)

    def deliveries(self, sender: int, receivers: np.ndarray, t: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Which copies of ``sender``'s broadcast at ``t`` arrive, and when.

        Args:
            receivers: (R,) the sender's neighbours, ascending.
        Returns:
            (R,) bool delivered, (R,) arrival times [s] (meaningful where delivered).
        """
        c, rng = self.config, self._rng
        r = len(receivers)
        if c.loss == 0:
            ok = np.ones(r, dtype=bool)
        elif c.burst == 1:
            ok = rng.random(r) >= c.loss
        else:
            u = rng.random(r)
            bad = self._bad[receivers, sender]
            bad = np.where(bad, u >= self._p_bg, u < self._p_gb)  # one Markov step per packet
            self._bad[receivers, sender] = bad
            ok = ~bad
        arrival = np.full(r, t + c.delay)
        if c.jitter > 0:
            arrival += c.jitter * rng.random(r)
        # copies on one link never overtake each other
        last = self._last_arrival[receivers, sender]
        arrival = np.where(ok, np.maximum(arrival, last), arrival)
        self._last_arrival[receivers, sender] = np.where(ok, arrival, last)
        return ok, arrival
