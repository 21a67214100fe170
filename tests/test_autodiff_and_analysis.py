"""AutoDiffXd through the project's systems and the linearized closed loop (analyze)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from bounded_force import arm_model as am
from bounded_force.app.commands.analyze import (analyze, closed_loop_matrix, finite_difference_matrix,
                                       plant_and_controller, sampled_loop)
from bounded_force.app.experiment import run
from bounded_force.diagrams.closed_loop import build_closed_loop
from bounded_force.diagrams.closed_loop import simulate
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.systems.gsf_controller import GsfAdaptiveController
from bounded_force.systems.ref17_controller import Ref17Reference
from bounded_force.robot_model import load_robot_model
from bounded_force.settings import Ref17Gains

X_D, F_D = [0.307, 0.658, -0.335], [0.0, 5.0, -8.66]


def _random_inputs(rng):
    q = am.inverse_kinematics(np.array(X_D) + rng.uniform(-0.05, 0.05, 3))
    return np.concatenate([q, rng.uniform(-1, 1, 3), rng.uniform(-20, 20, 3)])


@pytest.mark.parametrize("seed", range(3))
def test_gsf_controller_autodiff_equals_double_and_its_gradient_is_the_derivative(seed):
    rng = np.random.default_rng(seed)
    c = GsfAdaptiveController(x_d=X_D, f_d=F_D)
    ad = c.ToAutoDiffXd()
    y = _random_inputs(rng)
    phi = c.adaptation.phi0() + rng.normal(0, 0.1, 7) * np.array([1, 0.1, 0.1, 0.1, 0, 100, 100])

    def double(y, phi):
        ctx = c.CreateDefaultContext()
        ctx.SetContinuousState(phi)
        c.GetInputPort("state_measured").FixValue(ctx, y[:6])
        c.GetInputPort("force_measured").FixValue(ctx, y[6:])
        return np.concatenate([c.GetOutputPort("torque_commanded").Eval(ctx),
                               c.EvalTimeDerivatives(ctx).CopyToVector()])
    z = InitializeAutoDiff(np.concatenate([y, phi])).ravel()
    ctx = ad.CreateDefaultContext()
    ctx.SetContinuousState(z[9:])
    ad.GetInputPort("state_measured").FixValue(ctx, z[:6])
    ad.GetInputPort("force_measured").FixValue(ctx, z[6:9])
    out = np.concatenate([ad.GetOutputPort("torque_commanded").Eval(ctx), ad.EvalTimeDerivatives(ctx).CopyToVector()])
    np.testing.assert_allclose(ExtractValue(out).ravel(), double(y, phi), rtol=1e-12, atol=1e-9)
    h = 1e-6
    w = np.concatenate([y, phi])
    fd = np.column_stack([(double(*np.split(w + h * e, [9])) - double(*np.split(w - h * e, [9]))) / (2 * h)
                          for e in np.eye(len(w))])
    grad = ExtractGradient(out)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())


def test_ref17_reference_autodiff_equals_double():
    robot = load_robot_model()
    ref = Ref17Reference(Ref17Gains(), x_d=X_D, f_d=F_D, robot=robot, q_branch=am.Q0)
    ad = ref.ToAutoDiffXd()
    y = _random_inputs(np.random.default_rng(7))
    ctx = ref.CreateDefaultContext()
    ctx.SetContinuousState([0.01, -0.02, 0.03])
    ref.GetInputPort("state_measured").FixValue(ctx, y[:6])
    ref.GetInputPort("force_measured").FixValue(ctx, y[6:])
    actx = ad.CreateDefaultContext()
    actx.SetContinuousState(InitializeAutoDiff(np.array([0.01, -0.02, 0.03])).ravel())
    ad.GetInputPort("state_measured").FixValue(actx, InitializeAutoDiff(y[:6]).ravel())
    ad.GetInputPort("force_measured").FixValue(actx, InitializeAutoDiff(y[6:]).ravel())
    np.testing.assert_allclose(ExtractValue(ad.GetOutputPort("desired_state").Eval(actx)).ravel(),
                               ref.GetOutputPort("desired_state").Eval(ctx), atol=1e-12)


@pytest.fixture(scope="module")
def gsf_final():
    scenario = load_scenario()
    return scenario, simulate(scenario=scenario).final_state


def test_spring_loop_is_the_real_loop_and_autodiff_a_is_its_jacobian(gsf_final):
    scenario, x0 = gsf_final
    real, spring = build_closed_loop(scenario), build_closed_loop(scenario, contact="spring")
    rng = np.random.default_rng(1)
    for x in (x0, x0 + np.concatenate([rng.normal(0, 1e-3, 6), np.zeros(7)])):
        a, b = real.diagram.CreateDefaultContext(), spring.diagram.CreateDefaultContext()
        a.SetContinuousState(x)
        b.SetContinuousState(x)
        np.testing.assert_allclose(spring.diagram.EvalTimeDerivatives(b).CopyToVector(),
                                   real.diagram.EvalTimeDerivatives(a).CopyToVector(), rtol=1e-9, atol=1e-6)
    A, A_fd = closed_loop_matrix(scenario, x0), finite_difference_matrix(scenario, x0)
    assert A.shape == (13, 13)
    assert np.abs(A - A_fd).max() < 1e-6 * np.abs(A).max()


def test_the_plant_controller_split_rebuilds_the_closed_loop(gsf_final):
    scenario, x0 = gsf_final
    A_p, B_p, C_y, A_c, B_c, C_c, D_c = parts = plant_and_controller(scenario, x0)
    A = np.block([[A_p + B_p @ D_c @ C_y, B_p @ C_c], [B_c @ C_y, A_c]])
    np.testing.assert_allclose(A, closed_loop_matrix(scenario, x0), rtol=1e-9, atol=1e-6)
    # and the sampled loop tends to the continuous one: M(T) = I + T A + O(T^2)
    T = 1e-7
    np.testing.assert_allclose((sampled_loop(parts, T) - np.eye(13)) / T, A, rtol=1e-3, atol=1e-3 * np.abs(A).max())


@pytest.fixture(scope="module")
def report():
    return analyze(load_scenario())


def test_analysis_report(report):
    assert len(report["eigenvalues"]) == 13 and len(report["state"]["phi"]) == 7
    active = [m for m in report["modes"]]
    assert all(m["re"] < 0 for m in active)  # the equilibrium is locally stable
    assert report["least_damped_mode"]["loop"] == "contact and force loop"
    assert report["stiffness_ratio"] > 10
    assert 1e-5 < report["max_stable_sample_period"] < 2.5e-3  # the noise runs' hold is beyond it


def test_sample_period_limit_holds_in_simulation(report):
    """Just below the period the discrete controller settles; just above it chatters."""
    T = report["max_stable_sample_period"]
    std = {}
    for factor in (0.9, 1.1):
        scenario = load_scenario(overrides=[f"gsf.sample_period={factor * T}", "t_final=3.0"])
        r = run(scenario=scenario)
        f_n = r.f_e @ -scenario.plane.build().normal
        std[factor] = f_n[r.t > 2.5].std()
        # the run above the bound is marked, the one below is not
        assert bool(r.warnings) == (factor > 1), r.warnings
    assert std[0.9] < 0.005 and std[1.1] > 10 * std[0.9], std


def test_a_fixed_step_beyond_the_integrators_stability_is_marked_and_really_chatters():
    """RK3 with fixed steps: the warning's boundary, from the linearized loop, is where the
    simulated steady force starts to oscillate (4 ms calm, 5 ms chattering)."""
    std = {}
    for h in (0.004, 0.005):
        scenario = load_scenario(overrides=["t_final=3.0", "simulator.use_error_control=false",
                                            f"simulator.max_step_size={h}"])
        r = run(scenario=scenario)
        f_n = r.f_e @ -scenario.plane.build().normal
        std[h] = f_n[r.t > 2.5].std()
        assert bool(r.warnings) == (h > 0.0045), r.warnings
    assert std[0.004] < 1e-4 and std[0.005] > 100 * std[0.004], std


def test_cli_analyze_json(tmp_path):
    out = tmp_path / "a.json"
    proc = subprocess.run([sys.executable, "-m", "bounded_force.app.cli", "analyze", "--controller", "ref17",
                           "--t-final", "2", "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert {"state", "eigenvalues", "max_stable_sample_period", "modes", "fastest_mode"} <= set(data)
    assert data["max_stable_sample_period"] is None  # a GSF quantity
    assert all(m["re"] < 0 for m in data["modes"])


def test_state_only_logging_equals_logging_every_output():
    """The default for noise-free GSF runs logs the plant state and phi only and recomputes
    f_e, u, tau and theta_hat afterwards; they equal what per-step loggers record."""
    scenario = load_scenario(overrides=["t_final=1.5"])
    a = simulate(scenario=scenario, state_only_logging=False, keep_step_logs=True)
    b = simulate(scenario=scenario, state_only_logging=True, keep_step_logs=True)
    np.testing.assert_array_equal(a.q, b.q)  # the same steps: loggers do not change the run
    for name in ("u", "tau", "f_e", "theta_hat", "f_measured"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=1e-8, err_msg=name)
    for name in ("torque_commanded", "torque_applied"):
        for window in ("run", "ts"):
            np.testing.assert_allclose(b.step_peaks[name][window], a.step_peaks[name][window], atol=1e-8)
    assert set(b.raw) >= {"state", "torque_commanded", "torque_applied", "contact_force"}
    with pytest.raises(ValueError, match="state-only logging needs"):
        build_closed_loop(load_scenario(overrides=["noise.kind=white"]), state_only_logging=True)


def test_a_noisy_sampled_run_is_marked_like_a_noise_free_one(report):
    """The bound is the noise-free loop's (the noise block does not convert to AutoDiffXd):
    white noise changes neither the warning nor the bound it quotes."""
    from bounded_force.app.commands.analyze import discretization_warning

    T = report["max_stable_sample_period"]
    for period, warned in ((0.9 * T, False), (1.2 * T, True)):
        clean = discretization_warning(load_scenario(overrides=[f"gsf.sample_period={period}"]))
        noisy = discretization_warning(load_scenario(overrides=[f"gsf.sample_period={period}", "noise.kind=white"]))
        assert bool(noisy) == warned and noisy == clean, (noisy, clean)
