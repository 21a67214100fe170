"""The discrete plant (plant.time_step > 0, Drake's SAP): the link's delay stays exact, the
Panda's contact matches the continuous model, and what it cannot take is refused in one line
(issue 40, item 1)."""

from __future__ import annotations

import numpy as np
import pytest

from bounded_force.app.experiment import run
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import InputError
from diagrams.arm_station import make_arm_station, station_plant

T = 1e-3


@pytest.mark.parametrize("delay", [1, 2])
def test_a_discrete_plant_applies_the_command_k_samples_late_as_the_continuous_one(delay):
    """At 1 ms the plant takes its input at each step before the link's update of that instant:
    the applied torque it steps with from t_j is the command of t_{j-k}, bit for bit (a law
    without state, osc with K_If = 0, so that the logged command is the one sampled), as on the
    continuous plant (tests/test_conditions.py); a link one sample longer would fail it."""
    r = run(scenario=load_scenario(overrides=["controller=osc", "osc.K_If=0", "t_final=0.2",
                                              f"control.sample_period={T}", f"control.delay_samples={delay}",
                                              f"plant.time_step={T}"]), keep_step_logs=True)
    t_u, u = r.raw["torque_commanded"]
    t_tau, tau = r.raw["torque_applied"]
    j = np.rint(t_tau / T).astype(int)
    checked = 0
    for i in np.flatnonzero(j >= delay + 1):
        source = np.flatnonzero(np.isclose(t_u, (j[i] - delay) * T, rtol=0, atol=1e-12))
        np.testing.assert_array_equal(tau[i], np.clip(u[source[-1]], -r.scenario.T, r.scenario.T))
        checked += 1
    assert checked >= 190


def test_the_pandas_discrete_plant_matches_its_continuous_one():
    """The Panda as shipped, noise-free, through its 1 kHz link, over 3 s: SAP at 1 ms against the
    continuous plant on the same point contact and stiffness (issue 40's bounds): the last
    0.5 s' mean normal force within 0.05 N, the contact force's and each joint's torque peak
    within 5 %."""
    out = {}
    for step in (0.0, T):
        sc = load_scenario("scenarios/panda_table.yaml",
                           overrides=["noise.kind=none", "t_final=3", f"plant.time_step={step}"])
        r = run(scenario=sc)
        normal = -np.asarray(sc.plane.build().normal)
        f_n = r.f_e @ normal
        out[step] = (f_n[r.t >= r.t[-1] - 0.5].mean(), f_n.max(), np.max(np.abs(r.tau), axis=0))
    (f_c, peak_c, tau_c), (f_d, peak_d, tau_d) = out[0.0], out[T]
    assert abs(f_c - 10.0) < 0.1 and abs(f_d - f_c) <= 0.05
    assert peak_d == pytest.approx(peak_c, rel=0.05)
    big = tau_c > 0.05 * tau_c.max()  # the joints that carry the task (the rest carry ~0 N m)
    np.testing.assert_allclose(tau_d[big], tau_c[big], rtol=0.05)


def test_sap_gets_the_contacts_relaxation_time_by_drakes_rule():
    """Drake sums the two geometries' relaxation times (GetCombinedDissipationTimeConstant):
    each gets half of plane.relaxation_time, so the pair has it exactly."""
    sc = load_scenario(overrides=[f"plant.time_step={T}", f"control.sample_period={T}", "control.delay_samples=1",
                                  "plane.relaxation_time=0.03"])
    station = make_arm_station(sc)
    plant, scene_graph = station_plant(station), station.GetSubsystemByName("scene_graph")
    inspector = scene_graph.model_inspector()
    assert plant.time_step() == T
    taus = [inspector.GetProximityProperties(g).GetProperty("material", "relaxation_time")
            for g in inspector.GetAllGeometryIds() if inspector.GetProximityProperties(g) is not None]
    assert len(taus) == 2 and sum(taus) == pytest.approx(0.03, rel=1e-12)


@pytest.mark.parametrize("overrides, message", [
    (["plant.time_step=0.0003", "control.sample_period=0.001", "control.delay_samples=1"],
     "plant.time_step must be control.sample_period (0.001 s) or a whole divisor"),
    (["plant.time_step=0.001", "control.sample_period=0.001"], "control.delay_samples must be in [1,"),
    (["plane.relaxation_time=0.1"], "plane.relaxation_time = 0.1 s is SAP's dissipation"),
    (["plant.time_step=0.001", "plant.discrete_contact_approximation=fast"],
     "plant.discrete_contact_approximation must be one of sap, similar, lagged, tamsi"),
    (["plant.time_step=-1"], "plant.time_step"),
])
def test_what_a_discrete_plant_cannot_take_is_one_line(overrides, message):
    with pytest.raises(InputError, match=None) as err:
        load_scenario(overrides=overrides)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_analyze_says_how_it_linearizes_a_discrete_plant():
    from bounded_force.app.commands.analyze import analyze

    report = analyze(load_scenario(overrides=["controller=osc", "t_final=2", f"plant.time_step={T}",
                                              f"control.sample_period={T}", "control.delay_samples=1"]))
    assert any("discrete plant (plant.time_step 0.001 s) is linearized as its continuous physics" in n
               for n in report["notes"])
    assert report["max_stable_control_period"] > T  # the baseline's 15x margin at 1 kHz


def test_the_robots_loop_reaches_a_discrete_plant_at_the_step_it_sends():
    """robot-sim's station (nodes.robot_station) on a discrete plant at the link's 1 ms: a torque
    pulse sent for step k alone changes nothing before t_(k+1) and changes the velocity at
    t_(k+1) by h (M(q_k) + h D)^-1 delta (free space, the paper's arm; D its URDF's joint damping,
    which SAP takes implicitly): the plant steps with it at once,
    as the continuous plant integrates it (a sampler inside the station had applied it a step
    later: the link's delay would have been one sample more than its transport's)."""
    from bounded_force.app.link import nodes

    scenario = load_scenario(overrides=[f"plant.time_step={T}"])
    delta, pulse_k = np.array([2.0, -1.0, 0.5]), 5

    def velocities(pulse):
        rs = nodes.robot_station(scenario, T)
        plant = station_plant(rs.station)
        v, masses = [], []
        damping = np.array([plant.get_joint(j).default_damping() for j in plant.GetJointIndices()
                            if plant.get_joint(j).num_velocities() == 1])
        for k in range(8):
            plant_context = plant.GetMyContextFromRoot(rs.context)
            masses.append(plant.CalcMassMatrix(plant_context) + T * np.diag(damping))
            rs.step(delta if pulse and k == pulse_k else np.zeros(3), (k + 1) * T)
            v.append(plant.GetVelocities(plant.GetMyContextFromRoot(rs.context)).copy())
        return np.array(v), masses

    base, _ = velocities(False)
    pulsed, masses = velocities(True)
    np.testing.assert_array_equal(pulsed[:pulse_k], base[:pulse_k])  # v at t_1 .. t_5: untouched
    expected = T * np.linalg.solve(masses[pulse_k], delta)
    np.testing.assert_allclose(pulsed[pulse_k] - base[pulse_k], expected, rtol=1e-6)


def test_the_robot_link_runs_the_rigid_table_on_its_discrete_plant(tmp_path):
    """robot-link in lockstep on the rigid table (SAP at 1 ms, hydroelastic): it runs, its replay in
    one process equals it, and it says in one line why no `run` compares (run's link reaches a
    discrete plant at its period a sample late, so it has no delay 0 there)."""
    from conftest import cli_in_process

    r = cli_in_process("robot-link", "--scenario", "scenarios/panda_rigid_table.yaml", "--t-final", "0.1",
                       "--lockstep", "--out", tmp_path / "link")
    assert r.returncode == 0, r.stderr
    assert "against one process: none to compare (`run` has no discrete plant stepped at the link's period" in r.stdout
    report = (tmp_path / "link" / "agreement.md").read_text()
    assert "No one-process run to compare" in report and "Every index equals the link's within" in report


def test_the_robot_link_refuses_a_plant_step_that_does_not_divide_its_period_in_one_line(tmp_path):
    from conftest import cli_in_process

    r = cli_in_process("robot-link", "--set", "plant.time_step=0.0003", "--t-final", "0.1", "--lockstep",
                       "--out", tmp_path / "link")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "plant.time_step must be the link's period (0.001 s) or a whole divisor of it" in r.stderr
    assert not (tmp_path / "link").exists()
