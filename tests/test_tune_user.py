"""`tune` on a user's own controller (issue 41): the gains its factory declares (make.tunable),
searched under the measured constraints, tested against physics: the contact's normal mode must be
damped enough to settle within the run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from bounded_force.app.commands.tune import TuneSettings, tune
from bounded_force.app.commands.tune_space import UserSpace, make_space
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.errors import InputError
from bounded_force.tunable import config_of, declared

DAMPED_PUSH = '''
"""The push fed forward, damped along the task by a Jacobian-transpose term: kd settles it."""
import numpy as np
from pydrake.systems.framework import LeafSystem


class DampedPush(LeafSystem):
    def __init__(self, scenario, robot):
        super().__init__()
        c = {"kd": 1.0, **scenario.controller_config}  # N s/m
        self.kd, self.robot, self.f_d, self.n = float(c["kd"]), robot, np.asarray(scenario.f_d), robot.num_joints
        self.state = self.DeclareVectorInputPort("state_measured", 2 * self.n)
        self.DeclareVectorInputPort("force_measured", 3)
        self.DeclareVectorOutputPort("torque_commanded", self.n, self.calc)

    def calc(self, context, output):
        q, qdot = np.split(self.state.Eval(context), 2)
        J = self.robot.jacobian(q)
        output.SetFromVector(self.robot.gravity(q) + J.T @ (self.f_d - self.kd * (J @ qdot)))


def make(scenario, robot):
    return DampedPush(scenario, robot)


make.tunable = TUNABLE
'''


def _controller(tmp_path, tunable: str, name: str = "damped.py") -> str:
    path = tmp_path / name
    path.write_text(DAMPED_PUSH.replace("TUNABLE", tunable))
    return f"{path}:make"


@pytest.mark.long
def test_tune_finds_the_damping_that_settles_the_contact_on_the_right_side_of_physics(tmp_path, client):
    """The paper's arm pushes f_d by feed-forward, damped by kd along the task. On the plane
    (k = 2000 N/m) the normal mode's force error starts at f_d or more and its envelope decays as
    exp(-kd t / (2 Lambda)), Lambda the task-space inertia along n at the contact; tune's settling
    reads the force's 0.1 s trailing mean, which scales a mode of frequency w by
    a = |sin(0.05 w) / (0.05 w)|. Settling to 2 % of f_d within t_f therefore needs
    kd >= 2 Lambda ln(50 a) / t_f. Every trial tune accepts is on that side, the chosen too, and
    the trials below it are rejected."""
    name = _controller(tmp_path, '{"kd": (1.0, 1000.0, "log")}')
    scenario = load_scenario(overrides=[f"controller={name}"])
    robot, n = scenario.robot_model(), scenario.plane.build().normal
    q = robot.inverse_kinematics(scenario.plane.build().surface_point(scenario.x_d), scenario.q0)
    J, M = robot.jacobian(q), robot.mass_matrix(q)
    inertia = 1.0 / float(n @ J @ np.linalg.solve(M, J.T) @ n)
    w = np.sqrt(scenario.plane.stiffness / inertia)  # rad/s, the contact's normal mode (undamped)
    kd_min = 2.0 * inertia * np.log(50.0 * abs(np.sinc(0.05 * w / np.pi))) / scenario.t_final
    result = tune(scenario=scenario, out=tmp_path / "T", client=client,
                  settings=TuneSettings(trials=8, seeds=2, time_limit_s=200.0))
    assert result["exit_code"] == 0, result["line"]
    trials = pd.read_parquet(tmp_path / "T" / "trials.parquet")
    kd = trials["controller_config.kd"]
    assert (kd[trials["feasible"]] >= kd_min).all() and (kd[trials["feasible"]] <= 1000.0).all()
    too_low = trials[kd < kd_min]
    assert not too_low["feasible"].any()
    tuned = yaml.safe_load((tmp_path / "T" / "tuned.yaml").read_text())
    assert tuned["controller_config"]["kd"] >= kd_min
    report = (tmp_path / "T" / "report.md").read_text()
    assert "A user controller has no certificate" in report and "Eq. (38) LHS" not in report.split("\n")[4]
    run_again = load_scenario(tmp_path / "T" / "tuned.yaml")  # run takes it as it is
    assert run_again.controller_config["kd"] == tuned["controller_config"]["kd"]


@pytest.mark.parametrize("tunable, says", [
    ('{"kd": (10.0, 1.0)}', "tunable['kd'] = (10.0, 1.0): low must be below high"),
    ('{"kd": (0.0, 10.0, "log")}', "a log range needs low > 0"),
    ('{"kd": (1.0, 10.0, "linear")}', 'its third element must be "log"'),
    ('{"kd": "fast"}', "not a range"),
    ('{"kd": (1.0, float("nan"))}', "its bounds must be finite numbers"),
    ('{}', "tunable must be a non-empty dict"),
    ('{3: (1.0, 2.0)}', "tunable key 3 must be a controller_config key"),
])
def test_a_bad_declaration_is_one_line_naming_the_file_the_key_and_what_is_wrong(tmp_path, tunable, says):
    name = _controller(tmp_path, tunable)
    with pytest.raises(InputError) as err:
        make_space(load_scenario(overrides=[f"controller={name}"]))
    text = str(err.value)
    assert says in text and str(tmp_path / "damped.py") in text and "\n" not in text


def test_a_factory_without_a_declaration_and_the_built_ins_limits_are_one_line(tmp_path):
    path = tmp_path / "plain.py"
    path.write_text(DAMPED_PUSH.replace("make.tunable = TUNABLE", ""))
    with pytest.raises(InputError, match="the factory declares no tunable gains; add, e.g., make.tunable"):
        make_space(load_scenario(overrides=[f"controller={path}:make"]))
    with pytest.raises(InputError, match="tune knows the gains of"):
        make_space(load_scenario(overrides=["controller=ref17"]))


def test_a_key_the_factory_never_reads_is_warned_and_a_pinned_key_is_left_out(tmp_path):
    name = _controller(tmp_path, '{"kd": (1.0, 100.0, "log"), "ki": (0.0, 5.0)}')
    space = make_space(load_scenario(overrides=[f"controller={name}"]))
    assert isinstance(space, UserSpace) and set(space.ranges) == {"kd", "ki"}
    assert len(space.warnings) == 1 and space.warnings[0].startswith("tunable key 'ki'")
    assert "the search cannot move it" in space.warnings[0]
    pinned = make_space(load_scenario(overrides=[f"controller={name}", "controller_config.kd=30"]), pinned=("kd",))
    assert set(pinned.ranges) == {"ki"}
    assert pinned.scenario_of({"ki": 1.0}).controller_config == {"kd": 30.0, "ki": 1.0}


def test_a_list_valued_key_takes_one_range_per_element_or_one_for_all():
    factory = type("F", (), {})()
    factory.tunable = {"kp": (1.0, 10.0, "log"), "kv": [(0.0, 1.0), (0.0, 2.0)]}
    ranges = declared(factory, {"kp": [2.0, 3.0, 4.0]})
    assert [r.name for r in ranges] == ["kp[0]", "kp[1]", "kp[2]", "kv[0]", "kv[1]"]
    assert [r.high for r in ranges] == [10.0, 10.0, 10.0, 1.0, 2.0]
    config = config_of(ranges, {"kp[0]": 5.0, "kp[1]": 6.0, "kp[2]": 7.0, "kv[0]": 0.5, "kv[1]": 1.5}, {"other": 1})
    assert config == {"other": 1, "kp": [5.0, 6.0, 7.0], "kv": [0.5, 1.5]}
    with pytest.raises(InputError, match="has 2 ranges, and controller_config.kv 3 numbers"):
        declared(factory, {"kv": [1.0, 2.0, 3.0]})


def test_compare_runs_a_user_controller_at_its_own_tuned_gains(tmp_path):
    """compare --controllers gsf,FILE.py:make --gains T/tuned.yaml: that controller's runs take the
    file's controller_config, the others the scenario's, and compare.md says where each came from."""
    from bounded_force.app.commands.compare import plan, with_gains
    from bounded_force.diagrams.scenario import dump_scenario

    name = _controller(tmp_path, '{"kd": (1.0, 100.0, "log")}')
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text(dump_scenario(load_scenario(overrides=[f"controller={name}", "controller_config.kd=42.0"])))
    relative = f"{(tmp_path / 'damped.py').relative_to(tmp_path)}:make"
    import os

    here = os.getcwd()
    os.chdir(tmp_path)  # the comparison names the file as the user typed it
    try:
        scenario, sources, configs = with_gains(load_scenario(), [tuned], ("gsf", relative))
        jobs = plan(scenario, seeds=0, stiffness=(), controllers=("gsf", relative), configs=configs)
    finally:
        os.chdir(here)
    assert configs == {relative: {"kd": 42.0}} and sources[relative] == f"from {tuned}"
    ran = {job["controller"]: yaml.safe_load(job["yaml"]).get("controller_config", {}) for job in jobs}
    assert ran[relative] == {"kd": 42.0} and ran["gsf"] == {}


def test_the_docs_tunable_example_declares_four_gains_the_search_can_move(tmp_path):
    """docs/tune.md's Cartesian impedance with a force PI: its declaration is read as written, every
    key moves its torque (no warning), and its file's own defaults start no trial (none is given)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "tune.md").read_text()
    (tmp_path / "impedance_force_pi.py").write_text(
        re.search(r"<!-- tunable-example -->\n```python\n(.*?)```", text, re.S).group(1))
    scenario = load_scenario("scenarios/panda_table.yaml",
                             overrides=[f"controller={tmp_path / 'impedance_force_pi.py'}:make"])
    space = make_space(scenario)
    assert set(space.ranges) == {"k_t", "k_r", "k_pf", "k_if"} and space.logs == {"k_t", "k_r"}
    assert space.warnings == [] and space.initial() == []


def test_a_module_factory_is_tuned_as_a_file_is(tmp_path, monkeypatch):
    """tune --controller module:factory (on sys.path, as PYTHONPATH=. gives it) reads the same
    declaration as FILE.py:make."""
    _controller(tmp_path, '{"kd": (1.0, 100.0, "log")}', name="damped_module.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    space = make_space(load_scenario(overrides=["controller=damped_module:make"]))
    assert isinstance(space, UserSpace) and space.ranges == {"kd": (0.0, 2.0)} and space.logs == {"kd"}
