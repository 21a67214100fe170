"""The digital link between any controller and the actuators: the commanded torque sampled
every period T, delayed by k whole samples, optionally rate-limited, and held (a zero-order
hold after a pure delay), as a real arm's control loop applies it:

    at t_j = j T:  w_j = u(t_{j-k})                                   (delay line)
                   h_j = h_{j-1} + clip(w_j - h_{j-1}, -r T, r T)     (libfranka's limitRate; r = inf: h_j = w_j)
    between:       tau_cmd(t) = h_j  for t in [t_j, t_{j+1})

The first sample fills the delay line and the held torque (the arm starts as if that command
had been held before t = 0). State: [started, the k delayed samples] and h; no feedthrough.

It also keeps the reflexes' account (rates()): per joint the largest rate of the command,
|u_j - u_{j-1}| / T, and of what it sends, |h_j - h_{j-1}| / T, and the first t_j at which a
sent rate exceeded reflex_rate (libfranka's kMaxTorqueRate, 1000 N m/s over its 1 ms: the
condition whose breach a Panda reports as controller_torque_discontinuity; docs/arms.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import BasicVector, LeafSystem


REFLEX_RTOL = 1e-9  # a rate limited to exactly the reflex's rate is not above it (round-off)


def reflex_limit(reflex_rate: float) -> float:
    """The rate above which the reflex fires (N m/s; 0: none): the rule's one home, for the link's
    sample and for runs without a link (experiment.reflex_extras)."""
    return reflex_rate * (1 + REFLEX_RTOL) if reflex_rate > 0 else 0.0


class TorqueSampler(LeafSystem):
    def __init__(self, *, period: float, delay_samples: int, rate_limit=None, size: int = 3,
                 reflex_rate: float = 0.0):
        super().__init__()
        if not period > 0:
            raise ValueError(f"the torque sampler's period must be > 0 s, got {period!r}")
        self._T, self._k, self._n = float(period), int(delay_samples), int(size)
        self._step, self._limited = largest_change(rate_limit, size, self._T)
        self._in = self.DeclareVectorInputPort("torque_in", size)
        # [started, the k delayed samples] and the held torque h, a group of its own: the
        # output is a state output port (no Python call to read it)
        self._line = self.DeclareDiscreteState(BasicVector(np.zeros(1 + self._k * size)))
        self._held = self.DeclareDiscreteState(BasicVector(np.zeros(size)))
        # [u_{j-1} (n), max command rate (n), max sent rate (n), the reflex's t (-1: none)]
        self._reflex_rate = float(reflex_rate)
        self._account = self.DeclareDiscreteState(BasicVector(np.concatenate([np.zeros(3 * size), [-1.0]])))
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, 0.0, self._update)
        self.DeclareStateOutputPort("torque_out", self._held)

    def _update(self, context, discrete_state):
        sample(self._in.Eval(context), discrete_state.get_mutable_value(self._line),  # Drake copies the
               discrete_state.get_mutable_value(self._held),  # current values in
               discrete_state.get_mutable_value(self._account), self._k, self._step, self._limited, self._T,
               reflex_limit(self._reflex_rate), context.get_time())

    def rates(self, context) -> dict:
        """The reflexes' account so far: command_rate and sent_rate (per joint, N m/s, the
        largest over one sample) and reflex_time (s; None: no sent rate above reflex_rate)."""
        return account_rates(context.get_discrete_state(self._account).value(), self._n, self._reflex_rate)


class LinkSample:
    """The link's sample without a diagram and without delay (k = 0), for a loop that picks
    each period's command itself: the simulated robot, whose transport supplies the delay.
    Called once per period with the command, it returns the torque held over that period
    (the rate limit applied) and keeps the reflexes' account (rates(), as TorqueSampler's). Held
    on the station's input, the torque reaches a discrete plant at the step it is sent."""

    def __init__(self, *, period: float, size: int, rate_limit=None, reflex_rate: float = 0.0):
        self._T, self._n, self._reflex_rate = float(period), int(size), float(reflex_rate)
        self._step, self._limited = largest_change(rate_limit, size, self._T)
        self._line, self._held = np.zeros(1), np.zeros(size)
        self._account = np.concatenate([np.zeros(3 * size), [-1.0]])

    def __call__(self, u, t: float) -> np.ndarray:
        sample(np.ascontiguousarray(u, dtype=float), self._line, self._held, self._account, 0, self._step,
               self._limited, self._T, reflex_limit(self._reflex_rate), float(t))
        return self._held.copy()

    def rates(self) -> dict:
        return account_rates(self._account, self._n, self._reflex_rate)


def largest_change(rate_limit, size: int, period: float) -> tuple[np.ndarray, bool]:
    """The largest change per sample (N m; inf without a limit) and whether any joint has one."""
    limit = np.full(size, np.inf) if rate_limit is None else np.asarray(rate_limit, dtype=float)
    return limit * period, bool(np.any(np.isfinite(limit)))


def account_rates(account, n: int, reflex_rate: float) -> dict:
    """The reflexes' account as rates() reports it (its layout: TorqueSampler's state)."""
    return {"command_rate": account[n:2 * n].copy(), "sent_rate": account[2 * n:3 * n].copy(),
            "reflex_time": None if account[-1] < 0 else float(account[-1]), "reflex_rate": reflex_rate}


@njit(cache=True)
def sample(u, line, held, account, k, step, limited, T, reflex, t):
    """One sample of the link (the module's equations), in place on its state: the delay line,
    the held torque and the reflexes' account; reflex > 0: the rate above which it fires."""
    n = u.shape[0]
    if line[0] == 0.0:  # the first sample: the delay line and the hold start full
        line[0] = 1.0
        for j in range(k):
            line[1 + j * n:1 + (j + 1) * n] = u
        held[:] = u
        account[:n] = u
        return
    target = line[1:1 + n].copy() if k else u.copy()
    if k:
        line[1:1 + (k - 1) * n] = line[1 + n:].copy()
        line[1 + (k - 1) * n:] = u
    fired = False
    for i in range(n):
        sent = held[i] + min(max(target[i] - held[i], -step[i]), step[i]) if limited else target[i]
        rate = abs(sent - held[i]) / T
        account[n + i] = max(account[n + i], abs(u[i] - account[i]) / T)
        account[2 * n + i] = max(account[2 * n + i], rate)
        account[i] = u[i]
        fired = fired or (reflex > 0.0 and rate > reflex)
        held[i] = sent
    if fired and account[-1] < 0.0:
        account[-1] = t
