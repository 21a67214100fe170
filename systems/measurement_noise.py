"""Sensor noise of the paper's white-noise runs (docs/model.md §5), sampled and held.

Every `sample_period` (2.5 ms): each joint angle is quantised to whole encoder pulses
(6.136e-6 rad) plus a white error of whole pulses, uniform in [-angle_error_pulses,
+angle_error_pulses]; the velocity is the first-order filtered ("dirty") derivative of
the sampled angle, v(s) = s / (tau s + 1) q(s), discretized by backward Euler,

    v_k = tau / (tau + T) v_{k-1} + (q_k - q_{k-1}) / (tau + T),

which follows a ramp exactly once its transient (time constant tau) has died out; the
force gets zero-mean Gaussian noise of standard deviation max(rel |f_i|, floor) per axis.
Sample k's noise is row k % 256 of a table drawn at once from a generator seeded by
(seed, k // 256): it depends only on the scenario's seed and the sample instant, so the same
seed gives bit-identical logs, and one generator serves 256 samples (a sample costs a few
microseconds of Python, docs/speed.md).
Outputs have the names and shapes of the ideal measurements and change only at samples.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from bounded_force.settings import NoiseConfig

BLOCK = 256  # samples whose noise is drawn at once, from one generator (module docstring)


class GaussianDraws:
    """Standard normal draws of `size` per sample k, row k % BLOCK of a table drawn at once from
    the generator seeded by (seed, k // BLOCK, stream): the seed and the instant alone set them
    (a sensor's own stream: 2 the F/T sensor's, 3 the joint torques')."""

    def __init__(self, seed: int, stream: int, size: int):
        self.seed, self.stream, self.size = int(seed), int(stream), int(size)
        self._block, self._table = -1, None

    def at(self, k: int) -> np.ndarray:
        block, row = divmod(k, BLOCK)
        if block != self._block:
            self._block = block
            self._table = np.random.default_rng([self.seed, block, self.stream]).standard_normal((BLOCK, self.size))
        return self._table[row]


class MeasurementNoise(LeafSystem):
    """Inputs "state" (q, qdot) and "contact_force"; outputs "state_measured" (q, v)
    and "force_measured", held between samples (no direct feedthrough): state output ports,
    so reading them costs no Python call."""

    def __init__(self, config: NoiseConfig, num_joints: int = 3):
        super().__init__()
        self.config = c = config.validate()
        self._n = n = int(num_joints)
        self._T = c.sample_period
        self._pulse = c.encoder_pulse
        tau = c.derivative_time_constant
        self._a, self._b = tau / (tau + self._T), 1.0 / (tau + self._T)
        self._state_in = self.DeclareVectorInputPort("state", 2 * n)
        self._force_in = self.DeclareVectorInputPort("contact_force", 3)
        self._measured = self.DeclareDiscreteState(2 * n)  # [q sampled, v dirty derivative]
        self._force = self.DeclareDiscreteState(3)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self._T_f = c.force_sample_period
        self._together = self._T_f == self._T
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, 0.0, self._sample)
        if not self._together:
            self.DeclarePeriodicDiscreteUpdateEvent(self._T_f, 0.0, self._sample_force)
        self.DeclareStateOutputPort("state_measured", self._measured)
        self.DeclareStateOutputPort("force_measured", self._force)
        # sample k's draws (module docstring): the table of the block last used, per channel
        self._block = self._own_block = None
        self._pulses = self._force_draws = self._own_force_draws = None

    def _draws(self, k: int):
        """Sample k's angle pulses and force draws: row k % BLOCK of its block's table, drawn at
        once from the generator seeded by (seed, k // BLOCK)."""
        block, row = divmod(k, BLOCK)
        if self._block != block:  # one block kept: samples come in order (memory stays constant)
            c, n = self.config, self._n
            rng = np.random.default_rng([c.seed, block])
            self._pulses = (rng.integers(-c.angle_error_pulses, c.angle_error_pulses + 1, (BLOCK, n)).astype(float)
                            if c.angle_error_pulses else np.zeros((BLOCK, n)))
            self._force_draws = self._force_draw(rng, BLOCK) if self._together else np.zeros((BLOCK, 3))
            self._block = block
        return self._pulses[row], self._force_draws[row]

    def _own_force_draw(self, k: int):
        """The force's draw at its own sample k (its block's generator seeded by (seed, k // BLOCK, 1))."""
        block, row = divmod(k, BLOCK)
        if self._own_block != block:
            self._own_force_draws = self._force_draw(np.random.default_rng([self.config.seed, block, 1]), BLOCK)
            self._own_block = block
        return self._own_force_draws[row]

    def _force_draw(self, rng, rows: int):
        if self.config.force_distribution == "uniform":
            return rng.uniform(-1.0, 1.0, (rows, 3))
        return rng.standard_normal((rows, 3))

    def _angles(self, context, pulses):
        q = self._state_in.Eval(context)[:self._n]
        return (np.rint(q / self._pulse) + pulses) * self._pulse

    def _noisy_force(self, context, draw):
        c = self.config
        f = self._force_in.Eval(context)
        return f + np.maximum(c.force_relative_std * np.abs(f), c.force_std_floor) * draw

    def _force_at(self, context, force_draw):
        if self._together:
            return self._noisy_force(context, force_draw)
        return self._noisy_force(context, self._own_force_draw(int(round(context.get_time() / self._T_f))))

    def _initialize(self, context, discrete_state):
        pulses, force_draw = self._draws(int(round(context.get_time() / self._T)))
        q = self._angles(context, pulses)
        discrete_state.get_mutable_vector(self._measured).SetFromVector(np.concatenate([q, np.zeros(self._n)]))
        discrete_state.get_mutable_vector(self._force).SetFromVector(self._force_at(context, force_draw))

    def _sample(self, context, discrete_state):
        n = self._n
        pulses, force_draw = self._draws(int(round(context.get_time() / self._T)))
        measured = discrete_state.get_mutable_value(self._measured)  # holds sample k-1 (Drake copies it in)
        q = self._angles(context, pulses)
        measured[n:] = self._a * measured[n:] + self._b * (q - measured[:n])  # dirty derivative
        measured[:n] = q
        if self._together:
            discrete_state.get_mutable_value(self._force)[:] = self._noisy_force(context, force_draw)

    def _sample_force(self, context, discrete_state):
        k = int(round(context.get_time() / self._T_f))
        discrete_state.get_mutable_value(self._force)[:] = self._noisy_force(context, self._own_force_draw(k))
