"""Reports that a reviewer can trust (issue 27): tune counts each constraint over the trials
that reached the stage testing it and shows no stand-in value, its figure draws or counts
every trial, compare shows n and missing for every statistic over seeds, run shows the
paper's column only for the paper's experiment, progress moves while the work works."""

import io
import re
import time

import numpy as np
import pytest

from bounded_force.app.commands.tune import TuneSettings, verdict
from bounded_force.app.reports.tune_report import pareto_figure, report_markdown, trial_rows
from bounded_force.app.commands.tune_space import Margins, make_space
from bounded_force.diagrams.scenario import load_scenario
from conftest import cli_in_process

F_D = 10.0  # N, SPEC
PAPER = load_scenario()
OK_ROW = {"status": "ok", "peak_u_over_T": 0.5, "force_settling_time": None, "force_settling_time_mean": None,
          "final_normal_force": 9.2, "final_force_error": 0.8, "force_error_l2_ss": 0.9, "position_error_l2_ts": 0.08,
          "peak_contact_force": 33.0, "reflexes_fired": 0.0, "reflex_stop": 0.0}


def _record(number, *, built=True, stable=True, rows=(), seeds=4):
    cert = {"lhs_over_u_M": 0.9, "others_hold": True} if built else {}
    stability = ({"supported": True, "stable": stable, "ratio": 3.0 if stable else None, "rho": 0.99,
                  "bound": 0.003, "neutral_modes": 4, "error": ""} if built else None)
    rec = {"number": number, "params": {}, "info": {} if built else {"why": "no room in Eq. (38)"},
           "scenario": PAPER if built else None, "certificate": cert, "stability": stability, "rows": list(rows),
           **verdict(cert, stability, list(rows), seeds=seeds, f_d=F_D, t_final=5.0, margins=Margins())}
    return rec


@pytest.fixture(scope="module")
def small_search():
    """The QA's case, made up: 8 trials, 4 seeds; two unstable through the link (no seed run),
    five that ran the raced seeds and never settled, one not built."""
    unsettled = [dict(OK_ROW), dict(OK_ROW)]
    untouched = [{**OK_ROW, "peak_contact_force": 0.0}] * 2
    records = [_record(0, stable=False), _record(1, rows=unsettled), _record(2, stable=False),
               *[_record(k, rows=unsettled) for k in (3, 4)], _record(5, rows=untouched),
               _record(6, rows=unsettled), _record(7, built=False)]
    return records


def _report(records):
    space = make_space(load_scenario())
    reference = {"reference": [OK_ROW], "reference_continuous": [OK_ROW], "reference_stability": None,
                 "reference_certificate": {}, "reference_verdict": _record(99, rows=[OK_ROW], seeds=1)}
    return report_markdown(space, TuneSettings(trials=8, seeds=4), records, None, [], "", None, "", reference,
                           32.0, {"executed": 26, "reused": 0}), reference


def test_each_constraint_is_counted_over_the_trials_that_reached_its_stage(small_search):
    md, _ = _report(small_search)
    assert "8 trials: 7 built (the other 1 left no room in Eq. (38)); 7 linearized" in md
    assert "5 ran the raced seeds; 0 ran every seed" in md
    assert "- 2 of 7 are not stable through the link" in md
    # settling and the final force: over the 5 that ran a seed, not over all 8 (the QA's "7 of 8", "8 of 8")
    assert "- 5 of 5 do not settle in a seed run" in md
    assert "- 5 of 5 hold a mean over the last 0.5 s more than 0.1 N off f_d" in md
    assert "Impossible" not in md and "a small budget (tune's default is 32)" in md
    assert "The smallest LHS / u_M over all trials: 0.9000." in md  # as before this round
    assert re.search(r"--trials 32 would take about \d+ min", md)


def test_every_trial_is_listed_with_its_stage_and_first_failure_and_no_stand_in(small_search):
    md, _ = _report(small_search)
    table = md.split("## Every trial")[1]
    rows = [line for line in table.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == 8
    assert "| 0 | linearization | stability through the link | unstable at the sample period" in table
    assert "| 7 | not built | certificate | no room in Eq. (38) |" in table
    assert "settles (2 %) | 100% of the seeds run never settle | 2 |" in table
    for line in rows:  # the measured cells: never the optimizer's penalties (100 N, 10 m, 1000 N) or t_final
        measured = [c.strip() for c in line.strip("|").split("|")][5:9]
        assert not {"100", "10", "1000", "5"} & set(measured), line
    frame_rows = trial_rows(small_search, None, [])
    unstable = frame_rows[0]
    assert unstable["force_error_l2_ss"] is None and unstable["peak_contact_force"] is None
    assert unstable["constraint_torque"] is None and unstable["stage"] == "linearization"
    assert all(r["force_settling_time"] is None for r in frame_rows)  # none settled: none is t_final


def test_the_figure_draws_every_trial_or_counts_it_with_its_reason(small_search, recwarn):
    import matplotlib.image

    _, reference = _report(small_search)
    png = pareto_figure(small_search, [], None, reference, controller="gsf")
    assert not [w for w in recwarn if "log-scaled" in str(w.message)]  # it warned on stderr
    image = matplotlib.image.imread(io.BytesIO(png))
    assert image.shape[0] > 400


def test_the_figures_titles_count_what_is_not_drawn(small_search, monkeypatch):
    import matplotlib.pyplot as plt

    _, reference = _report(small_search)
    shown = {}
    real = plt.close

    def keep(fig):
        shown["titles"] = [ax.get_title() for ax in fig.axes]
        shown["suptitle"] = fig._suptitle.get_text()
        shown["legends"] = [[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
                            for ax in fig.axes]
        real(fig)
    monkeypatch.setattr(plt, "close", keep)
    pareto_figure(small_search, [], None, reference, controller="gsf")
    assert shown["suptitle"] == "bounded-force tune gsf: 8 trials, 0 feasible, 0 on the front"
    left, right = shown["titles"]
    assert left.startswith("0 of 8 trials drawn") and "2 trial(s) ran no seed (linearization)" in left
    assert "1 trial(s) ran no seed (not built)" in left
    assert "5 trial(s) never settled in a seed run" in left
    assert right.startswith("4 of 8 trials drawn") and "1 trial(s) at 0 (never touched the plane" in right
    for legend in shown["legends"]:
        assert "feasible" not in legend and "feasible, on the Pareto front" not in legend


def test_compare_md_says_n_and_missing_of_every_statistic_and_a_users_settings():
    from bounded_force.app.commands.compare import INDICES, gains_used, markdown

    stats = {"n": 0, "missing": 3}
    summary = {"controllers": ["gsf"], "seeds": 3, "seed_range": [0, 2], "torque_limits": [50, 150, 15],
               "f_d": 10.0, "t_final": 5.0, "actuators": "clipped", "stiffness": [2000.0],
               "indices": {"gsf": {k: {"noise_free": 1.284, "over_seeds": stats} for k in INDICES}},
               "stiffness_study": {"gsf": {}}, "failed": [], "gains": {"gsf": {}}}
    md = markdown(summary)
    settling = [line for line in md.splitlines() if line.startswith("| force settling time, 2 % (s)")]
    assert settling == ["| force settling time, 2 % (s) | 1.284 |", "| force settling time, 2 % (s) | - |",
                        "| force settling time, 2 % (s) | - |"]  # noise-free; mean ± std; min to max: none
    assert "- force settling time, 2 % (s), `gsf`: n = 0 of 3 (3 missing)" in md  # said, not hidden
    scenario = load_scenario(overrides=["controller_config.kp=500"])
    assert gains_used(scenario, "my.py:make") == {"controller_config": {"kp": 500}}
    assert gains_used(load_scenario(), "my.py:make") == "its own (no controller_config given)"


def test_compares_figure_keeps_its_labels_inside():
    from bounded_force.app.reports.compare_figures import pareto_figure as compare_pareto

    rows = [{"controller": "gsf", "status": "ok", "study": s, "force_settling_time": 1.3 + 0.01 * k,
             "peak_u_over_T": 0.01 * (k + 1)} for k, s in enumerate(["noise_free", "white_noise", "white_noise"])]
    fig = compare_pareto(rows, {"controllers": ["gsf"], "t_final": 5.0})
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    for ax in fig.axes:
        for label in (ax.yaxis.label, ax.xaxis.label, ax.title):
            box = label.get_window_extent(renderer)
            assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height, label.get_text()


@pytest.mark.parametrize("args, why", [(["--t-final", "3"], "t_final is 3 s, the paper's 5 s"),
                                       (["--set", "robot_urdf=unequal_3dof.urdf", "--t-final", "1"], "another arm"),
                                       (["--controller", "osc", "--t-final", "1"], "not osc")])
def test_run_shows_the_papers_column_only_for_the_papers_experiment(args, why):
    r = cli_in_process("run", *args, "--quiet")
    assert r.returncode == 0, r.stderr
    header = next(line for line in r.stdout.splitlines() if line.startswith("index"))
    assert "paper" not in header and "(the paper's Table 2 is not beside it: " in r.stdout and why in r.stdout


def test_run_shows_the_papers_column_for_any_noise_seed():
    from bounded_force.app.experiment import not_the_papers_experiment

    assert not_the_papers_experiment(load_scenario()) == ""
    assert not_the_papers_experiment(load_scenario(overrides=["noise.kind=white", "noise.seed=7"])) == ""
    assert "differs" in not_the_papers_experiment(load_scenario(overrides=["gsf.K_P=[600, 700, 40]"]))


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_progress_bar_moves_while_nothing_reports():
    """tune's bar showed nothing for 36 s, then froze: the heartbeat draws it after 2 s and
    redraws it every second, with its stage."""
    from types import SimpleNamespace

    from bounded_force.app.cli_support import progress_bar

    terminal = _Terminal()
    with progress_bar(SimpleNamespace(quiet=False), 8, "trials", stage="starting the engine", file=terminal):
        time.sleep(1.0)
        assert terminal.getvalue() == ""  # not before the delay
        time.sleep(2.6)
        first = terminal.getvalue()
        assert "starting the engine" in first and "0.00/8.00 trials" in first
        time.sleep(1.5)
        assert len(terminal.getvalue()) > len(first)  # redrawn: its clock moves


@pytest.mark.parametrize("args, message", [
    (["--sample-period", "0.001", "--set", "control.sample_period=0.002"], "--sample-period 0.001 and --set"),
    (["--noise", "none", "--set", "noise.kind=white"], "--noise none and --set noise.kind=white disagree")])
def test_tune_refuses_a_flag_that_disagrees_with_a_set(tmp_path, args, message):
    r = cli_in_process("tune", "--out", tmp_path / "out", *args)
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_tune_takes_a_set_link_and_says_where_it_came_from():
    from types import SimpleNamespace

    from bounded_force.app.cli import tune_conditions

    args = SimpleNamespace(sample_period=None, delay_samples=None, noise=None,
                           set=["control.sample_period=0.002", "control.delay_samples=3"])
    scenario = load_scenario(overrides=args.set)
    values, origin = tune_conditions(args, scenario)
    assert values == {"sample_period": 0.002, "delay_samples": 3, "noise": "white"}  # it was 0.001 and 1
    assert origin["sample_period"] == "--set control.sample_period" and origin["noise"] == "tune's default"
    file_link = SimpleNamespace(sample_period=None, delay_samples=None, noise=None, set=[])
    values, origin = tune_conditions(file_link, load_scenario(overrides=["control.sample_period=0.0005"]))
    assert values["sample_period"] == 0.0005 and origin["sample_period"].startswith("the scenario's")
    np.testing.assert_equal(values["delay_samples"], 0)


@pytest.mark.parametrize("text", ["", "gsf,,ref17", " , "])
def test_compare_refuses_an_empty_controller_list_before_any_folder(tmp_path, text):
    r = cli_in_process("compare", "--out", tmp_path / "out", "--controllers", text)
    assert r.returncode == 2 and "--controllers" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
