"""The sensor-noise block of docs/model.md §5, on signals with known answers."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from bounded_force.systems.measurement_noise import MeasurementNoise
from bounded_force.settings import NoiseConfig

PULSE = 6.136e-6


class _Signals(LeafSystem):
    """q = q0 + slope t (qdot = slope) and a constant force."""

    def __init__(self, q0, slope, force):
        super().__init__()
        self._q0, self._slope, self._force = map(np.asarray, (q0, slope, force))
        self.DeclareVectorOutputPort("state", 6, self._state)
        self.DeclareVectorOutputPort("contact_force", 3, self._f)

    def _state(self, context, out):
        t = context.get_time()
        out.SetFromVector(np.concatenate([self._q0 + self._slope * t, self._slope]))

    def _f(self, context, out):
        out.SetFromVector(self._force)


def _simulate(config, t_final, q0=(0.1, 1.9, -1.3), slope=(0.0, 0.0, 0.0), force=(0.0, 5.0, -8.66),
              log_period=None):
    builder = DiagramBuilder()
    src = builder.AddSystem(_Signals(q0, slope, force))
    noise = builder.AddSystem(MeasurementNoise(config))
    builder.Connect(src.GetOutputPort("state"), noise.GetInputPort("state"))
    builder.Connect(src.GetOutputPort("contact_force"), noise.GetInputPort("contact_force"))
    period = log_period or config.sample_period
    log_state = LogVectorOutput(noise.GetOutputPort("state_measured"), builder, period)
    log_force = LogVectorOutput(noise.GetOutputPort("force_measured"), builder, period)
    log_true = LogVectorOutput(src.GetOutputPort("state"), builder, period)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(t_final)
    ctx = sim.get_context()
    return (log_state.FindLog(ctx), log_force.FindLog(ctx), log_true.FindLog(ctx))


def test_angles_are_quantised_to_the_pulse_and_within_one_pulse_plus_quantum():
    cfg = NoiseConfig(kind="white", seed=1)
    state, _, true = _simulate(cfg, 0.5, slope=(0.3, -0.2, 0.1))
    q_meas, q_true = state.data()[:3].T, true.data()[:3].T
    pulses = q_meas / PULSE
    np.testing.assert_allclose(pulses, np.round(pulses), atol=1e-6)  # whole pulses
    error = q_meas[1:] - q_true[:-1]  # a log at t_k shows the sample taken at t_(k-1)
    assert np.max(np.abs(error)) <= PULSE / 2 + PULSE + 1e-15
    assert np.max(np.abs(error)) > PULSE / 2  # the white error is there


def test_quantisation_step_is_one_encoder_pulse():
    T = 0.0025
    cfg = NoiseConfig(kind="white", angle_error_pulses=0, sample_period=T)
    state, _, true = _simulate(cfg, 0.5, slope=(0.3 * PULSE / T,) * 3)
    q_meas = state.data()[:3].T
    steps = np.unique(np.round(np.diff(q_meas, axis=0) / PULSE, 9))
    np.testing.assert_array_equal(steps, [0.0, 1.0])  # a slow ramp moves pulse by pulse
    np.testing.assert_allclose(np.diff(np.unique(q_meas[:, 0])), PULSE, rtol=1e-6)


def test_force_noise_std_is_1p5_percent_of_the_reading():
    cfg = NoiseConfig(kind="white", seed=7)
    force = np.array([0.0, 5.0, -8.66])
    _, f_log, _ = _simulate(cfg, 1e4 * cfg.sample_period - 1e-9, force=force)
    f = f_log.data().T
    assert len(f) >= 10_000
    std = f.std(axis=0)
    assert std[0] == 0.0  # 1.5 % of a zero reading, floor 0
    np.testing.assert_allclose(std[1:], 0.015 * np.abs(force[1:]), rtol=0.05)
    np.testing.assert_allclose(f.mean(axis=0)[1:], force[1:], atol=4 * 0.015 * 8.66 / 100)


def test_force_noise_floor():
    cfg = NoiseConfig(kind="white", seed=7, force_std_floor=0.2)
    _, f_log, _ = _simulate(cfg, 2000 * cfg.sample_period, force=(0.0, 5.0, -8.66))
    assert f_log.data()[0].std() == pytest.approx(0.2, rel=0.1)


@pytest.mark.parametrize("tau", [0.0025, 0.01])
def test_dirty_derivative_of_a_ramp_converges_to_its_slope_with_documented_lag(tau):
    T = 0.0025
    slope = np.array([0.4, -1.0, 2.0])
    cfg = NoiseConfig(kind="white", encoder_pulse=1e-12, angle_error_pulses=0, force_relative_std=0.0,
                      derivative_time_constant=tau, sample_period=T)
    state, _, _ = _simulate(cfg, 20 * tau + 0.05, slope=slope)
    t, v = state.sample_times(), state.data()[3:].T
    # A log at t_k shows the sample taken at t_(k-1) (Drake publishes before it updates).
    k = np.maximum(np.round(t / T) - 1, 0)
    # backward-Euler dirty derivative: v_k = slope (1 - (tau / (tau + T))^k)
    expected = np.outer(1 - (tau / (tau + T)) ** k, slope)
    np.testing.assert_allclose(v, expected, atol=1e-6)
    np.testing.assert_allclose(v[-1], slope, rtol=1e-6)


def test_outputs_change_only_at_sample_instants():
    cfg = NoiseConfig(kind="white", seed=3)
    state, force, _ = _simulate(cfg, 0.1, slope=(0.5, 0.5, 0.5), log_period=0.0005)
    t = state.sample_times()
    for log in (state, force):
        changed = np.flatnonzero(np.any(np.diff(log.data(), axis=1) != 0, axis=0)) + 1
        assert len(changed) > 10
        # each change shows at the first log sample after a multiple of 2.5 ms
        phase = np.mod(t[changed] - 1e-9, cfg.sample_period)
        assert np.all(phase < 0.0005)


def test_same_seed_identical_logs_different_seed_different_logs():
    from conftest import paper_run

    a = paper_run(t_final=0.3, noise=dict(kind="white", seed=11))
    b = paper_run(t_final=0.3, noise=dict(kind="white", seed=11))
    c = paper_run(t_final=0.3, noise=dict(kind="white", seed=12))
    for name in ("q", "qdot", "f_e", "u", "f_measured", "theta_hat"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.u, c.u)


@pytest.mark.parametrize("change, field", [
    (dict(sample_period=-0.001), "sample_period"),
    (dict(force_relative_std=-0.1), "force_relative_std"),
    (dict(force_std_floor=-1.0), "force_std_floor"),
    (dict(derivative_time_constant=0.0), "derivative_time_constant"),
    (dict(kind="pink"), "none, white"),
    (dict(angle_error_pulses=-1), "angle_error_pulses"),
    (dict(force_distribution="cauchy"), "gaussian, uniform"),
    (dict(force_sample_period=0.0), "force_sample_period"),
])
def test_bad_noise_config_raises(change, field):
    with pytest.raises(ValueError, match=field):
        NoiseConfig(**change).validate()


def test_uniform_force_noise_stays_within_1p5_percent_and_has_its_std():
    cfg = NoiseConfig(kind="white", seed=5, force_distribution="uniform")
    force = np.array([0.0, 5.0, -8.66])
    _, f_log, _ = _simulate(cfg, 1e4 * cfg.sample_period - 1e-9, force=force)
    f = f_log.data().T
    bound = 0.015 * np.abs(force)
    assert np.all(np.abs(f - force) <= bound + 1e-15)
    assert np.all(np.abs(f - force)[:, 1:].max(axis=0) > 0.98 * bound[1:])  # fills the band
    np.testing.assert_allclose(f.std(axis=0)[1:], bound[1:] / np.sqrt(3), rtol=0.05)  # U(-b, b)


def test_force_sampled_at_its_own_period_and_angles_at_theirs():
    cfg = NoiseConfig(kind="white", seed=3, force_sample_period=0.0005)
    state, force, _ = _simulate(cfg, 0.1, slope=(0.5, 0.5, 0.5), log_period=0.0001)
    t = state.sample_times()
    for log, period in ((state, 0.0025), (force, 0.0005)):
        changed = np.flatnonzero(np.any(np.diff(log.data(), axis=1) != 0, axis=0)) + 1
        assert len(changed) >= 0.9 * 0.1 / period
        # a change shows at the first log sample at or after a multiple of the period
        after = np.mod(t[changed] + 1e-9, period)
        assert np.all(after < 0.0001 + 2e-9), after.max()


def test_default_sampling_keeps_the_earlier_noise_stream():
    # force_sample_period == sample_period draws angles and force from one stream per
    # sample, as before the force got its own period: seed 0 stays the shipped run.
    a = _simulate(NoiseConfig(kind="white", seed=9), 0.05)[1].data()
    b = _simulate(NoiseConfig(kind="white", seed=9, force_sample_period=0.0025), 0.05)[1].data()
    np.testing.assert_array_equal(a, b)
