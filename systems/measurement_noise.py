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
class MeasurementNoise(LeafSystem):
    """Inputs "state" (q, qdot) and "contact_force"; outputs "state_measured" (q, v)
    and "force_measured", held between samples (no direct feedthrough)."""

    def __init__(self, config: NoiseConfig):
        super().__init__()
        self.config = c = config.validate()
        self._T = c.sample_period
        self._pulse = c.encoder_pulse
        tau = c.derivative_time_constant
        self._a, self._b = tau / (tau + self._T), 1.0 / (tau + self._T)
        self._state_in = self.DeclareVectorInputPort("state", 6)
        self._force_in = self.DeclareVectorInputPort("contact_force", 3)
        # [q sampled (3), v dirty derivative (3), f sampled (3)]
        self._xd = self.DeclareDiscreteState(9)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self._T_f = c.force_sample_period
        self._together = self._T_f == self._T
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, 0.0, self._sample)
        if not self._together:
            self.DeclarePeriodicDiscreteUpdateEvent(self._T_f, 0.0, self._sample_force)
        self.DeclareVectorOutputPort("state_measured", 6, self._output_state, {self.xd_ticket()})
        self.DeclareVectorOutputPort("force_measured", 3, self._output_force, {self.xd_ticket()})

    def _measure_angles(self, context, rng):
        c = self.config
        q = self._state_in.Eval(context)[:3]
        pulses = np.round(q / self._pulse)
        if c.angle_error_pulses:
            pulses += rng.integers(-c.angle_error_pulses, c.angle_error_pulses + 1, 3)
        return pulses * self._pulse

    def _measure_force(self, context, rng):
        c = self.config
        f = self._force_in.Eval(context)
        scale = np.maximum(c.force_relative_std * np.abs(f), c.force_std_floor)
        if c.force_distribution == "uniform":
            return f + scale * rng.uniform(-1.0, 1.0, 3)
        return f + scale * rng.standard_normal(3)

    def _measure(self, context):
        """Sampled angles and force at this instant, with sample k's noise (one stream
        per instant; the force has its own, (seed, k, 1), when sampled at its own rate)."""
        seed = self.config.seed
        k = int(round(context.get_time() / self._T))
        rng = np.random.default_rng([seed, k])
        q = self._measure_angles(context, rng)
        if self._together:
            return q, self._measure_force(context, rng)
        k_f = int(round(context.get_time() / self._T_f))
        return q, self._measure_force(context, np.random.default_rng([seed, k_f, 1]))

    def _initialize(self, context, discrete_state):
        q, f = self._measure(context)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(np.concatenate([q, np.zeros(3), f]))

    def _sample(self, context, discrete_state):
        previous = context.get_discrete_state(self._xd).value()
        k = int(round(context.get_time() / self._T))
        rng = np.random.default_rng([self.config.seed, k])
        q = self._measure_angles(context, rng)
        v = self._a * previous[3:6] + self._b * (q - previous[0:3])  # dirty derivative
        state = discrete_state.get_mutable_vector(self._xd)
        state.SetAtIndex(0, q[0]), state.SetAtIndex(1, q[1]), state.SetAtIndex(2, q[2])
        state.SetAtIndex(3, v[0]), state.SetAtIndex(4, v[1]), state.SetAtIndex(5, v[2])
        if self._together:
            f = self._measure_force(context, rng)
            state.SetAtIndex(6, f[0]), state.SetAtIndex(7, f[1]), state.SetAtIndex(8, f[2])

    def _sample_force(self, context, discrete_state):
        k = int(round(context.get_time() / self._T_f))
        f = self._measure_force(context, np.random.default_rng([self.config.seed, k, 1]))
        state = discrete_state.get_mutable_vector(self._xd)
        state.SetAtIndex(6, f[0]), state.SetAtIndex(7, f[1]), state.SetAtIndex(8, f[2])

    def _output_state(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd).value()[:6])

    def _output_force(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._xd).value()[6:])
