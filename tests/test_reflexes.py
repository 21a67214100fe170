"""The robot's reflexes (issue 39, item 2): when a real Panda would have stopped, judged on a
run's record against libfranka's conditions, with the thresholds its examples and franka_ros
set (20, 20, 18, 18, 16, 14, 12 N m; 20, 20, 20 N, 25 N m) and its 20 missed commands."""

import numpy as np
import pinocchio as pin
import pytest

from bounded_force import reflexes
from bounded_force.app.experiment import run
from bounded_force.app.link.robot_link import fresh_commands
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import SimulationStopped
from bounded_force.settings import ReflexConfig
from test_real_arms import _pin_order, _pin_q, pinocchio_model
from conftest import refusal

PANDA = "scenarios/panda_table.yaml"
TORQUE = [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]  # libfranka's examples, franka_ros's collision_config
FORCE = [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]
SPEED = np.array([2.175] * 4 + [2.61] * 3)  # franka: the Panda's joint speed limits


@pytest.fixture(scope="module")
def panda():
    scenario = load_scenario(PANDA)
    return scenario, scenario.robot_model()


def _record(q0, samples=11):
    t = np.linspace(0, 1, samples)
    return t, np.tile(q0, (samples, 1)), np.zeros((samples, len(q0))), np.zeros((samples, 3))


def test_joint_limits_fire_at_the_first_sample_beyond_them(panda):
    scenario, robot = panda
    t, q, qdot, f_e = _record(scenario.q0)
    config = ReflexConfig(joint_limits=True)
    assert reflexes.first_events(config, robot, t, q, qdot, f_e) == {}
    qdot[6:, 4] = SPEED[4] * 1.001  # joint 5 just over 2.61 rad/s from t = 0.6 s
    q[8:, 3] = -0.0698 + 0.01  # joint 4 beyond its upper limit, -0.0698 rad (franka), from 0.8 s
    events = reflexes.first_events(config, robot, t, q, qdot, f_e)
    assert events["joint_velocity"][0] == pytest.approx(0.6) and "joint 5" in events["joint_velocity"][1]
    assert events["joint_position"][0] == pytest.approx(0.8) and "joint 4" in events["joint_position"][1]
    qdot[6:, 4] = SPEED[4]  # on the limit: inside it
    assert "joint_velocity" not in reflexes.first_events(config, robot, t, q, qdot, f_e)


def test_the_collision_thresholds_judge_pinocchios_external_torque_and_the_force(panda):
    """tau_ext = J^T F_ext with Pinocchio's Jacobian of the tool frame (F_ext = -f_e, the surface's
    push on the robot): the joint reflex fires at the first sample where some |tau_ext,i| passes
    its threshold, the Cartesian one where a force component passes 20 N."""
    scenario, robot = panda
    model = pinocchio_model(robot.urdf_path, robot)
    data, order = model.createData(), _pin_order(robot, model)
    q0 = scenario.q0
    J = pin.computeFrameJacobian(model, data, _pin_q(robot, model, q0), model.getFrameId("tool"),
                                 pin.LOCAL_WORLD_ALIGNED)[:3, order]
    t, q, qdot, f_e = _record(q0, samples=101)
    f_e[:, 2] = -np.linspace(0, 40, 101)  # pressing down ever harder, 0 to 40 N
    tau_ext = np.array([J.T @ -f for f in f_e])
    over = np.any(np.abs(tau_ext) > TORQUE, axis=1)
    config = ReflexConfig(joint_limits=False, collision_torque=TORQUE, collision_force=FORCE)
    events = reflexes.on_record(config, robot, t, q, qdot, f_e)
    assert over.any() and events["collision_joint"][0] == pytest.approx(t[np.flatnonzero(over)[0]])
    assert events["collision_cartesian"][0] == pytest.approx(t[np.flatnonzero(np.abs(f_e[:, 2]) > 20.0)[0]])
    f_e[:, 2] = -19.9  # under every threshold of the Cartesian reflex
    assert "collision_cartesian" not in reflexes.on_record(config, robot, t, q, qdot, f_e)


def test_twenty_missed_commands_in_a_row_are_the_communication_reflex():
    """libfranka stops with communication_constraints_violation when 20 control samples in a row
    bring no command; 19 are tolerated. A held step or the same command again is a missed one."""
    config = ReflexConfig(missed_commands=20)
    t = np.arange(100) * 1e-3
    fresh = np.ones(100, dtype=bool)
    fresh[10:29] = False  # 19 missed
    assert reflexes.communication_event(config, t, fresh) == {}
    fresh[29] = False  # the 20th
    assert reflexes.communication_event(config, t, fresh)["communication"][0] == pytest.approx(0.029)
    # the robot's steps: a fresh command each step (age 1), then 20 steps on the same one, then held
    age = np.r_[np.ones(10), np.arange(2, 22), -np.ones(5)].astype(int)
    held = age < 0
    steps_t, fresh = fresh_commands({"t": np.arange(len(age)) * 1e-3, "held": held, "age": age})
    assert fresh[:10].all() and not fresh[10:].any()


def test_a_baselines_impact_trips_the_cartesian_reflex_and_the_gsfs_does_not():
    """The shipped Panda scenario (1 kHz link, noise): the baselines' impact passes 20 N (their
    peak is about 54 N), the GSF's does not (about 16 N): the Cartesian reflex fires for osc, when
    its contact force first passes 20 N, and for the GSF no reflex fires. With reflexes.stop the
    osc run ends there, as the robot would."""
    osc = load_scenario(PANDA, overrides=["controller=osc", "t_final=0.5"])
    r = run(scenario=osc)
    assert r.indices["peak_contact_force"] > 20.0 and r.indices["reflex_collision_cartesian"] == 1.0
    first = r.t[np.flatnonzero(np.abs(r.f_e).max(axis=1) > 20.0)[0]]
    assert r.indices["reflex_collision_cartesian_time"] == pytest.approx(first)
    gsf = run(scenario=load_scenario(PANDA, overrides=["t_final=0.8"]))
    assert gsf.indices["peak_contact_force"] < 20.0 and gsf.indices["reflexes_fired"] == 0.0
    with pytest.raises(SimulationStopped, match="collision cartesian reflex stopped it") as stopped:
        run(scenario=load_scenario(PANDA, overrides=["controller=osc", "t_final=0.5", "reflexes.stop=true"]))
    assert f"at t = {first:.4f} s" in str(stopped.value)


@pytest.mark.parametrize("override, field", [
    ("reflexes.collision_torque=[20, 20]", "reflexes.collision_torque"),
    ("reflexes.collision_force=[20, 20, 20, 25, 25, -1]", "reflexes.collision_force"),
    ("reflexes.missed_commands=-1", "reflexes.missed_commands"),
    ("reflexes.stop=maybe", "reflexes.stop"),
])
def test_a_bad_reflex_setting_is_one_line(override, field):
    assert field in refusal(PANDA, [override])


def test_a_continuous_runs_torque_rate_reflex_is_among_its_events():
    """Without a digital link the torque-rate reflex is judged on the log grid; run's closing line
    and --json's reflex_events carry it with the indices' reflex_time (they had read only the
    link's account, and missed it). ref17's libfranka gains jump at once (the GSF's certified ones
    stay under the rate)."""
    r = run(scenario=load_scenario(PANDA, overrides=["controller=ref17", "noise.kind=none", "control.sample_period=0",
                                                     "control.delay_samples=0", "actuator_rate_limit=[]",
                                                     "t_final=0.4"]))
    assert r.indices["reflex_stop"] == 1.0
    assert r.reflex_events["torque_discontinuity"][0] == r.indices["reflex_time"]
    assert reflexes.first_line(r.reflex_events).startswith("the robot's torque discontinuity reflex")
