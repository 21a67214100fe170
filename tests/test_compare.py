"""`compare` (issue 19): the five controllers on the same arm, signals and limits, noise-free,
over seeds and over stiffness, on the sweep engine; and the baselines' tuning procedure."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from bounded_force.app.commands.compare import CONTROLLERS, INDICES, compare
from bounded_force.diagrams.scenario import load_scenario
from conftest import cli_in_process

T = np.array([50.0, 150.0, 15.0])  # N m, model §1
pytestmark = pytest.mark.xdist_group("compare")  # one worker: the comparison runs once


@pytest.fixture(scope="module")
def compared(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "out"
    scenario = load_scenario(overrides=["t_final=0.8"])  # past every first contact
    result = compare(scenario=scenario, out=out, seeds=2, stiffness=(), client=client)  # the study: k = 2000
    return out, result


def test_compare_covers_every_controller_and_index_with_its_spread_over_seeds(compared):
    out, _ = compared
    summary = json.loads((out / "compare.json").read_text())
    runs = pd.read_parquet(out / "runs.parquet")  # a plain table: one row per run
    assert summary["controllers"] == list(CONTROLLERS) and summary["seeds"] == 2
    assert len(runs) == 5 * (1 + 2) and (runs["status"] == "ok").all()
    for name in CONTROLLERS:
        noisy = runs[(runs["controller"] == name) & (runs["study"] == "white_noise")]
        assert sorted(noisy["seed"]) == [0, 1]
        for key in ("force_error_l2_ts", "peak_u_over_T", "peak_contact_force", "final_normal_force"):
            entry = summary["indices"][name][key]
            values = noisy[key].to_numpy(float)
            assert entry["over_seeds"]["mean"] == pytest.approx(values.mean())
            assert entry["over_seeds"]["std"] == pytest.approx(values.std(ddof=1))
            assert entry["over_seeds"]["min"] == min(values) and entry["over_seeds"]["max"] == max(values)
            clean = runs[(runs["controller"] == name) & (runs["study"] == "noise_free")][key].item()
            assert entry["noise_free"] == pytest.approx(clean)
        assert set(summary["indices"][name]) == set(INDICES)
        assert set(summary["stiffness_study"][name]) == {"2000"}
    assert set(summary["gains"]) == set(CONTROLLERS) and summary["gains"]["osc"]["K_If"] >= 0


def test_every_controller_meets_the_same_limits(compared):
    """Applied |tau_i| <= T_i in every run, Ref. [17] included (the paper ran it unlimited;
    the comparison gives every controller Eq. 2); the QPs command inside T too."""
    out, _ = compared
    runs = pd.read_parquet(out / "runs.parquet")
    for i in (1, 2, 3):
        assert (runs[f"applied_torque_linf_{i}"] <= T[i - 1] * (1 + 1e-12)).all()
        np.testing.assert_allclose(runs[f"tau_over_T_{i}"], runs[f"applied_torque_linf_{i}"] / T[i - 1])
    qps = runs[runs["controller"].isin(["qp", "qp_dir"])]
    assert (qps["peak_u_over_T"] <= 1 + 1e-12).all()
    ref17 = runs[runs["controller"] == "ref17"]
    assert (ref17["peak_u_over_T"] > 1).all() and (ref17["limit_time_fraction"] > 0).all()  # it hits them


def test_the_tables_and_figures_are_plain(compared):
    out, result = compared
    md = (out / "compare.md").read_text()
    table = [line for line in md.splitlines() if line.startswith("| ") and "index" not in line]
    for line in table:  # escaped bars inside cells: every row has its 6 columns
        cells = line.replace("\\|", "").split("|")
        assert len(cells) == 6 + 2, line
    for name in ("pareto.png", "stiffness.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "15 runs, 0 failed" in result["line"]


@pytest.mark.parametrize("args, message", [
    (["--stiffness", "0,5000"], "--stiffness: must be 1 to 64 comma-separated numbers in [1, 1e6] N/m"),
    (["--controllers", "gsf,pid"], "controller must be one of gsf, ref17, osc, qp, qp_dir"),
    (["--controllers", "gsf,gsf"], "--controllers must name at least one controller, each once"),
    (["--seeds", "-1"], "--seeds: must be a whole number in [0, 1000]"),
])
def test_compare_refuses_bad_input_in_one_line_before_any_folder(tmp_path, args, message):
    r = cli_in_process("compare", "--out", tmp_path / "out", *args)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_the_tuning_procedure_picks_by_its_written_rule(client, tmp_path):
    """A 2-point grid: the admissible point under the GSF's peak force nearest its first
    contact is chosen, the same budget for each baseline, and gains.yaml loads as a scenario."""
    from bounded_force.app.commands.tune_baselines import select, tune_baselines

    grid = {"K_p": [100.0], "K_d": [30.0], "K_Pf": [2.0], "K_If": [2.0, 5.0]}
    result = tune_baselines(scenario=load_scenario(), out=tmp_path / "tb", grid=grid, baselines=("osc",),
                            client=client)
    report = result["report"]
    assert report["budget_runs_per_baseline"] == 2
    rows = pd.read_parquet(tmp_path / "tb" / "candidates.parquet").to_dict("records")
    osc = [r for r in rows if r["controller"] == "osc"]
    chosen, _ = select(osc, report["reference_gsf"], 10.0)
    assert report["chosen"]["osc"]["gains"]["K_If"] == chosen["K_If"]
    scenario = load_scenario(tmp_path / "tb" / "gains.yaml")
    assert scenario.osc.K_If == chosen["K_If"] and scenario.gsf == load_scenario().gsf
    # the rule itself, on made-up rows: under the peak first, then nearest first contact
    ref = {"time_to_first_contact": 0.4, "peak_contact_force": 20.0}
    made = [{"status": "ok", "force_settling_time": 1.0, "final_normal_force": 10.0, "time_to_first_contact": t,
             "peak_contact_force": p, "name": n} for n, t, p in (("fast_high", 0.4, 30.0), ("slow_low", 0.9, 15.0),
                                                                  ("mid_low", 0.6, 19.0))]
    made.append({**made[0], "name": "unsettled", "force_settling_time": math.nan, "peak_contact_force": 10.0})
    assert select(made, ref, 10.0)[0]["name"] == "mid_low"
    assert select(made[:1], ref, 10.0)[1].startswith("aim missed")


@pytest.mark.parametrize("text, message", [
    ("K_p: [100]\nK_d: [30]\n", "the tuning grid must have exactly the keys K_p, K_d, K_Pf, K_If"),
    ("K_p: [100]\nK_d: [30]\nK_Pf: [1]\nK_If: [-1]\n", "grid.K_If must be a non-empty list of numbers in [0, 1e+09]"),
    ("K_p: [100\n", "--grid"),
])
def test_tune_baselines_refuses_a_bad_grid_in_one_line_before_any_folder(tmp_path, text, message):
    grid = tmp_path / "grid.yaml"
    grid.write_text(text)
    r = cli_in_process("tune-baselines", "--out", tmp_path / "out", "--grid", grid)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_the_tuning_report_says_when_the_reference_never_settles_or_never_touches(client, tmp_path):
    """A horizon too short for the GSF reference: at 1 s it touches but does not settle (the
    report says so, no formatting of a missing number); at 0.2 s it never touches (one line)."""
    from bounded_force.app.commands.tune_baselines import tune_baselines
    from bounded_force.errors import SimulationStopped

    grid = {"K_p": [100.0], "K_d": [30.0], "K_Pf": [4.0], "K_If": [5.0]}
    tune_baselines(scenario=load_scenario(overrides=["t_final=1"]), out=tmp_path / "a", grid=grid,
                   baselines=("osc",), client=client)
    assert "settling none within t_final." in (tmp_path / "a" / "tuning.md").read_text()
    with pytest.raises(SimulationStopped, match="never touches the plane in t_final = 0.2 s"):
        tune_baselines(scenario=load_scenario(overrides=["t_final=0.2"]), out=tmp_path / "b", grid=grid,
                       baselines=("osc",), client=client)
    assert not (tmp_path / "b").exists()
