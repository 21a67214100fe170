"""`bounded-force tune` (issue 21): the search space keeps the certificate by construction,
the tuner's claims hold when recomputed independently, its folder resumes, its outputs are
plain, and bad input is one line."""

import dataclasses
import json
import math
import time

import numpy as np
import optuna
import pandas as pd
import pytest

from bounded_force.app.commands.tune import REFINE_STAGE, TuneSettings, choose, tune, verdict
from bounded_force.app.reports.tune_report import write_outputs
from bounded_force.app.commands.tune_space import GsfSpace, Margins, make_space
from bounded_force.diagrams.scenario import load_scenario
from bounded_force.systems.gsf_controller import adaptation
from conftest import cli_in_process

# SPEC.md / model §1: the torque limits, the link lengths, theta_g
T = np.array([50.0, 150.0, 15.0])
A, D = 0.45, 0.25
B_J = np.array([math.sqrt(D * D + 4 * A * A), 2 * A, A])  # max_q ||J_i^T|| of the paper's arm
THETA = np.array([55.628, 0.273, 1.996, 0.696, 0.0, 1000.0, 2000.0 * math.cos(math.radians(30))])
pytestmark = pytest.mark.xdist_group("tune")  # one worker: the tiny tune runs once


def eq38_by_hand(gsf) -> tuple[float, np.ndarray]:
    """Eq. (38)'s sides from the numbers alone: sum_j (M_Pj + M_Fj + M_Dj + M_a(4+j) M_ej)^2,
    B_g1 = 0, B_g2 = M_a1 + ... + M_a4, B_g3 = M_a3 + M_a4 (the regressor's sines and cosines)."""
    M_a = np.asarray(gsf.M_a)
    per_axis = np.asarray(gsf.M_P) + np.asarray(gsf.M_F) + np.asarray(gsf.M_D) + M_a[4:] * np.asarray(gsf.M_e)
    B_g = np.array([0.0, M_a[:4].sum(), M_a[2] + M_a[3]])
    return float(np.sqrt(np.sum(per_axis ** 2))), (T - B_g) / B_J


@pytest.fixture(scope="module")
def space():
    return GsfSpace(load_scenario(), Margins())


def random_trial(space, rng):
    params = {name: rng.uniform(low, high) for name, (low, high) in space.ranges.items()}
    return optuna.trial.FixedTrial(params), params


def test_steps_1_and_2_follow_their_written_rules(space):
    b = space.bounds
    M_a = np.asarray(b["M_a"])
    theta0 = np.array([51, 0.1, 1.2, 0.4, 0, 1500, 2200])  # SPEC: theta_hat(0)
    expected = np.maximum(1.2 * np.abs(THETA), 1.05 * theta0)
    assert np.allclose(M_a, expected, rtol=1e-4)
    on = THETA != 0
    assert np.all(np.abs(THETA[on]) < M_a[on]) and M_a[4] == 0  # Eq. (10); M_a5 off (F_e11 = 0)
    delta = np.linalg.norm([0.0, 5.0, -8.66]) * 1.2 / 2000  # |f_d| (1 + rho_k) / k
    assert np.allclose(b["M_e"], [0.0, delta, delta], rtol=1e-12)
    assert np.allclose(b["L_a"], 0.9 * M_a) and np.allclose(b["L_e"], 0.7 * np.asarray(b["M_e"]))


def test_the_bounds_meet_eq38_by_construction_as_computed_by_hand(space):
    rng = np.random.default_rng(3)
    built = certified = 0
    for _ in range(40):
        trial, params = random_trial(space, rng)
        scenario, info = space.suggest(trial)
        if scenario is None:
            continue
        built += 1
        lhs, rhs = eq38_by_hand(scenario.gsf)
        assert lhs / rhs.min() == pytest.approx(params["room"], rel=1e-9)  # the room is LHS / u_M
        assert scenario.gsf.u_M <= rhs.min()  # Eq. (39)
        cert = space.certificate(scenario)
        assert cert["lhs_over_u_M"] == pytest.approx(lhs / rhs.min(), rel=1e-9)
        if params["room"] <= 0.98:
            certified += 1
            assert all(c["holds"] for c in cert["checks"]), [c for c in cert["checks"] if not c["holds"]]
        elif params["room"] > 1.0:
            assert not all(c["holds"] for c in cert["checks"] if c["name"] == "Eq. (38) at joint 3")
        v = verdict(cert, None, [], seeds=1, f_d=10.0, t_final=5.0, margins=Margins())
        assert (v["constraints"]["certificate"] <= 0) == (params["room"] <= 0.98)  # the tuner's margin
    assert built >= 20 and certified >= 10


def test_the_choice_rule_is_the_fastest_near_the_best_steady_error():
    def rec(number, settling, ss, feasible=True):
        return {"number": number, "feasible": feasible, "regulates": feasible,
                "objectives": {"force_settling_time": settling, "force_error_l2_ss": ss,
                               "position_error_l2_ts": 0.1, "peak_contact_force": 20.0}}
    records = [rec(0, 1.0, 0.30), rec(1, 2.0, 0.10), rec(2, 1.5, 0.14), rec(3, 0.5, 0.01, feasible=False)]
    chosen, front, why = choose(records)
    assert chosen["number"] == 2  # 0.14 <= 1.5 x 0.10, faster than trial 1; trial 0 is too far off
    assert {r["number"] for r in front} == {0, 1, 2} and "1.5" in why
    assert choose([records[3]])[0] is None


def test_the_verdict_needs_every_seed(space):
    """Every seed run, judged by the trailing mean's settling and the last 0.5 s' mean force (issue
    39, item 8): a last sample 0.5 N off (a noisy one) fails nothing, a mean 0.15 N off does."""
    ok = {"status": "ok", "peak_u_over_T": 0.5, "force_settling_time": None, "force_settling_time_mean": 2.0,
          "final_normal_force": 10.5, "final_force_error": 0.05,
          "force_error_l2_ss": 0.02, "position_error_l2_ts": 0.08, "peak_contact_force": 20.0,
          "reflexes_fired": 0.0, "reflex_stop": 0.0}
    stable = {"supported": True, "stable": True, "ratio": 3.0}
    cert = {"lhs_over_u_M": 0.9, "others_hold": True}
    m = Margins()
    assert verdict(cert, stable, [ok, ok], seeds=2, f_d=10.0, t_final=5.0, margins=m)["feasible"]
    assert not verdict(cert, stable, [ok], seeds=2, f_d=10.0, t_final=5.0, margins=m)["feasible"]  # raced out
    off = {**ok, "final_force_error": 0.15}
    assert not verdict(cert, stable, [ok, off], seeds=2, f_d=10.0, t_final=5.0, margins=m)["feasible"]
    unsettled = {**ok, "force_settling_time_mean": None}
    assert not verdict(cert, stable, [ok, unsettled], seeds=2, f_d=10.0, t_final=5.0, margins=m)["feasible"]
    v = verdict({"lhs_over_u_M": 1.01, "others_hold": True}, stable, [ok, ok], seeds=2, f_d=10.0, t_final=5.0,
                margins=m)
    assert not v["feasible"] and v["regulates"]  # the best uncertified kind
    assert not verdict(cert, {**stable, "ratio": 1.2}, [ok, ok], seeds=2, f_d=10.0, t_final=5.0, margins=m)["feasible"]


# A seed run that meets every measured constraint, and a loop stable through the link with margin
ADMISSIBLE = {"status": "ok", "peak_u_over_T": 0.5, "force_settling_time_mean": 2.0, "final_force_error": 0.05,
              "force_error_l2_ss": 0.02, "position_error_l2_ts": 0.08, "peak_contact_force": 9.0,
              "reflexes_fired": 0.0, "reflex_stop": 0.0}
STABLE = {"supported": True, "stable": True, "ratio": 3.0}


def test_every_reflex_the_scenario_models_is_a_constraint():
    """Issue 39, item 6: no reflex fires in any seed. A collision reflex (reflexes_fired counts
    it) fails the trial whatever --reflex says; the torque-rate one (reflex_stop, counted in
    reflexes_fired too) only with --reflex; a run without the account fails."""
    ok = ADMISSIBLE
    collision = {**ok, "reflexes_fired": 1.0}
    rate = {**ok, "reflexes_fired": 1.0, "reflex_stop": 1.0}
    unknown = {k: v for k, v in ok.items() if k != "reflexes_fired"}
    stable, cert, m = STABLE, {"lhs_over_u_M": 0.9}, Margins()
    def feasible(row, reflex=False):
        return verdict(cert, stable, [ok, row], seeds=2, f_d=10.0, t_final=5.0, margins=m, reflex=reflex)["feasible"]
    assert feasible(ok) and feasible(ok, reflex=True)
    assert not feasible(collision) and not feasible(collision, reflex=True)
    assert feasible(rate) and not feasible(rate, reflex=True)
    assert not feasible(unknown)
    v = verdict(cert, stable, [ok, collision], seeds=2, f_d=10.0, t_final=5.0, margins=m)
    assert v["constraints"]["reflex"] == 0.5 and v["tested"]["reflex"] == 0.5


def test_the_pose_tasks_orientation_is_a_constraint():
    """Issue 39, item 6: the orientation error stays below 1 degree over the steady state; a
    task without a pose reports none and is not held to it."""
    ok, stable, cert, m = ADMISSIBLE, STABLE, {"lhs_over_u_M": 0.9}, Margins()
    def feasible(*rows):
        return verdict(cert, stable, list(rows), seeds=len(rows), f_d=10.0, t_final=5.0, margins=m)["feasible"]
    pose = {**ok, "orientation_error_ss_max_deg": 0.6}
    assert feasible(ok, ok) and feasible(pose, pose)
    assert not feasible(pose, {**pose, "orientation_error_ss_max_deg": 1.2})
    assert not feasible(pose, ok)  # one run of a pose task without its orientation error


def test_a_tuned_yaml_is_a_scenario_that_check_tuning_strict_accepts(space, tmp_path):
    from bounded_force.app.output_paths import ResumableFolder

    _, params = random_trial(space, np.random.default_rng(0))
    params["room"] = 0.9
    scenario, _ = space.suggest(optuna.trial.FixedTrial(params))
    row = {"status": "ok", "peak_u_over_T": 0.5, "force_settling_time": 2.0, "force_settling_time_mean": 2.0,
           "final_normal_force": 10.0, "final_force_error": 0.0, "reflexes_fired": 0.0, "reflex_stop": 0.0,
           "force_error_l2_ss": 0.02, "position_error_l2_ts": 0.08, "peak_contact_force": 20.0}
    record = {"number": 0, "params": params, "info": {}, "scenario": scenario,
              "certificate": space.certificate(scenario),
              "stability": {"supported": True, "stable": True, "ratio": 3.0, "rho": 0.99, "bound": 0.003,
                            "neutral_modes": 7}, "rows": [row],
              **verdict(space.certificate(scenario), {"supported": True, "stable": True, "ratio": 3.0}, [row],
                        seeds=1, f_d=10.0, t_final=5.0, margins=Margins())}
    assert record["feasible"]
    reference = {"reference": [row], "reference_continuous": [row], "chosen_continuous": [row],
                 "reference_stability": record["stability"], "reference_certificate": space.certificate(space.scenario),
                 "reference_verdict": record}
    with ResumableFolder(tmp_path / "out", command="tune") as folder:
        write_outputs(folder, space=space, settings=TuneSettings(seeds=1), records=[record], chosen=record,
                      front=[record], why="by test", uncertified=None, why_uncertified="", reference=reference,
                      wall_s=1.0, runs={"executed": 0, "reused": 0})
    tuned = tmp_path / "out" / "tuned.yaml"
    loaded = load_scenario(tuned)
    lhs, rhs = eq38_by_hand(loaded.gsf)
    assert lhs / rhs.min() == pytest.approx(0.9, rel=1e-9)
    assert cli_in_process("check-tuning", "--strict", "--scenario", tuned).returncode == 0
    assert "max_i max |u_i| / T_i = 0.5000: consistent with it" in (tmp_path / "out" / "report.md").read_text()
    table = pd.read_parquet(tmp_path / "out" / "trials.parquet")
    assert table.columns[0] == "trial" and bool(table["chosen"].iloc[0])
    assert (tmp_path / "out" / table["scenario_file"].iloc[0]).exists()


def _held_loop_by_scipy(parts, S, k):
    """The loop through the link, assembled independently of analyze.held_loop: scipy's
    zero-order-hold discretization of s' = A_s s + B_s h, then the k-sample delay line."""
    from scipy.signal import cont2discrete

    A_p, B_p, C_y, A_c, B_c, C_c, D_c = parts
    n_p, m = B_p.shape
    n_c = A_c.shape[0]
    A_s = np.zeros((n_p + n_c, n_p + n_c))
    A_s[:n_p, :n_p], A_s[n_p:, :n_p], A_s[n_p:, n_p:] = A_p, B_c @ C_y, A_c
    B_s = np.vstack([B_p, np.zeros((n_c, m))])
    Ad, Bd, *_ = cont2discrete((A_s, B_s, np.eye(n_p + n_c), np.zeros((n_p + n_c, m))), S, method="zoh")
    K = np.hstack([D_c @ C_y, C_c])
    n = n_p + n_c
    if k == 0:
        return Ad + Bd @ K
    blocks = [[Ad] + [np.zeros((n, m))] * (k - 1) + [Bd]]
    blocks.append([K] + [np.zeros((m, m))] * k)
    for i in range(1, k):
        row = [np.zeros((m, n))] + [np.zeros((m, m))] * k
        row[i] = np.eye(m)
        blocks.append(row)
    return np.block(blocks)


@pytest.fixture(scope="module")
def tiny(client, tmp_path_factory):
    """The tuner with a tiny budget on the LocalCluster: 1 s runs, 3 trials, 2 seeds."""
    out = tmp_path_factory.mktemp("tune") / "out"
    scenario = load_scenario(overrides=["t_final=1.0"])
    settings = TuneSettings(trials=3, seeds=2, time_limit_s=120.0)
    calls = []
    result = tune(scenario=scenario, out=out, settings=settings, client=client,
                  progress=lambda *args, **kwargs: calls.append((time.monotonic(), args, kwargs)))
    result["progress_calls"] = calls
    return out, result, scenario, settings


def test_the_tunes_progress_moves_at_every_run_and_says_its_stage(tiny):
    """It froze for 75 s on a stale estimate: now a call at the start, one per finished run or
    linearization, each naming the stage."""
    _, result, _, _ = tiny
    calls = result["progress_calls"]
    stages = [kwargs["stage"] for _, _, kwargs in calls]
    runs = [kwargs["runs"] for _, _, kwargs in calls]
    assert stages[0] == REFINE_STAGE and runs[0] == 0 and "certificates" in stages
    executed = int(result["line"].split(" runs and linearizations")[0].split()[-1])
    assert len(calls) >= executed and max(runs) >= executed - 4  # (the report's reference runs come after)
    assert any("linearization" in s for s in stages) and any("raced seeds" in s for s in stages)
    assert all(b >= a for a, b in zip(runs, runs[1:]))



def test_the_tiny_tune_writes_plain_outputs_and_says_what_it_found(tiny):
    out, result, _, _ = tiny
    table = pd.read_parquet(out / "trials.parquet")  # a plain table: one row per trial
    assert list(table["trial"]) == [0, 1, 2]
    report = (out / "report.md").read_text()
    summary = json.loads((out / "tune.json").read_text())
    assert (out / "pareto.png").read_bytes()[:4] == b"\x89PNG"
    if result["exit_code"] == 0:
        assert (out / "tuned.yaml").exists() and "## Chosen" in report and summary["chosen"] is not None
    else:  # 1 s is short: nothing settles, and the report says so
        assert not (out / "tuned.yaml").exists() and "## No trial met every constraint" in report
        assert summary["chosen"] is None and "a small budget" in report
    assert summary["trials"] == 3 and "Table 1 gains: 1.28 s" in report


def test_the_tuners_claims_hold_when_recomputed(tiny):
    from bounded_force.app.commands import analyze
    from bounded_force.app.experiment import run

    out, _, base, settings = tiny
    table = pd.read_parquet(out / "trials.parquet")
    built = table[table["scenario_file"].notna()]
    assert len(built) >= 1
    for _, row in built.iterrows():
        scenario = load_scenario(out / row["scenario_file"])
        assert scenario.control.sample_period == 0.001 and scenario.control.delay_samples == 1
        lhs, rhs = eq38_by_hand(scenario.gsf)
        assert row["lhs_over_u_M"] == pytest.approx(lhs / rhs.min(), rel=1e-9)
    # the stability claim of the first linearized trial, by an independent discretization
    row = built[built["rho"].notna() & (built["seeds_run"] > 0)].iloc[0]
    scenario = load_scenario(out / row["scenario_file"])
    continuous = analyze.linearized_setting(scenario)
    parts = analyze.plant_and_controller(continuous, analyze.rest_state(scenario))
    z = np.linalg.eigvals(_held_loop_by_scipy(parts, 0.001, 1))
    lam = np.abs(np.linalg.eigvals(analyze.closed_loop_matrix(continuous, analyze.rest_state(scenario))))
    neutral = int(np.sum(lam < 1e-7 * lam.max()))  # the adaptation's equilibrium set: z = 1
    rest = np.sort(np.abs(z[np.argsort(np.abs(z - 1))][neutral:]))
    assert row["rho"] == pytest.approx(rest[-1], abs=1e-6)
    # the torque claim: a seed run again, its logged commanded torque against T
    seeded = dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, kind="white",
                                                                     seed=base.noise.seed))
    result = run(scenario=seeded)
    logged = float(np.max(np.abs(result.u) / T))
    claimed = row["constraint_torque"] + 1.0  # max over the seeds run of max_i max |u_i| / T_i
    assert logged <= claimed + 1e-9


def test_a_rerun_resumes_from_the_folder(tiny, client):
    out, first, scenario, settings = tiny
    again = tune(scenario=scenario, out=out, settings=settings, client=client)
    assert "0 runs and linearizations" in again["line"]  # every run and linearization replayed
    a = pd.read_parquet(out / "trials.parquet")
    assert a["trial"].tolist() == [0, 1, 2]


@pytest.mark.parametrize("args, message", [
    (["--seeds", "0"], "--seeds"),
    (["--sample-period", "0"], "--sample-period"),
    (["--controller", "ref17"], "tune knows the gains of gsf, osc, qp, qp_dir"),
    (["--set", "gsf.K_P=[1,2]"], "gsf.K_P"),
])
def test_tune_refuses_bad_input_in_one_line_before_any_folder(tmp_path, args, message):
    r = cli_in_process("tune", "--out", tmp_path / "out", *args)
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_compare_takes_tuned_gains_and_says_so(tmp_path):
    from bounded_force.app.commands.compare import with_gains

    tuned = tmp_path / "tuned.yaml"
    tuned.write_text("controller: osc\nosc:\n  K_p: [200.0, 200.0, 200.0]\n")
    scenario, sources, _ = with_gains(load_scenario(), [tuned], ("gsf", "osc"))
    assert scenario.osc.K_p == [200.0, 200.0, 200.0] and sources["osc"] == f"from {tuned}"
    assert sources["gsf"] == "the scenario's gains"
    with pytest.raises(ValueError, match="given twice"):
        with_gains(load_scenario(), [tuned, tuned], ("gsf", "osc"))
    with pytest.raises(ValueError, match="--gains takes a scenario file whose controller: names one built-in"):
        with_gains(load_scenario(), [tuned], ("gsf",))
    baselines = tmp_path / "gains.yaml"  # what tune-baselines writes: it says to give it as --scenario
    baselines.write_text("# the gains bounded-force tune-baselines chose (--scenario reads this file)\n"
                         "osc:\n  K_p: [90.0, 90.0, 90.0]\n")
    with pytest.raises(ValueError, match="a tune-baselines gains.yaml holds the osc, qp and qp_dir sections at once: "
                                         "give it as --scenario"):
        with_gains(load_scenario(), [baselines], ("gsf", "osc"))


def test_the_baselines_search_their_shared_laws_gains_from_their_defaults():
    space = make_space(load_scenario(overrides=["controller=osc"]))
    (start,) = space.initial()
    scenario, _ = space.suggest(optuna.trial.FixedTrial(start))
    assert scenario.osc.K_p == pytest.approx([100.0] * 3) and scenario.osc.K_d == pytest.approx([30.0] * 3)
    assert scenario.osc.K_Pf == pytest.approx(4.0) and scenario.osc.K_If == pytest.approx(5.0)
    with pytest.raises(ValueError, match="tune knows the gains of"):
        make_space(load_scenario(overrides=["controller=ref17"]))


def test_a_run_stops_at_its_first_torque_limit_and_its_row_says_by_how_much():
    """budget.stop_at_torque_limit: with T_3 below what the GSF law commands (its peak |u_3|
    is 6.0 N m noise-free), the run stops within 0.1 s of simulated time after |u_3| first
    reaches T_3, as a failed row carrying the peak so far (>= 1) and the time it stopped; the
    verdict counts the torque constraint as violated by that much, not as a missing value."""
    from bounded_force.app.batch.driver import run_scenario_row
    from bounded_force.app.commands.tune import torque_violation
    from bounded_force.app.experiment import run
    from bounded_force.diagrams.scenario import dump_scenario

    limits = [50.0, 150.0, 4.0]
    full = run(scenario=load_scenario(overrides=["t_final=1.5", f"torque_limits={limits}"]), keep_step_logs=True)
    t, u = full.raw["torque_commanded"]
    first = t[np.argmax(np.abs(u[:, 2]) >= limits[2])]  # the first step at the limit
    stopped = load_scenario(overrides=["t_final=1.5", f"torque_limits={limits}", "budget.stop_at_torque_limit=true"])
    row = run_scenario_row(dump_scenario(stopped))
    assert row["status"] == "failed" and "reached" in row["error"] and "u_3" in row["error"]
    assert first <= row["stopped_at_s"] <= first + 0.1 + 1e-9 and row["stopped_at_s"] < 1.5
    assert row["peak_u_over_T"] >= 1.0
    assert torque_violation([row]) == pytest.approx(row["peak_u_over_T"] - 1.0, abs=1e-8)
    ok = {"status": "ok", "peak_u_over_T": 0.5}
    assert torque_violation([ok, {"status": "failed"}]) is None  # a failure before any limit: unknown
    assert torque_violation([ok, row]) == pytest.approx(row["peak_u_over_T"] - 1.0, abs=1e-8)


def test_the_raced_seeds_run_one_by_one(tiny):
    """A trial's second seed runs only after an admissible first one: a trial that ran one
    seed found it inadmissible, one that ran both found the first admissible."""
    out, *_ = tiny
    table = pd.read_parquet(out / "trials.parquet")
    ran = table[table["seeds_run"] > 0]
    assert len(ran) >= 1
    for _, row in ran.iterrows():
        if row["seeds_run"] == 1:
            assert row["seeds_admissible"] == 0, row["trial"]
        else:
            assert row["seeds_admissible"] >= 1, row["trial"]


def test_a_trials_runs_stop_at_the_torque_limit_and_the_reference_does_not(tiny):
    from bounded_force.app.commands.tune import reference_tasks, trial_run

    _, _, scenario, settings = tiny
    assert trial_run(scenario).budget.stop_at_torque_limit and not scenario.budget.stop_at_torque_limit
    for _, task in reference_tasks(scenario, settings):
        assert "stop_at_torque_limit: true" not in task["yaml"]


def test_the_chosen_trial_is_run_noise_free_once_the_search_is_over(space):
    """reference_runs with a chosen trial: its noise-free continuous run is one more task through
    the runner (it had called a runner.run that does not exist: a tune that found gains ended in
    an internal error)."""
    from bounded_force.app.commands.tune import reference_runs, reference_tasks

    settings = TuneSettings(seeds=1)
    conditions = space.scenario

    class Runner:
        def __init__(self):
            self.submitted = []

        def collect(self):
            return {("reference", k, name): ({"supported": False} if name == "reference_stability" else OK_ROW)
                    for k, (name, _) in enumerate(reference_tasks(conditions, settings))}

        def submit(self, task, tag):
            self.submitted.append((tag, task))

        def next_done(self):
            return self.submitted[-1][0], {**OK_ROW, "ran": self.submitted[-1][1]["kind"]}

    runner = Runner()
    out = reference_runs(runner, space, conditions, settings, {"scenario": conditions})
    assert [tag for tag, _ in runner.submitted] == [("chosen_continuous", 0)]
    assert out["chosen_continuous"][0]["ran"] == "run"
    assert "noise" in runner.submitted[0][1]["yaml"] and "kind: none" in runner.submitted[0][1]["yaml"]


OK_ROW = {"status": "ok", "peak_u_over_T": 0.5, "force_settling_time": 2.0, "force_settling_time_mean": 2.0,
          "final_normal_force": 10.0, "final_force_error": 0.0, "force_error_l2_ss": 0.02,
          "position_error_l2_ts": 0.08, "peak_contact_force": 20.0}


def test_a_stated_set_lets_the_gravity_adaptation_slow_to_nearly_fixed():
    """On an arm whose scenario states its uncertainty (issue 39, item 6), tune's step 1 takes the
    set's worst case for the gravity bounds, and the search may slow the gravity adaptation to
    1e-4 of its rule (with epsilon at Eq. 29's bound, Eq. 8 integrates xdot: a fast gravity
    adaptation drifts with the 2 cm approach, and the certified M_P stalls the tool 5 mm above the
    Panda's pad); the paper's arm and an unstated arm keep (0.3, 3)."""
    import math

    stated = load_scenario("scenarios/panda_table.yaml", overrides=[
        "uncertainty.kind=stated", "uncertainty.payload_mass_max=0.5", "uncertainty.payload_com_radius=0.05",
        "uncertainty.link_parameter_band=0.1"])
    panda = GsfSpace(stated, Margins())
    assert panda.ranges["Gamma_gravity_factor"] == pytest.approx((math.log10(1e-4), math.log10(3.0)))
    assert "stated uncertainty set" in panda.rules[0]
    paper = GsfSpace(load_scenario(), Margins())
    assert paper.ranges["Gamma_gravity_factor"] == pytest.approx((math.log10(0.3), math.log10(3.0)))


def test_no_tuning_is_said_in_the_arms_terms():
    """When no trial meets every constraint (issue 39, item 6), tune's line names a physical cause:
    the closest certified trial's binding joint in Eq. (38n), its limit, the gravity bound and the
    contact term that take it, and what is left for P, F and D (numbers recomputed here)."""
    from bounded_force.app.commands.check_tuning import eq38_sides, gravity_bound
    from bounded_force.app.commands.tune import physical_cause

    panda = GsfSpace(load_scenario("scenarios/panda_table.yaml", overrides=[
        "uncertainty.kind=stated", "uncertainty.payload_mass_max=0.5", "uncertainty.payload_com_radius=0.05",
        "uncertainty.link_parameter_band=0.1"]), Margins())
    _, params = random_trial(panda, np.random.default_rng(3))
    params["room"] = 0.9
    scenario, _ = panda.suggest(optuna.trial.FixedTrial(params))
    record = {"number": 7, "scenario": scenario, "constraints": {"certificate": -0.08},
              "tested": {"final_force": 2.78}}
    uncertified = {**record, "number": 8, "constraints": {"certificate": 0.2}, "tested": {"final_force": 0.1}}
    line = physical_cause(panda, [record, uncertified], 10.0)
    lhs, rhs = eq38_sides(scenario.gsf, panda.T, robot=panda.robot, plane=panda.plane, pose=True,
                          uncertainty=scenario.uncertainty, box=panda.box)
    j = int(np.argmin(np.where(np.isfinite(rhs), rhs - lhs, np.inf)))
    ad = adaptation(scenario.gsf, panda.robot, panda.plane, scenario.uncertainty)
    B_g = gravity_bound(panda.robot, ad, ad.M_a, panda.box)
    assert line.startswith("the closest certified trial (7) holds a mean force 2.88 N off 10 N")
    assert f"joint {j + 1} binds Eq. (38): of T_{j + 1} = {panda.T[j]:.4g} N m" in line
    assert f"B_g (the stated uncertainty set) takes {B_g[j]:.3g}" in line and "the contact term M_a M_e" in line
    assert physical_cause(panda, [uncertified], 10.0) is None  # no certified trial: no such line


def test_the_stiffness_band_runs_the_seeds_at_the_certified_bands_ends():
    """tune --stiffness-band: seed run i at k, k / (1 + 0.99 rho_k), k (1 + 0.99 rho_k) in turn
    (the band that steps 1-2 certify, just inside Eq. 10's M_a = (1 + rho_k) k); without it every
    seed at k; noise-free, one run per stiffness."""
    from bounded_force.app.commands.tune import seed_runs

    scenario = load_scenario()
    k = scenario.plane.stiffness
    band = TuneSettings(seeds=5, stiffness_band=True)
    ks = [s.plane.stiffness for s in seed_runs(scenario, band)]
    assert ks == pytest.approx([k, k / 1.198, k * 1.198, k, k / 1.198])
    assert [s.noise.seed for s in seed_runs(scenario, band)] == [scenario.noise.seed + i for i in range(5)]
    assert {s.plane.stiffness for s in seed_runs(scenario, TuneSettings(seeds=5))} == {k}
    assert len(seed_runs(scenario, TuneSettings(noise="none", stiffness_band=True))) == 3


def test_a_certified_files_own_gains_start_its_rerun():
    """A file that tune wrote (the UR5e's) is certified: its rerun starts from its own gains and
    bounds, rebuilt exactly by the search space; the paper's Table 1 is not, and adds no such
    start (issue 39, item 6: tune on a shipped file finds at least what it ships)."""
    ur5e = load_scenario("scenarios/ur5e_incline.yaml")
    space = GsfSpace(ur5e, Margins())
    starts = space.initial()
    assert len(starts) == 3 and len(GsfSpace(load_scenario(), Margins()).initial()) == 2
    rebuilt, _ = space.suggest(optuna.trial.FixedTrial(starts[2]))
    for key in ("M_P", "M_F", "M_D", "K_P", "K_F", "K_D", "Gamma"):
        np.testing.assert_allclose(getattr(rebuilt.gsf, key), getattr(ur5e.gsf, key), rtol=1e-4, err_msg=key)


def test_step_9_sets_a_start_trials_stiffness_adaptation_where_its_force_offset_crosses_zero():
    """Step 9 (issue 39, item 8): the factor where the first seed run's signed offset changes sign,
    interpolated on the log grid; without a sign change the smallest |offset|; a failed run is
    skipped, and a grid with no run that held leaves the start as designed."""
    space = GsfSpace(load_scenario(), Margins())
    start = space.initial()[1]
    grid = space.refinement_grid(start)
    assert len(grid) == 5 and grid[2] == pytest.approx(start["Gamma_stiffness_factor"])
    assert grid == sorted(grid) and np.diff(grid) == pytest.approx([0.2] * 4)
    x = space.refined(start, grid, [0.4, 0.3, 0.1, -0.1, -0.5])["Gamma_stiffness_factor"]
    assert x == pytest.approx(grid[2] + 0.2 * 0.1 / 0.2)  # halfway between grid[2] and grid[3]
    assert space.refined(start, grid, [0.4, None, 0.3, None, 0.2])["Gamma_stiffness_factor"] == grid[4]
    assert space.refined(start, grid, [None] * 5) == start
    # a start whose own offset is already within keep_within stays as it is (a file tune wrote)
    assert space.refined(start, grid, [0.4, 0.3, 0.04, -0.1, -0.5], keep_within=0.05) == start
    assert space.refined(start, grid, [0.4, 0.3, 0.06, -0.1, -0.5], keep_within=0.05) != start
    # two crossings: the one nearest the start's own factor
    x = space.refined(start, grid, [-0.1, 0.1, 0.2, 0.3, -0.3])["Gamma_stiffness_factor"]
    assert grid[0] < x < grid[1]
    # the range's end holds the grid inside it
    lo, hi = space.ranges["Gamma_stiffness_factor"]
    assert min(space.refinement_grid({**start, "Gamma_stiffness_factor": hi})) >= lo
    assert max(space.refinement_grid({**start, "Gamma_stiffness_factor": hi})) == hi


def test_the_tiny_tune_reports_step_9(tiny):
    """Step 9 grids only the starts stable through the link (Table 1's is not, at 1 ms with a
    sample of delay); each grid ran as its start's first seed run; tune.json and report.md say
    what each measured and the factor taken, and the trial enqueued is the refined one."""
    out, _, scenario, _ = tiny
    summary = json.loads((out / "tune.json").read_text())
    refinement = {a["start"]: a for a in summary["start_refinement"]}
    table = pd.read_parquet(out / "trials.parquet").set_index("trial")
    assert 0 not in refinement and not table.loc[0, "stable"]  # Table 1's start: unstable, not gridded
    assert list(refinement) == [1] and table.loc[1, "stable"]
    a = refinement[1]
    assert len(a["grid"]) == 5 and len(a["offsets_N"]) == 5
    assert min(a["grid"]) <= a["refined"] <= max(a["grid"])
    assert 10.0 ** table.loc[1, "param_Gamma_stiffness_factor"] == pytest.approx(a["refined"])
    assert "Step 9 on the start trials" in (out / "report.md").read_text()
