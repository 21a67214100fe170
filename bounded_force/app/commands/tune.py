"""`bounded-force tune`: the paper's tuning procedure (section 4.3) automated for one arm,
controller rate, delay and noise, with its certificate enforced.

A multi-objective optimizer (optuna's TPE sampler with constraints, seeded) proposes gains
in batches (tune_space: the paper's steps 1-3 as rules, the rest searched); every trial is
evaluated on the sweep engine:
1. the certificate, Eqs. (10), (11), (29), (38), (39) (GSF law): by construction, recomputed;
2. the loop linearized at its rest and discretized through the link (analyze.held_loop):
   stable at the sample period and delay, and still stable at `margins.period` times it;
3. RACE_SEEDS noisy runs, one at a time, each only after an admissible one (|u_i| < T_i,
   settles in the 2 % band, ends within 0.1 N of f_d); a trial admissible on all of them gets
   the other seeds at once. A trial's run stops once a commanded torque reaches its limit.
Objectives over the seeds: the worst force settling time, the mean steady force error (L2,
SS), the mean transient position error (L2, TS) and the largest contact force. The choice
among the feasible Pareto front: the fastest settling among the points whose steady force
error is at most STEADY_RATIO times the front's best.

Every run and linearization is a file in DIR/rows named by its content, so a rerun replays
the seeded search from them and goes on where it stopped.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from bounded_force.app.batch import engine
from bounded_force.app.output_paths import ResumableFolder
from bounded_force.app.batch.rows import number, run_id
from bounded_force.app.batch.driver import ResumableRows, run_scenario_row
from bounded_force.app.reports.tune_report import (CONSTRAINT_LABELS, FINAL_FORCE_TOL_N, FORCE_BAND_INDEX,
                                                   ORIENTATION_INDEX, ORIENTATION_TOL_DEG,
                                                   OBJECTIVES, SETTLING_INDEX, TESTED_AT,
                                                   admissible, write_outputs)
from bounded_force.app.commands import check_tuning
from bounded_force.app.commands.tune_space import GAMMA_E, Margins, make_space
from bounded_force.app.commands.analyze import without_noise_or_link
from bounded_force.diagrams.scenario import Scenario, dump_scenario, load_scenario
from bounded_force.choices import TUNE_TIME_LIMIT_S
from bounded_force.errors import InputError
from bounded_force.systems.gsf_controller import adaptation

BATCH = 4  # trials asked at once (fixed, so that a rerun replays the same search)
RACE_SEEDS = 2
DEFAULT_TRIALS = 32
DEFAULT_TIME_LIMIT_S = TUNE_TIME_LIMIT_S
STEADY_RATIO = 1.5
CONSTRAINTS = tuple(CONSTRAINT_LABELS)
GROWTH_TOL = 0.05  # 1/s: an e-folding time of 20 s, four times the paper's t_f
PENALTY = {"force_error_l2_ss": 100.0, "position_error_l2_ts": 10.0, "peak_contact_force": 1000.0}


@dataclass
class TuneSettings:
    """What one tune is over (the CLI's flags)."""

    sample_period: float = 0.001  # s, control.sample_period
    delay_samples: int = 1
    noise: str = "white"  # white | none
    seeds: int = 20
    trials: int = DEFAULT_TRIALS
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    seed: int = 0  # the optimizer's
    margins: Margins = field(default_factory=Margins)
    reflex: bool = False  # the torque-rate reflex too (the scenario's other reflexes always count)
    stiffness_band: bool = False  # the seed runs in turn at k, k / (1 + rho_k'), k (1 + rho_k') (STIFFNESS_BAND)
    start_refinement: bool = True  # step 9 on the start trials (refine_starts); --no-start-refinement
    origin: dict = field(default_factory=dict)  # condition -> where it came from (a flag, --set, the scenario)
    pinned: tuple = ()  # a user controller's controller_config keys given by --set: not searched

    def validate(self) -> TuneSettings:
        if not (isinstance(self.sample_period, (int, float)) and 0 < self.sample_period <= 0.1):
            raise InputError(f"--sample-period must be in (0, 0.1] s, got {self.sample_period!r}")
        if not (isinstance(self.delay_samples, int) and 0 <= self.delay_samples <= 20):
            raise InputError(f"--delay-samples must be a whole number in [0, 20], got {self.delay_samples!r}")
        if self.noise not in ("white", "none"):
            raise InputError(f"--noise must be white or none, got {self.noise!r}")
        if not (isinstance(self.seeds, int) and 1 <= self.seeds <= 1000):
            raise InputError(f"--seeds must be a whole number in [1, 1000], got {self.seeds!r}")
        if not (isinstance(self.trials, int) and 1 <= self.trials <= 10_000):
            raise InputError(f"--trials must be a whole number in [1, 10000], got {self.trials!r}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise InputError(f"--time-limit must be > 0 s, got {self.time_limit_s!r}")
        m = self.margins
        for flag, value, low, high in (("--certificate-margin", m.certificate, 0, 0.5),
                                       ("--period-margin", m.period, 1, 100),
                                       ("--parameter-margin", m.parameter, 0, 10),
                                       ("--stiffness-margin", m.stiffness, 0, 10)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
                raise InputError(f"{flag} must be in [{low:g}, {high:g}], got {value!r}")
        return self


def conditions(scenario: Scenario, settings: TuneSettings) -> Scenario:
    """The scenario as tuned: through the digital link, with the tuning's noise (its first
    seed is the scenario's noise.seed)."""
    return dataclasses.replace(
        scenario, control=dataclasses.replace(scenario.control, sample_period=float(settings.sample_period),
                                              delay_samples=int(settings.delay_samples)),
        noise=dataclasses.replace(scenario.noise, kind=settings.noise)).validate()


def seed_count(settings: TuneSettings) -> int:
    return (len(STIFFNESS_BAND) if settings.stiffness_band else 1) if settings.noise == "none" else settings.seeds


STIFFNESS_BAND = (0, -1, 1)  # --stiffness-band: the i-th seed run at k (1 + 0.99 rho_k)^BAND[i % 3]
BAND_INSIDE = 0.99  # the band's ends just inside Eq. (10)'s M_a = (1 + rho_k) k


def band_stiffness(scenario: Scenario, settings: TuneSettings, i: int) -> float:
    """The plane's stiffness of seed run i: the scenario's, or with --stiffness-band its
    certified band's ends in turn (steps 1-2 bound the stiffness by (1 + rho_k) k)."""
    k = scenario.plane.stiffness
    if not settings.stiffness_band:
        return k
    return k * (1 + BAND_INSIDE * settings.margins.stiffness) ** STIFFNESS_BAND[i % len(STIFFNESS_BAND)]


def seed_runs(scenario: Scenario, settings: TuneSettings) -> list[Scenario]:
    """The runs every constraint must hold over: one per noise seed (one noise-free run, or with
    --stiffness-band one per stiffness), each at its band_stiffness."""
    def run(i: int) -> Scenario:
        return dataclasses.replace(
            scenario, noise=dataclasses.replace(scenario.noise, seed=scenario.noise.seed + i),
            plane=dataclasses.replace(scenario.plane, stiffness=band_stiffness(scenario, settings, i)))
    return [run(i) for i in range(seed_count(settings))]


# --- worker tasks -----------------------------------------------------------------------------

def stability_row(scenario_yaml: str, period_margin: float) -> dict:
    """The loop linearized at its rest (analyze.rest_state) through the link at the scenario's
    control.sample_period S and delay k: |lambda|max at S without the neutral modes (the
    adaptation's equilibrium set, |lambda| = 1 exactly), the largest stable period, its ratio to S."""
    from bounded_force.app.commands import analyze
    from bounded_force.errors import SimulationStopped

    scenario = load_scenario(data=scenario_yaml)
    S, k = scenario.control.sample_period, scenario.control.delay_samples
    continuous = analyze.linearized_setting(scenario)
    try:
        x0 = analyze.rest_state(scenario)
        A = analyze.closed_loop_matrix(continuous, x0)
    except SimulationStopped as err:
        return {"status": "ok", "supported": True, "stable": False, "error": " ".join(str(err).split())}
    except ValueError as err:  # a loop that cannot be linearized here
        return {"status": "ok", "supported": False, "stable": True, "error": " ".join(str(err).split())}
    lam = np.linalg.eigvals(A)
    scale = float(np.max(np.abs(lam)))
    neutral = int(np.sum(np.abs(lam) < analyze.NEUTRAL * scale))
    active = lam[np.abs(lam) >= analyze.NEUTRAL * scale]
    growth = float(np.max(active.real)) if active.size else 0.0
    parts = analyze.plant_and_controller(continuous, x0)
    z = np.linalg.eigvals(analyze.held_loop(parts, S, k))
    z = z[np.argsort(np.abs(z - 1.0))][neutral:]  # the neutral modes stay at 1
    rho = float(np.max(np.abs(z))) if z.size else 0.0
    # where the continuous loop itself grows (round-off in its neutral modes), only what the
    # link adds counts (as analyze.discretization_warning does)
    bound = analyze.max_stable_control_period(parts, k, high=max(0.1, 4 * period_margin * S),
                                              growth=max(float(np.max(lam.real)), 0.0))
    # stable: the continuous loop grows at most GROWTH_TOL (the rest is a point of an
    # equilibrium set, reached to the run's accuracy) and the link adds no growth of its own
    allowed = math.exp(max(growth, 0.0) * S) + 1e-9
    return {"status": "ok", "supported": True, "error": "", "continuous_growth": growth, "neutral_modes": neutral,
            "rho": rho, "bound": bound, "ratio": None if bound is None else bound / S,
            "stable": bool(growth <= GROWTH_TOL and rho <= allowed)}


def tune_task(task: dict) -> dict:
    if task["kind"] == "stability":
        return stability_row(task["yaml"], task["period_margin"])
    return run_scenario_row(task["yaml"])


def _task_id(task: dict) -> str:
    return run_id(json.dumps(task, sort_keys=True))


def _died(reason: str) -> dict:
    return {"status": "failed", "error": f"worker died: {reason}", "supported": True, "stable": False}


class _Runner:
    """The tune's tasks on the driver's ResumableRows (DIR/rows/<id>.json is each one's
    result, named by its content), each submitted as soon as the stage before admits it.
    Background tasks (the report's reference runs: they depend on no trial) run at a lower
    priority from the start, so that a worker the search leaves idle takes one."""

    BACKGROUND = -1  # Dask priority

    def __init__(self, client, folder):
        self.rows = ResumableRows(client, folder, tune_task, on_worker_death=_died)
        self.on_result = None  # called after every run or linearization, executed or reused
        self._background = {}  # tag -> row, or None while it runs
        self._foreground = 0

    @property
    def executed(self) -> int:
        return self.rows.executed

    @property
    def reused(self) -> int:
        return self.rows.reused

    def submit(self, task: dict, tag) -> None:
        self._foreground += 1
        self.rows.submit(_task_id(task), task, tag)

    def submit_background(self, task: dict, tag) -> None:
        self._background[tag] = None
        self.rows.submit(_task_id(task), task, tag, priority=self.BACKGROUND)

    def next_done(self):
        """(tag, row) of the next finished task submitted by submit(), None when none is left
        (background tasks that finish meanwhile are kept for collect())."""
        while self._foreground:
            tag, row, _ = self.rows.next_done()
            if self.on_result:
                self.on_result()
            if tag in self._background:
                self._background[tag] = row
                continue
            self._foreground -= 1
            return tag, row
        return None

    def collect(self) -> dict:
        """Every background task's row, waiting for those still running."""
        while any(row is None for row in self._background.values()):
            tag, row, _ = self.rows.next_done()
            if self.on_result:
                self.on_result()
            self._background[tag] = row
        return dict(self._background)

    def close(self) -> None:
        self.rows.close()


# --- one trial's verdict ------------------------------------------------------------------------

def verdict(certificate: dict, stability: dict | None, rows: list[dict], *, seeds: int, f_d: float,
            t_final: float, margins: Margins, reflex: bool = False) -> dict:
    """Objectives (finite; a missing value is a penalty) and constraints (<= 0 holds)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    c = {}
    ratio = certificate.get("lhs_over_u_M")
    c["certificate"] = 0.0 if ratio is None else (ratio - (1 - margins.certificate)
                                                  if certificate.get("others_hold", True) else max(ratio, 1.0))
    if stability is None:
        c["stability"] = margins.period
    elif not stability.get("supported", True):
        c["stability"] = 0.0
    else:
        r = stability.get("ratio")
        c["stability"] = margins.period if not stability.get("stable") or r is None else margins.period - r
    # over the seeds run; "seeds": the fraction raced out (every value says how far off it is)
    torque = torque_violation(rows)
    c["torque"] = 1.0 if torque is None else torque
    settled = [r for r in ok if number(r, SETTLING_INDEX) is not None]
    c["settling"] = (len(rows) - len(settled)) / len(rows) if rows else 1.0
    finals = [r[FORCE_BAND_INDEX] for r in ok if number(r, FORCE_BAND_INDEX) is not None]  # the last 0.5 s' mean
    c["final_force"] = (max(finals) - FINAL_FORCE_TOL_N) if finals and len(finals) == len(rows) else f_d
    c["reflex"] = reflex_violation(rows, torque_rate=reflex)
    c["orientation"] = orientation_violation(rows)
    c["seeds"] = (seeds - len(rows)) / seeds
    obj = {}
    times = [number(r, SETTLING_INDEX) for r in ok]
    obj["force_settling_time"] = max((t_final if t is None else t) for t in times) if times else t_final
    obj["force_settling_time"] = obj["force_settling_time"] if len(ok) == seeds else t_final
    for key, reduce in (("force_error_l2_ss", np.mean), ("position_error_l2_ts", np.mean),
                        ("peak_contact_force", np.max)):
        values = [number(r, key) for r in ok]
        obj[key] = float(reduce(values)) if values and all(v is not None for v in values) else PENALTY[key]
    return {"objectives": obj, "constraints": c, "feasible": all(v <= 0 for v in c.values()),
            "regulates": all(v <= 0 for k, v in c.items() if k != "certificate"),
            **measured(certificate, stability, rows, f_d=f_d, margins=margins, seeds=seeds, reflex=reflex)}


def reflex_violation(rows: list[dict], *, torque_rate: bool = False) -> float:
    """The fraction of the seed runs in which a reflex the scenario models fired (its
    `reflexes`; the torque-rate one too with torque_rate, tune --reflex), or that have no account
    of them (a failed run) (<= 0 holds)."""
    def fired(r) -> bool:
        every, rate = number(r, "reflexes_fired"), number(r, "reflex_stop")
        if every is None or rate is None:
            return True
        return every - rate > 0 or (torque_rate and rate != 0.0)
    return sum(fired(r) for r in rows) / len(rows) if rows else 1.0


def orientation_violation(rows: list[dict]) -> float:
    """max over the seeds run of the orientation error over the steady state (metrics.SS_START
    to t_f), less 1 degree (<= 0 holds): 0 where no run reports one (no pose task), the whole
    tolerance where some runs do and one does not (it failed)."""
    values = [number(r, ORIENTATION_INDEX) for r in rows]
    known = [v for v in values if v is not None]
    if not known:
        return 0.0
    if len(known) < len(values):
        return ORIENTATION_TOL_DEG
    return max(known) - ORIENTATION_TOL_DEG


def torque_violation(rows: list[dict]) -> float | None:
    """max_i max |u_i| / T_i - 1 over the seeds run (<= 0 holds): known where every run gave
    its peak, or where a run stopped at the limit (budget.stop_at_torque_limit: violated by at
    least its peak); None otherwise (a run failed before any limit)."""
    peaks = [number(r, "peak_u_over_T") for r in rows]
    known = [p for p in peaks if p is not None]
    if known and (len(known) == len(rows) or max(known) >= 1.0):
        return max(known) - 1.0 + 1e-9
    return None


def measured(certificate: dict, stability: dict | None, rows: list[dict], *, f_d: float, margins: Margins,
             seeds: int, reflex: bool = False) -> dict:
    """What a trial's report shows: each constraint's violation (<= 0 holds) only where the
    stage that tests it ran (None elsewhere), the objectives over the seeds run (None where
    none ran, or a seed never settled), the stage reached. Never a stand-in value (the
    optimizer's penalties stay in "objectives" and "constraints")."""
    ok = [r for r in rows if r.get("status") == "ok"]
    tested = {key: None for key in TESTED_AT}
    if certificate.get("lhs_over_u_M") is not None:
        ratio = certificate["lhs_over_u_M"]
        tested["certificate"] = ratio - (1 - margins.certificate) if certificate.get("others_hold", True) \
            else max(ratio, 1.0)
    if stability is not None and stability.get("supported", True):
        r = stability.get("ratio") if stability.get("stable") else None
        tested["stability"] = margins.period - (r or 0.0)  # unstable at S: short of the whole margin
    if rows:
        tested["torque"] = torque_violation(rows)
        tested["reflex"] = reflex_violation(rows, torque_rate=reflex)
        tested["orientation"] = orientation_violation(rows)
        tested["settling"] = sum(number(r, SETTLING_INDEX) is None for r in rows) / len(rows)
        finals = [number(r, FORCE_BAND_INDEX) for r in ok]
        if ok and all(v is not None for v in finals):
            tested["final_force"] = max(finals) - FINAL_FORCE_TOL_N
    shown = {}
    times = [number(r, SETTLING_INDEX) for r in ok]
    shown["force_settling_time"] = max(times) if ok and len(ok) == len(rows) and all(t is not None for t in times) \
        else None
    for key, reduce in (("force_error_l2_ss", np.mean), ("position_error_l2_ts", np.mean),
                        ("peak_contact_force", np.max)):
        values = [number(r, key) for r in ok]
        shown[key] = float(reduce(values)) if values and all(v is not None for v in values) else None
    if not certificate:
        stage = "not built"
    elif stability is None:
        stage = "certificate"
    elif not rows:
        stage = "linearization"
    else:
        stage = "all seeds" if len(rows) >= seeds else "raced seeds"
    return {"measured": shown, "tested": tested, "stage": stage, "seeds_run": len(rows)}


# --- the search -------------------------------------------------------------------------------

def _sampler(seed: int):
    """Seeded multivariate TPE; infeasible trials are ranked by their summed violations
    (trial.set_constraint). Its "multivariate is experimental" warning is not the user's."""
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=8)


def trial_run(scenario: Scenario) -> Scenario:
    """A trial's run: stopped once a commanded torque reaches its limit (it cannot be admissible)."""
    return dataclasses.replace(scenario, budget=dataclasses.replace(scenario.budget, stop_at_torque_limit=True))


class _Batch:
    """One batch of (scenario or None, info) in flight: stages 1-3, each stage only for the
    trials the one before admits, each trial's next task submitted as soon as the one before
    it ends: the linearization, the raced seeds one by one, the other seeds. Tags are
    (key, kind, trial, seed, stage); `going` counts the tasks in flight per stage (shared)."""

    def __init__(self, key: int, runner, space, settings: TuneSettings, candidates: list, f_d: float,
                 going: dict):
        self.key, self.runner, self.settings, self.f_d, self.going = key, runner, settings, f_d, going
        self.records = []
        for scenario, info in candidates:
            rec = {"info": info, "scenario": scenario, "certificate": {}, "stability": None, "rows": [], "runs": []}
            if scenario is not None:
                rec["certificate"] = space.certificate(scenario)
                rec["runs"] = seed_runs(scenario, settings)
            self.records.append(rec)
        self.built = [r for r in self.records if r["scenario"] is not None]
        self.seed_rows = [{} for _ in self.built]
        self.pending = 0
        for i, rec in enumerate(self.built):
            self._submit({"kind": "stability", "yaml": dump_scenario(rec["scenario"]),
                          "period_margin": settings.margins.period}, "stability", i, 0, "linearization")

    def _submit(self, task: dict, kind: str, i: int, j: int, stage: str) -> None:
        self.runner.submit(task, (self.key, kind, i, j, stage))
        self.going[stage] += 1
        self.pending += 1

    def _seeds(self, i: int, seeds: range) -> None:
        for j in seeds:
            self._submit({"kind": "run", "yaml": dump_scenario(trial_run(self.built[i]["runs"][j]))}, "run", i, j,
                         "raced seeds" if j < RACE_SEEDS else "other seeds")

    def on_done(self, kind: str, i: int, j: int, stage: str, row: dict) -> None:
        self.going[stage] -= 1
        self.pending -= 1
        runs = self.built[i]["runs"]
        raced = min(RACE_SEEDS, len(runs))
        if kind == "stability":
            self.built[i]["stability"] = row
            if row.get("stable", False):
                self._seeds(i, range(1))
            return
        self.seed_rows[i][j] = row
        # the raced seeds one at a time, the next only after an admissible one; then the rest at once
        if j < raced and admissible(row, self.f_d):
            self._seeds(i, range(j + 1, j + 2) if j + 1 < raced else range(raced, len(runs)))

    def finish(self, t_final: float) -> list[dict]:
        for rec, rows in zip(self.built, self.seed_rows):
            rec["rows"] = [rows[j] for j in sorted(rows)]
        seeds = seed_count(self.settings)
        for rec in self.records:
            rec.update(verdict(rec["certificate"], rec["stability"], rec["rows"], seeds=seeds, f_d=self.f_d,
                               t_final=t_final, margins=self.settings.margins, reflex=self.settings.reflex))
        return self.records


def _report(progress, records, settings, runner, stage: str) -> None:
    """progress(trials done, trials, feasible, stage=, runs=), where progress is given."""
    if progress:
        progress(len(records), settings.trials, sum(r["feasible"] for r in records), stage=stage,
                 runs=runner.executed + runner.reused)


IN_FLIGHT = 2  # batches asked ahead: the next one's tasks fill the workers while one finishes


REFINE_STAGE = "step 9: the start trials' stiffness adaptation"
REFINE_KEEP_N = FINAL_FORCE_TOL_N / 2  # a start whose own offset is within half the band stays as it is


def refine_starts(space, settings: TuneSettings, runner, starts: list[dict], *,
                  progress=None) -> tuple[list[dict], list[dict]]:
    """Step 9 on the start trials (tune_space.GsfSpace.refined): first each start as designed
    linearized through the link (the search reuses the row where the start stays as it is); then,
    for the stable ones, the grid of stiffness adaptation factors run at once, as the start's first
    seed run (the tuning's link and noise; the noise moves the offset: Eq. 8 integrates the noisy
    velocity against Y_e). Returns the start trials refined, and what each grid measured (for
    the report). A space without the step (the baselines), an unstable start or
    --no-start-refinement leaves them as they are."""
    import optuna

    def scenario_of(params):
        return space.suggest(optuna.trial.FixedTrial(params))[0]

    grids = [space.refinement_grid(p) if settings.start_refinement else [] for p in starts]
    if progress and any(grids):
        runner.on_result = lambda: _report(progress, [], settings, runner, REFINE_STAGE)
        _report(progress, [], settings, runner, REFINE_STAGE)
    designed = [scenario_of(p) if g else None for p, g in zip(starts, grids)]
    pending = 0
    for i, sc in enumerate(designed):
        if sc is not None:
            runner.submit({"kind": "stability", "yaml": dump_scenario(sc), "period_margin": settings.margins.period},
                          ("refine-stability", i, 0))
            pending += 1
    stable = [False] * len(starts)
    for _ in range(pending):
        (_, i, _), row = runner.next_done()
        stable[i] = bool(row.get("stable", False))
    grids = [g if ok else [] for g, ok in zip(grids, stable)]
    offsets = [[None] * len(g) for g in grids]
    for i, (params, grid) in enumerate(zip(starts, grids)):
        for j, x in enumerate(grid):
            scenario = scenario_of({**params, GAMMA_E: x})
            if scenario is None:
                continue
            run = seed_runs(scenario, settings)[0]
            runner.submit({"kind": "run", "yaml": dump_scenario(trial_run(run))}, ("refine", i, j))
            offsets[i][j] = "running"
    while any("running" in o for o in offsets):
        (_, i, j), row = runner.next_done()
        offsets[i][j] = number(row, "final_force_offset") if row.get("status") == "ok" else None
    runner.on_result = None
    refined = [space.refined(p, g, o, keep_within=REFINE_KEEP_N) if g else p for p, g, o in zip(starts, grids, offsets)]
    account = [{"start": i, "factor": 10.0 ** p[GAMMA_E], "refined": 10.0 ** r[GAMMA_E],
                "grid": [10.0 ** x for x in g], "offsets_N": o}
               for i, (p, r, g, o) in enumerate(zip(starts, refined, grids, offsets)) if g]
    return refined, account


def search(space, settings: TuneSettings, runner, *, starts: list[dict], progress=None,
           started: float | None = None) -> list[dict]:
    """The seeded optimizer's trials in batches of BATCH, until `trials` or the time limit.
    IN_FLIGHT batches run at once: batch b + IN_FLIGHT is asked right after batch b is told,
    so the asks and tells come in a fixed order (the search does not depend on timing) and
    the workers never wait for a batch's last task."""
    import optuna

    study = optuna.create_study(directions=["minimize"] * len(OBJECTIVES), sampler=_sampler(settings.seed))
    for params in starts:
        study.enqueue_trial(params)
    f_d = float(np.linalg.norm(space.scenario.f_d))
    t_final = space.scenario.t_final
    start, records, asked, told = started or time.perf_counter(), [], 0, 0  # the limit counts from tune's start
    going = {"linearization": 0, "raced seeds": 0, "other seeds": 0}  # tasks in flight
    in_flight = collections.deque()  # (trials, batch), oldest first

    def report(stage=None):
        running = ", ".join(f"{name} {count}" for name, count in going.items() if count) or "done"
        _report(progress, records, settings, runner,
                stage or f"trials {len(records) + 1}-{min(asked, settings.trials)}: {running}")

    def launch() -> None:
        nonlocal asked
        trials = [study.ask() for _ in range(min(BATCH, settings.trials - asked))]
        asked += len(trials)
        in_flight.append((trials, _Batch(asked, runner, space, settings, [space.suggest(t) for t in trials], f_d,
                                         going)))

    def may_launch() -> bool:
        elapsed = time.perf_counter() - start
        # no batch that would end past the limit (at the mean batch's pace so far)
        return asked < settings.trials and not (told and elapsed + elapsed / told > settings.time_limit_s)

    runner.on_result = report
    report("certificates")
    while len(in_flight) < IN_FLIGHT and may_launch():
        launch()
    by_key = {batch.key: batch for _, batch in in_flight}
    while in_flight:
        trials, oldest = in_flight[0]
        while oldest.pending:
            (key, *where), row = runner.next_done()
            by_key[key].on_done(*where, row)
        in_flight.popleft()
        for trial, rec in zip(trials, oldest.finish(t_final)):
            rec["number"], rec["params"] = trial.number, dict(trial.params)
            for key in CONSTRAINTS:
                trial.set_constraint(key, float(rec["constraints"][key]))
            study.tell(trial, [rec["objectives"][k] for k in OBJECTIVES])
            records.append(rec)
        told += 1
        if may_launch():
            launch()
            by_key[in_flight[-1][1].key] = in_flight[-1][1]
        report("the next batch")
    runner.on_result = None
    return records


def pareto_front(records: list[dict]) -> list[dict]:
    def dominates(a, b):
        x, y = [a["objectives"][k] for k in OBJECTIVES], [b["objectives"][k] for k in OBJECTIVES]
        return all(p <= q for p, q in zip(x, y)) and any(p < q for p, q in zip(x, y))
    return [r for r in records if not any(dominates(o, r) for o in records if o is not r)]


def choose(records: list[dict], key: str = "feasible") -> tuple[dict | None, list[dict], str]:
    """The choice rule over the records that meet `key`: (chosen, their front, why)."""
    pool = [r for r in records if r[key]]
    front = pareto_front(pool)
    if not front:
        return None, [], ""
    best = min(r["objectives"]["force_error_l2_ss"] for r in front)
    near = [r for r in front if r["objectives"]["force_error_l2_ss"] <= STEADY_RATIO * best + 1e-12]
    chosen = min(near, key=lambda r: (r["objectives"]["force_settling_time"], r["objectives"]["peak_contact_force"]))
    why = (f"the fastest worst-seed settling ({chosen['objectives']['force_settling_time']:.3f} s) among the "
           f"{len(near)} of {len(front)} front point(s) whose mean steady force error is at most {STEADY_RATIO:g} x "
           f"the front's best ({best:.4g} N): settling is what the gains buy, the steady error is what they must "
           f"not give up")
    return chosen, front, why


def tune(*, scenario: Scenario, out, settings: TuneSettings | None = None, workers: int | None = None,
         scheduler: str | None = None, client=None, progress=None) -> dict:
    """Tunes scenario.controller (see module) and writes `out` (resumable). progress(done,
    total, feasible, stage=, runs=) at the start, after every run or linearization and after
    each batch of trials. Returns the summary, the exit code (0: a
    tuning meets every constraint, 1: none does) and a text line."""
    settings = (settings or TuneSettings()).validate()
    engine.check_scheduler(scheduler)
    tuned_conditions = conditions(scenario, settings)
    space = make_space(tuned_conditions, settings.margins, settings.pinned)
    for warning in getattr(space, "warnings", ()):  # a user's declaration the search cannot act on
        print(f"bounded-force tune: warning: {warning}", file=sys.stderr, flush=True)
    start = time.perf_counter()
    # the engine first: a cluster or scheduler that fails leaves no folder
    with engine.open_client(client=client, workers=workers, tasks=4 * BATCH, scheduler=scheduler) as c, \
            ResumableFolder(out, command="tune") as folder, contextlib.closing(_Runner(c, folder)) as runner:
        submit_reference(runner, tuned_conditions, settings)
        starts, refinement = refine_starts(space, settings, runner, space.initial(), progress=progress)
        records = search(space, settings, runner, starts=starts, progress=progress, started=start)
        if progress:
            runner.on_result = lambda: _report(progress, records, settings, runner,
                                               "the scenario's gains, for the report")
        chosen, front, why = choose(records)
        uncertified, _, why_uncertified = choose([r for r in records if not r["feasible"]], "regulates")
        reference = reference_runs(runner, space, tuned_conditions, settings, chosen or uncertified)
        summary = write_outputs(folder, space=space, settings=settings, records=records, chosen=chosen, front=front,
                                why=why, uncertified=uncertified, why_uncertified=why_uncertified,
                                reference=reference, refinement=refinement, wall_s=time.perf_counter() - start,
                                runs={"executed": runner.executed, "reused": runner.reused})
    wall = time.perf_counter() - start
    found = chosen is not None
    line = (f"wrote {folder.out}/ ({'tuned.yaml, ' if found else 'no tuned.yaml: no trial meets every constraint; '}"
            f"report.md, trials.parquet, pareto.png; {len(records)} trials, {runner.executed} runs and "
            f"linearizations, {runner.reused} reused) in {wall:.1f} s")
    if not found and hasattr(space, "box"):
        cause = physical_cause(space, records, float(np.linalg.norm(tuned_conditions.f_d)))
        if cause:
            line += f"; {cause}"
    return {"summary": summary, "out": folder.out, "exit_code": 0 if found else 1, "line": line}


def physical_cause(space, records: list[dict], f_d: float) -> str | None:
    """Why no GSF trial met every constraint, in the arm's terms: the certified trial closest to
    f_d (its mean over the last 0.5 s), its binding joint in Eq. (38n) (the smallest margin), that
    joint's limit, and what takes it: the gravity bound B_g (of the stated set or the rule), the
    orientation and null-space terms, and at the tool the contact term M_a M_e against P, F and D."""
    certified = [r for r in records if r.get("scenario") is not None and r["constraints"]["certificate"] <= 0
                 and r["tested"].get("final_force") is not None]
    if not certified:
        return None
    best = min(certified, key=lambda r: r["tested"]["final_force"])
    p = best["scenario"].gsf
    ad = adaptation(p, space.robot, space.plane, best["scenario"].uncertainty)
    r = ad.num_gravity
    B_g = check_tuning.gravity_bound(space.robot, ad, ad.M_a, space.box)
    lhs, rhs = check_tuning.eq38_sides(p, space.T, robot=space.robot, plane=space.plane, pose=space.pose,
                                       uncertainty=best["scenario"].uncertainty, box=space.box)
    finite = np.isfinite(rhs)
    j = int(np.flatnonzero(finite)[np.argmin((rhs - lhs)[finite])])
    U_o, B_N = check_tuning.orientation_and_null_bounds(p, space.robot, space.pose)
    contact = float(np.linalg.norm(np.asarray(ad.M_a[r:]) * np.asarray(p.M_e)))
    off = best["tested"]["final_force"] + FINAL_FORCE_TOL_N
    source = ("Table 1's bounds" if space.robot.is_paper_arm else "the stated uncertainty set"
              if best["scenario"].uncertainty.kind == "stated" else "tune's step-1 rule")
    return (f"the closest certified trial ({best['number']}) holds a mean force {off:.2f} N off {f_d:.4g} N; joint "
            f"{j + 1} binds Eq. (38): of T_{j + 1} = {space.T[j]:.4g} N m the gravity bound B_g ({source}) takes "
            f"{B_g[j]:.3g} and the orientation and posture terms {U_o + B_N:.3g}, which leaves {rhs[j]:.3g} N at the "
            f"tool, {contact:.3g} N of it the contact term M_a M_e: {max(rhs[j] - contact, 0):.3g} N for P, F and D")


def reference_tasks(tuned_conditions: Scenario, settings: TuneSettings) -> list[tuple[str, dict]]:
    """The report's reference: the scenario's own gains (Table 1's for the GSF) on the same
    runs as every trial, noise-free in continuous time (the paper's setting), and its
    linearization; (name, task) each, run in full (no stop at the torque limit)."""
    tasks = [("reference", {"kind": "run", "yaml": dump_scenario(s)}) for s in seed_runs(tuned_conditions, settings)]
    tasks.append(("reference_continuous", {"kind": "run",
                                           "yaml": dump_scenario(without_noise_or_link(tuned_conditions))}))
    tasks.append(("reference_stability", {"kind": "stability", "yaml": dump_scenario(tuned_conditions),
                                          "period_margin": settings.margins.period}))
    return tasks


def submit_reference(runner, tuned_conditions: Scenario, settings: TuneSettings) -> None:
    """The reference's tasks in the background from the start (they depend on no trial)."""
    for k, (name, task) in enumerate(reference_tasks(tuned_conditions, settings)):
        runner.submit_background(task, ("reference", k, name))


def reference_runs(runner, space, tuned_conditions: Scenario, settings: TuneSettings, chosen: dict | None) -> dict:
    """The reference's rows (submit_reference), and the chosen point noise-free in continuous time."""
    f_d = float(np.linalg.norm(tuned_conditions.f_d))
    done = runner.collect()
    out = {"reference": [], "reference_continuous": [], "reference_stability": []}
    for k, (name, _) in enumerate(reference_tasks(tuned_conditions, settings)):
        out[name].append(done[("reference", k, name)])
    if chosen is not None:  # the search is over: this is the one foreground task left
        runner.submit({"kind": "run", "yaml": dump_scenario(without_noise_or_link(chosen["scenario"]))},
                      ("chosen_continuous", 0))
        _, row = runner.next_done()
        out["chosen_continuous"] = [row]
    out["reference_stability"] = out["reference_stability"][0]
    out["reference_certificate"] = space.certificate(tuned_conditions)
    out["reference_verdict"] = verdict(out["reference_certificate"], out["reference_stability"], out["reference"],
                                       seeds=len(out["reference"]), f_d=f_d, t_final=tuned_conditions.t_final,
                                       margins=settings.margins, reflex=settings.reflex)
    return out
