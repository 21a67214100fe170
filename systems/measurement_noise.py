"""Sensor noise of the paper's white-noise runs (docs/model.md §5), sampled and held.

Every `sample_period` (2.5 ms): each joint angle is quantised to whole encoder pulses
(6.136e-6 rad) plus a white error of whole pulses, uniform in [-angle_error_pulses,
+angle_error_pulses]; the velocity is the first-order filtered ("dirty") derivative of
the sampled angle, v(s) = s / (tau s + 1) q(s), discretized by backward Euler,

    v_k = tau / (tau + T) v_{k-1} + (q_k - q_{k-1}) / (tau + T),

which follows a ramp exactly once its transient (time constant tau) has died out; the
force gets zero-mean Gaussian noise of standard deviation max(rel |f_i|, floor) per axis.
Sample k's noise is drawn from a generator seeded by (seed, k): it depends only on the
scenario's seed and the sample instant, so the same seed gives bit-identical logs.
Outputs have the names and shapes of the ideal measurements and change only at samples.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from bounded_force.settings import NoiseConfig

BLOCK = 256  # samples whose noise is drawn at once (the table grows block by block)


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
        # sample k's draws (module docstring), filled a block at a time: pulses (n) and force (3)
        self._pulses, self._force_draws, self._own_force_draws = {}, {}, {}

    def _draws(self, k: int):
        """Sample k's angle pulses and force draws (from the generator seeded by (seed, k))."""
        block = k // BLOCK
        if block not in self._pulses:
            c, n = self.config, self._n
            pulses, forces = np.zeros((BLOCK, n)), np.zeros((BLOCK, 3))
            for i in range(BLOCK):
                rng = np.random.default_rng([c.seed, block * BLOCK + i])
                if c.angle_error_pulses:
                    pulses[i] = rng.integers(-c.angle_error_pulses, c.angle_error_pulses + 1, n)
                if self._together:
                    forces[i] = self._force_draw(rng)
            self._pulses[block], self._force_draws[block] = pulses, forces
        return self._pulses[block][k % BLOCK], self._force_draws[block][k % BLOCK]

    def _own_force_draw(self, k: int):
        """The force's draw at its own sample k (the generator seeded by (seed, k, 1))."""
        block = k // BLOCK
        if block not in self._own_force_draws:
            self._own_force_draws[block] = np.array([
                self._force_draw(np.random.default_rng([self.config.seed, block * BLOCK + i, 1]))
                for i in range(BLOCK)])
        return self._own_force_draws[block][k % BLOCK]

    def _force_draw(self, rng):
        if self.config.force_distribution == "uniform":
            return rng.uniform(-1.0, 1.0, 3)
        return rng.standard_normal(3)

    def _angles(self, context, pulses):
        q = self._state_in.Eval(context)[:self._n]
        return (np.round(q / self._pulse) + pulses) * self._pulse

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
        previous = context.get_discrete_state(self._measured).value()
        pulses, force_draw = self._draws(int(round(context.get_time() / self._T)))
        q = self._angles(context, pulses)
        v = self._a * previous[n:] + self._b * (q - previous[:n])  # dirty derivative
        discrete_state.get_mutable_vector(self._measured).SetFromVector(np.concatenate([q, v]))
        if self._together:
            discrete_state.get_mutable_vector(self._force).SetFromVector(self._noisy_force(context, force_draw))

    def _sample_force(self, context, discrete_state):
        k = int(round(context.get_time() / self._T_f))
        discrete_state.get_mutable_vector(self._force).SetFromVector(self._noisy_force(context, self._own_force_draw(k)))
