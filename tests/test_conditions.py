"""Issue 20's conditions of real arms, each a scenario field whose default is the paper's:
contact friction and dissipation, a payload and model error the controller never sees, the
digital link (sampling, delay, rate limit) and the force filter. Physical facts only."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from bounded_force import arm_model as am
from bounded_force.app.experiment import run
from bounded_force.diagrams.arm_station import make_arm_station, station_plant
from bounded_force.diagrams.scenario import load_scenario
from conftest import refusal

G = 9.81  # m/s^2, model §1


def _station_at(overrides, q, v):
    """The station's contact force output at the arm state (q, v)."""
    scenario = load_scenario(overrides=overrides)
    station = make_arm_station(scenario)
    context = station.CreateDefaultContext()
    plant = station_plant(station)
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, q)
    plant.SetVelocities(pc, v)
    station.GetInputPort("torque_commanded").FixValue(context, np.zeros(3))
    return scenario, station.GetOutputPort("contact_force").Eval(context)


def _pressed(depth, normal_speed, tangential_speed):
    """q, v with the tool point `depth` m into the plane, moving at the given normal (into
    the plane: > 0) and tangential speeds (m/s)."""
    plane = load_scenario().plane.build()
    q = am.inverse_kinematics(plane.origin + plane.rotation @ [0.05, -0.1, 0.0] - depth * plane.normal)
    t = plane.rotation @ [1.0, 0.0, 0.0]  # a tangent of the plane
    v = np.linalg.solve(am.jacobian(q), -normal_speed * plane.normal + tangential_speed * t)
    return plane, q, v


@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_sliding_friction_is_mu_times_the_normal_force(mu):
    """Sliding at 5 cm/s (50 stiction tolerances): |f_t| = mu f_n (Coulomb); mu = 0: no
    tangential force at all (< 1e-6 N)."""
    plane, q, v = _pressed(0.005, 0.0, 0.05)
    _, f = _station_at([f"plane.friction={mu}"], q, v)
    f_n = f @ -plane.normal
    f_t = np.linalg.norm(f - (f @ plane.normal) * plane.normal)
    assert f_n == pytest.approx(2000.0 * 0.005, rel=1e-9)  # k delta, model §2
    if mu == 0:
        assert f_t < 1e-6
    else:
        assert f_t == pytest.approx(mu * f_n, rel=0.01)


def test_dissipation_is_hunt_crossley_on_a_prescribed_penetration():
    """f_n = k delta (1 + d delta_dot) with k = 2000 N/m, d = 5 s/m, at three penetration rates."""
    d, k, depth = 5.0, 2000.0, 0.004
    for rate in (-0.02, 0.0, 0.03):
        plane, q, v = _pressed(depth, rate, 0.0)
        _, f = _station_at([f"plane.dissipation={d}"], q, v)
        assert f @ -plane.normal == pytest.approx(k * depth * (1 + d * rate), rel=1e-6)


def test_the_payload_is_in_the_plants_gravity_and_not_in_the_controllers():
    """A 1.5 kg point mass at the tool point adds m g J^T e_z to the plant's gravity torque
    (the torque that holds the arm); the controller's model is unchanged."""
    m = 1.5
    q = np.array([0.3, 1.7, -1.1])
    torques = {}
    for payload in (0.0, m):
        scenario = load_scenario(overrides=[f"plant_model.payload_mass={payload}"])
        plant = station_plant(make_arm_station(scenario))
        pc = plant.CreateDefaultContext()
        plant.SetPositions(pc, q)
        torques[payload] = -plant.CalcGravityGeneralizedForces(pc)
        robot_gravity = scenario.robot_model().gravity(q)
    J = am.jacobian(q)
    np.testing.assert_allclose(torques[m] - torques[0.0], m * G * J.T @ [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(robot_gravity, torques[0.0], atol=1e-9)  # the controller never sees it


def test_link_mass_scale_scales_the_plants_gravity_per_link():
    """Scaling every link's mass by 1.2 scales the plant's gravity torque by 1.2 (the centres
    of mass stay), and only the plant's."""
    q = np.array([0.3, 1.7, -1.1])
    g = {}
    for scale in ([], [1.2, 1.2, 1.2]):
        scenario = load_scenario(overrides=[f"plant_model.link_mass_scale={scale}"])
        plant = station_plant(make_arm_station(scenario))
        pc = plant.CreateDefaultContext()
        plant.SetPositions(pc, q)
        g[len(scale)] = -plant.CalcGravityGeneralizedForces(pc)
    np.testing.assert_allclose(g[3], 1.2 * g[0], rtol=1e-12)
    np.testing.assert_allclose(scenario.robot_model().gravity(q), g[0], atol=1e-9)


@pytest.mark.parametrize("delay", [0, 2])
def test_a_delay_of_k_samples_shifts_the_applied_torque_by_k_periods(delay):
    """control.sample_period = 1 ms: the applied torque over (jT, (j+1)T] (a step ending at
    jT is logged before that instant's update) is the commanded torque sampled at (j - k) T,
    at every integrator step (the first sample fills the line)."""
    T = 1e-3
    r = run(scenario=load_scenario(overrides=["controller=osc", "t_final=0.3", f"control.sample_period={T}",
                                              f"control.delay_samples={delay}"]), keep_step_logs=True)
    t_u, u = r.raw["torque_commanded"]
    t_tau, tau = r.raw["torque_applied"]
    np.testing.assert_array_equal(t_u, t_tau)
    j = np.ceil(t_tau / T - 1e-9).astype(int) - 1  # the last update before or at t
    assert np.count_nonzero(j >= delay) >= 250  # steps over the 0.3 s
    for i in np.flatnonzero(j >= delay)[::7]:
        source = np.flatnonzero(np.isclose(t_u, (j[i] - delay) * T, rtol=0, atol=1e-12))
        assert source.size, t_tau[i]
        np.testing.assert_array_equal(tau[i], np.clip(u[source[-1]], -r.scenario.T, r.scenario.T))


def test_the_rate_limit_bounds_the_change_of_the_applied_torque_per_sample():
    T, rate = 1e-3, np.array([200.0, 500.0, 50.0])
    r = run(scenario=load_scenario(overrides=["controller=osc", "t_final=0.3", f"control.sample_period={T}",
                                              f"actuator_rate_limit={rate.tolist()}"]), keep_step_logs=True)
    t, tau = r.raw["torque_applied"]
    tau = tau[t > 0]  # (at t = 0, before the first sample: the initial hold)
    held = tau[np.r_[True, np.any(np.diff(tau, axis=0) != 0, axis=1)]]  # one row per sample
    steps = np.abs(np.diff(held, axis=0))
    assert np.all(steps <= rate * T * (1 + 1e-12))
    assert np.any(np.isclose(steps, rate * T, rtol=1e-9))  # the limit acts


def test_the_force_filter_step_response_is_first_order():
    """The station's filter on a 1 N step: 1 - exp(-2 pi f_c t), to 1e-6 (a tight RK5)."""
    from bounded_force.diagrams.arm_station import force_filter

    f_c = 50.0
    builder = DiagramBuilder()
    step = builder.AddSystem(ConstantVectorSource(np.ones(3)))
    lowpass = builder.AddSystem(force_filter(f_c))
    builder.Connect(step.get_output_port(), lowpass.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    integrator = simulator.get_mutable_integrator()
    integrator.set_target_accuracy(1e-12)
    context = simulator.get_mutable_context()
    for t in (0.001, 0.005, 0.02, 0.05):
        simulator.AdvanceTo(t)
        y = lowpass.get_output_port().Eval(lowpass.GetMyContextFromRoot(context))
        np.testing.assert_allclose(y, 1 - np.exp(-2 * np.pi * f_c * t), atol=1e-6)


def test_the_station_filters_the_measured_force_only():
    """With a cutoff the measured force starts from 0 and lags; the true contact force is not
    filtered."""
    plane, q, v = _pressed(0.005, 0.0, 0.0)
    scenario = load_scenario(overrides=["noise.force_filter_cutoff=20"])
    station = make_arm_station(scenario)
    context = station.CreateDefaultContext()
    plant = station_plant(station)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q)
    station.GetInputPort("torque_commanded").FixValue(context, np.zeros(3))
    assert np.linalg.norm(station.GetOutputPort("contact_force").Eval(context)) == pytest.approx(10.0, rel=1e-9)
    np.testing.assert_array_equal(station.GetOutputPort("force_measured").Eval(context), np.zeros(3))


@pytest.mark.parametrize("overrides, message", [
    (["control.delay_samples=1"], "control.delay_samples = 1 needs control.sample_period > 0"),
    (["actuator_rate_limit=[1, 1, 1]"], "actuator_rate_limit needs control.sample_period > 0"),
    (["plane.friction=-0.1"], "plane.friction must be a number in [0, 10]"),
    (["plant_model.link_mass_scale=[1, 0, 1]"], "plant_model.link_mass_scale must be [] or one number in (0, 100] per "
                                                "joint"),
    (["noise.force_filter_cutoff=-1"], "noise.force_filter_cutoff must be a number in [0, 100000] Hz"),
])
def test_the_new_fields_refuse_bad_values_in_one_line(overrides, message):
    assert message in refusal(overrides=overrides)


def test_the_defaults_are_the_paper_run():
    """Every new field at its default leaves the station as it was: no sampler, filter or
    payload, the paper's sensor."""
    station = make_arm_station(load_scenario())
    names = {station.GetSubsystemByName(n).get_name() for n in ("plant", "contact_force_sensor")}
    assert names == {"plant", "contact_force_sensor"}
    for absent in ("torque_sampler", "force_filter"):
        assert not station.HasSubsystemNamed(absent)
    assert dataclasses.asdict(load_scenario().plant_model) == {"payload_mass": 0.0, "link_mass_scale": [], "urdf": ""}


@pytest.fixture(scope="module")
def osc_parts():
    from bounded_force.app.commands.analyze import linearized_setting, plant_and_controller, rest_state

    scenario = linearized_setting(load_scenario(overrides=["controller=osc"]))
    x0 = rest_state(scenario)
    return scenario, x0, plant_and_controller(scenario, x0)


def test_the_loop_through_the_digital_link_tends_to_the_continuous_loop(osc_parts):
    """As the period goes to 0 (no delay), log(eig) / T of the held loop are the continuous
    closed loop's eigenvalues; a sample of delay lowers the largest stable period."""
    from bounded_force.app.commands.analyze import closed_loop_matrix, held_loop, max_stable_control_period

    scenario, x0, parts = osc_parts
    continuous = np.linalg.eigvals(closed_loop_matrix(scenario, x0))
    T = 1e-5
    discrete = np.log(np.linalg.eigvals(held_loop(parts, T, 0)).astype(complex)) / T
    for lam in continuous:
        assert np.min(np.abs(discrete - lam)) < 1e-3 * max(1.0, abs(lam)), lam
    assert max_stable_control_period(parts, 1) < 0.5 * max_stable_control_period(parts, 0)


def test_the_delayed_bound_of_analyze_holds_in_simulation(osc_parts):
    """osc through the digital link with 1 sample of delay: at 0.8 of analyze's largest stable
    period the loop settles at 10 N; at 1.2 of it the force oscillates (and the run is marked)."""
    from bounded_force.app.commands.analyze import max_stable_control_period

    bound = max_stable_control_period(osc_parts[2], 1)
    plane = load_scenario().plane.build()
    for factor, stable in ((0.8, True), (1.2, False)):
        r = run(scenario=load_scenario(overrides=["controller=osc", f"control.sample_period={factor * bound}",
                                                  "control.delay_samples=1", "t_final=5"]))
        f_n = r.f_e @ -plane.normal
        assert (abs(f_n[-1] - 10.0) < 0.1 and f_n[r.t > 4.0].std() < 0.05) == stable, (factor, f_n[-1])
        assert bool(r.warnings) == (not stable)


@pytest.mark.parametrize("kind", ["line", "circle"])
def test_a_moving_target_starts_at_x_d_and_moves_along_the_plane_at_its_speed(kind):
    scenario = load_scenario(overrides=[f"target.kind={kind}", "target.speed=0.04", "target.direction=[1, 2, 0]",
                                        "target.radius=0.08"])
    path, n = scenario.target_path(), scenario.plane.build().normal
    t = np.linspace(0.0, 3.0, 3001)
    x = path.positions(t)
    np.testing.assert_allclose(x[0], scenario.x_d, atol=1e-15)
    np.testing.assert_allclose((x - scenario.x_d) @ n, 0.0, atol=1e-12)  # parallel to the plane
    speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(t)
    np.testing.assert_allclose(speed, 0.04, rtol=1e-5)
    np.testing.assert_allclose([path.position(v) for v in t[::300]], x[::300], atol=1e-15)
    if kind == "circle":
        np.testing.assert_allclose(np.linalg.norm(x - (scenario.x_d + 0.08 * path.e2), axis=1), 0.08, rtol=1e-12)


def test_sliding_behind_a_line_target_friction_is_mu_times_the_normal_force():
    """osc follows a line target at 5 cm/s on a plane with mu = 0.3: over the last 0.5 s
    the tool slides (faster than 10 stiction tolerances at every sample) and the mean
    tangential force is mu times the mean normal force (within 10 %)."""
    scenario = load_scenario(overrides=["controller=osc", "plane.friction=0.3", "target.kind=line", "target.speed=0.05",
                                        "t_final=2.5"])
    r = run(scenario=scenario)
    n = scenario.plane.build().normal
    late = r.t >= 2.0
    f = r.f_e[late]
    f_n = f @ -n
    f_t = np.linalg.norm(f - np.outer(f @ n, n), axis=1)
    assert f_t.mean() == pytest.approx(0.3 * f_n.mean(), rel=0.1)
    e1 = scenario.target_path().e1
    speed = np.diff(r.x[late] @ e1) / np.diff(r.t[late])
    assert np.all(speed > 10 * scenario.plane.stiction_tolerance), speed.min()


def _arm_masses(plant):
    model = plant.GetBodyByName("tool").model_instance()
    return sorted(round(plant.get_body(i).default_mass(), 9) for i in plant.GetBodyIndices(model))


def test_another_plant_urdf_is_the_plants_only():
    """plant_model.urdf: the station simulates the second arm (its URDF's link masses, 8, 11
    and 2.2 kg) while the controller's model stays the paper's."""
    from pathlib import Path

    other = Path(__file__).resolve().parent.parent / "urdf" / "unequal_3dof.urdf"
    scenario = load_scenario(overrides=[f"plant_model.urdf={other}"])
    masses = _arm_masses(station_plant(make_arm_station(scenario)))
    assert {8.0, 11.0, 2.2} <= set(masses)
    assert not {8.0, 11.0, 2.2} & set(_arm_masses(station_plant(make_arm_station(load_scenario()))))
    assert scenario.robot_model().is_paper_arm
    assert not scenario.measures_ideal_force  # no controller computes f_e from its own x(q) here


def test_the_loop_through_the_link_holds_a_force_filters_states():
    """A filtered force: the filter's 3 states are the station's, the held loop still tends to
    the continuous closed loop (its eigenvalues, filter included), and a run through the link
    is marked or not without an error (it raised an IndexError)."""
    from bounded_force.app.commands.analyze import closed_loop_matrix, held_loop, plant_and_controller, rest_state

    scenario = load_scenario(overrides=["controller=osc", "noise.force_filter_cutoff=30", "t_final=1"])
    x0 = rest_state(scenario)
    parts = plant_and_controller(scenario, x0)
    assert parts[0].shape == (9, 9)  # q, qdot and the filter's state
    continuous = np.linalg.eigvals(closed_loop_matrix(scenario, x0))
    T = 1e-5
    discrete = np.log(np.linalg.eigvals(held_loop(parts, T, 0)).astype(complex)) / T
    for lam in continuous:
        assert np.min(np.abs(discrete - lam)) < 1e-3 * max(1.0, abs(lam)), lam
    assert any(abs(lam + 2 * np.pi * 30) < 1.0 for lam in continuous)  # the filter's pole, -2 pi f_c
    r = run(scenario=load_scenario(overrides=["controller=osc", "noise.force_filter_cutoff=30", "t_final=0.2",
                                              "control.sample_period=0.001", "control.delay_samples=1"]))
    assert r.warnings == []
