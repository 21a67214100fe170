"""A user's controller, taken from the README's example, without editing the package:
by file, by module, by entry point; in run, sweep, the figures and analyze."""

import re
from pathlib import Path

import numpy as np
import pytest

from bounded_force.app.experiment import run
from bounded_force.diagrams.scenario import load_scenario

K_PLANE = 2000.0  # N/m, model §2


@pytest.fixture(scope="module")
def example(readme_controller):
    return readme_controller.parent


@pytest.mark.parametrize("kp", [300.0, 500.0])
def test_the_example_settles_where_two_springs_in_series_balance(example, kp):
    """At rest, frictionless: the PD's pull kp (x_d - x) is the plane's push k delta along
    the normal, so |f| = (k kp / (k + kp)) delta_d with delta_d x_d's own depth (statics of
    two springs in series), and the tool sits kp-to-k of the way from x_d to the surface."""
    scenario = load_scenario(overrides=[f"controller={example / 'my_controllers.py'}:make", "t_final=8",
                                        f"controller_config.kp={kp}"])
    r = run(scenario=scenario)
    plane = scenario.plane.build()
    depth_d = plane.penetration(scenario.x_d)
    assert depth_d > 0.019  # x_d is about 20 mm inside the surface (model §4)
    series = K_PLANE * kp / (K_PLANE + kp)
    assert r.f_e[-1] @ -plane.normal == pytest.approx(series * depth_d, rel=1e-4)
    np.testing.assert_allclose(r.f_e[-1] - (r.f_e[-1] @ plane.normal) * plane.normal, 0.0, atol=1e-9)
    np.testing.assert_allclose(r.x[-1], scenario.x_d + K_PLANE * plane.penetration(r.x[-1]) / kp * plane.normal,
                               atol=1e-6)
    assert r.theta_hat is None and "final_theta_hat" not in r.indices  # no estimates: none reported
    assert scenario.actuator_mode == "clipped"  # a user's controller meets Eq. (2)


def test_by_module_and_by_entry_point(example, monkeypatch, capsys):
    from bounded_force.app.cli import main
    from bounded_force.diagrams import controllers

    monkeypatch.syspath_prepend(str(example))
    assert main(["run", "--controller", "my_controllers:make", "--t-final", "0.2", "--quiet"]) == 0
    assert "run my_controllers:make" in capsys.readouterr().out
    dist = example / "my_pd-1.0.dist-info"
    dist.mkdir(exist_ok=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-pd\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[bounded_force.controllers]\njt_pd = my_controllers:make\n")
    controllers._entry_points.cache_clear()
    controllers.resolve.cache_clear()
    try:
        assert main(["run", "--controller", "jt_pd", "--t-final", "0.2", "--quiet"]) == 0
        assert "run jt_pd:" in capsys.readouterr().out
    finally:
        controllers._entry_points.cache_clear()
        controllers.resolve.cache_clear()


def test_in_a_sweep_beside_the_built_ins_with_its_figures(example, client, tmp_path, monkeypatch):
    from bounded_force.app.reports.figures import write_figures
    from bounded_force.app.experiment import result_logs
    from bounded_force.app.commands.sweep import Axis, Study, sweep

    path = f"{example / 'my_controllers.py'}:make"
    study = Study(set={"t_final": 0.3}, axes=[Axis(key="controller", values=["gsf", "ref17", path])])
    frame = sweep(study, client=client)
    assert list(frame["status"]) == ["ok"] * 3 and list(frame["controller"]) == ["gsf", "ref17", path]
    estimates = frame["final_theta_hat_1"].to_numpy()
    assert np.isfinite(estimates[0]) and np.isnan(estimates[1:]).all()  # theta_hat: the GSF's only
    scenario = load_scenario(overrides=[f"controller={path}", "t_final=0.3"])
    r = run(scenario=scenario)
    written = write_figures({scenario.run_key: result_logs(r)}, tmp_path, x_d=scenario.x_d, f_d=scenario.f_d,
                            torque_limits=scenario.T, plane=scenario.plane.build())
    assert sorted(p.name for p in written) == ["fig10_contact_force.png", "fig_force_error_my_controllers_py_make.png",
                                               "fig_position_error_my_controllers_py_make.png",
                                               "fig_torque_my_controllers_py_make.png"]


def test_analyze_linearizes_the_example_that_has_no_autodiff_form(example):
    """Central differences need only the double system: a user's plain LeafSystem is linearized."""
    from bounded_force.app.commands.analyze import closed_loop_matrix
    from bounded_force.diagrams.closed_loop import simulate

    scenario = load_scenario(overrides=[f"controller={example / 'my_controllers.py'}:make", "t_final=0.1"])
    x0 = simulate(scenario=scenario).final_state
    A = closed_loop_matrix(scenario, x0)
    assert A.shape == (len(x0), len(x0)) and np.all(np.isfinite(A))
    np.testing.assert_allclose(A[:3, 3:6], np.eye(3), atol=1e-6)  # d q / dt = qdot


def test_a_controller_with_wrong_ports_is_refused_naming_the_port(tmp_path):
    (tmp_path / "bad.py").write_text(
        "from pydrake.systems.framework import LeafSystem\n"
        "def make(scenario, robot):\n"
        "    s = LeafSystem()\n"
        "    s.DeclareVectorInputPort('state_measured', 6)\n"
        "    s.DeclareVectorInputPort('force_measured', 2)\n"
        "    s.DeclareVectorOutputPort('torque_commanded', 3, lambda c, o: None)\n"
        "    return s\n")
    scenario = load_scenario(overrides=[f"controller={tmp_path / 'bad.py'}:make", "t_final=0.1"])
    with pytest.raises(ValueError, match="its input port 'force_measured' has size 2; it must be 3"):
        run(scenario=scenario)


def _docs_example(tmp_path, marker: str, name: str):
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "controllers.md").read_text()
    code = re.search(rf"<!-- {marker} -->\n```python\n(.*?)```", text, re.S).group(1)
    (tmp_path / name).write_text(code)
    return tmp_path / name


def test_the_docs_seven_joint_example_holds_the_pad_through_the_link_and_a_divergence_names_itself(tmp_path):
    """docs/controllers.md's 7-joint example (franka_ros's Cartesian impedance, its default
    stiffness and damping rule, the robot-model calls and the moving target) on the Panda.

    The known-good check (issue 39, item 2): on the shipped scenario, through the Panda's 1 kHz
    rate-limited link with noise, it holds the pad as it does on real Pandas: the mean normal
    force over the last 0.5 s within 10 +- 0.1 N, the sent rate under the reflex's 1000 N m/s,
    the pose within 1 degree at the end. Without the drive's reflected rotor inertia (the URDF's
    drake:rotor_inertia removed) a wrist mode diverges, and the run says so in one line, exit 3
    (issue 38, item 7: it had run on, to a 6,555 N contact, exit 0), caught by the arm's own
    speed: 5 x its joint's URDF velocity limit (2.61 rad/s on the wrist), not 50 rad/s."""
    from conftest import cli_in_process

    from bounded_force import default_urdf
    from bounded_force.robot_model import load_robot_model

    example = _docs_example(tmp_path, "seven-joint-example", "cartesian_impedance.py")
    scenario_file = Path(__file__).resolve().parents[1] / "scenarios" / "panda_table.yaml"
    scenario = load_scenario(scenario_file, overrides=[f"controller={example}:make"])
    r = run(scenario=scenario)
    f_n = r.f_e[r.t >= scenario.t_final - 0.5] @ -scenario.plane.build().normal
    assert abs(f_n.mean() - 10.0) < 0.1, f_n.mean()
    assert r.indices["peak_sent_torque_rate"] < 1000.0 and r.indices["reflex_stop"] == 0.0
    assert r.indices["orientation_error_final_deg"] < 1.0

    panda_urdf = default_urdf().parent / "panda.urdf"
    bare = tmp_path / "panda_without_rotor_inertia.urdf"
    bare.write_text(re.sub(r'<drake:rotor_inertia value="[^"]*"/>', "", panda_urdf.read_text()))
    assert load_robot_model(bare).reflected_inertia.max() == 0.0
    r = cli_in_process("run", "--scenario", str(scenario_file), "--controller", "cartesian_impedance.py:make",
                       "--t-final", "0.5", "--set", f"robot_urdf={bare}", cwd=tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 3 and len(lines) == 1, r.stderr
    said = re.search(r"stopped at t = ([0-9.]+) s: diverged: the joint (\d) speed reached ([0-9.]+) rad/s, "
                     r"over ([0-9.]+) rad/s", lines[0])
    assert said and "with white noise" in lines[0], lines[0]
    joint, limit = int(said.group(2)), float(said.group(4))
    panda = load_robot_model(panda_urdf)
    assert limit == pytest.approx(min(50.0, 5 * panda.velocity_limits[joint - 1]), rel=1e-3)
    assert float(said.group(3)) > limit and float(said.group(1)) < 0.5


def test_the_docs_wrench_example_presses_at_its_tip_and_backs_off_when_the_moment_says_otherwise(tmp_path):
    """docs/controllers.md's controller that uses the moment: with the F/T sensor at the flange it
    presses 10 N where the contact is at its tip; told that its tip is 10 cm to the side, the
    moment of the first touch puts the force's line of action 10 cm off the declared tip, and it
    backs off to the impedance's own push (200 N/m x the 1 mm the target lies inside the pad)."""
    example = _docs_example(tmp_path, "wrench-example", "tip_guard.py")
    scenario_file = Path(__file__).resolve().parents[1] / "scenarios" / "panda_table.yaml"
    means = []
    for tip in ("[0.0, 0.0, 0.1]", "[0.1, 0.0, 0.1]"):
        scenario = load_scenario(scenario_file, overrides=[f"controller={example}:make", "ft_sensor.kind=flange",
                                                           f"controller_config.tip={tip}", "t_final=2.0"])
        r = run(scenario=scenario)
        means.append(float((r.f_e[r.t >= 1.5] @ -scenario.plane.build().normal).mean()))
    assert abs(means[0] - 10.0) < 0.1, means
    assert means[1] == pytest.approx(200.0 * 0.001, abs=0.05), means
