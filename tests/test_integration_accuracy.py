"""The default integrator (RK3, accuracy 1e-3; chosen by benchmarks/run.py) gives the
Table 2 indices of a tight-accuracy run (RK5, accuracy 1e-8) within 1 %, at a cheap
horizon that covers the contact transient."""

import dataclasses

import pytest
from pydrake.systems.analysis import SimulatorConfig

from bounded_force.app.experiment import run
from bounded_force.app.commands.reproduce import run_variant
from bounded_force.diagrams.scenario import load_scenario

TIGHT = SimulatorConfig(integration_scheme="runge_kutta5", accuracy=1e-8, use_error_control=True,
                        max_step_size=0.01)
KEYS = ("position_error_l2_ts", "position_error_l2_ss", "force_error_l2_ts", "force_error_l2_ss")


@pytest.mark.parametrize("key", ["gsf", "ref17", "ref17_noise", "gsf_noise"])
def test_default_integrator_matches_tight_run_within_1_percent(key):
    scenario = dataclasses.replace(run_variant(load_scenario(), key), t_final=1.3)
    ours = run(scenario=scenario).indices
    tight = run(scenario=dataclasses.replace(scenario, simulator=TIGHT)).indices
    for name in KEYS:
        assert ours[name] == pytest.approx(tight[name], rel=0.01), name
    for name in ("commanded_torque_linf", "applied_torque_linf"):
        assert ours[name] == pytest.approx(tight[name], rel=0.01), name
