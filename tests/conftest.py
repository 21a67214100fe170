import contextlib
import io
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest


def child_processes(pid: int) -> list[int]:
    """A process's children (of every thread: a child belongs to the thread that forked
    it), less multiprocessing's resource tracker."""
    def tracker(k):
        try:
            return b"multiprocessing.resource_tracker import main" in Path(f"/proc/{k}/cmdline").read_bytes()
        except OSError:
            return False
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
        kids = [int(c) for t in tasks for c in (t / "children").read_text().split()]
    except OSError:
        return []
    return [k for k in kids if not tracker(k)]



def worker_processes(pid: int) -> list[int]:
    """The worker processes among a process's children (multiprocessing's spawned ones;
    not a short-lived helper or a zombie, whose command line is empty)."""
    def is_worker(k):
        try:
            return b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()
        except OSError:
            return False
    return [k for k in child_processes(pid) if is_worker(k)]


def random_regular_configurations(n, seed=0):
    """Random q away from the singularities (|sin q3| and the shoulder radius large)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(-np.pi, np.pi, 3)
        if abs(np.sin(q[2])) < 0.1 or abs(np.sin(q[1]) + np.sin(q[1] + q[2])) < 0.1:
            continue
        out.append(q)
    return out


@pytest.fixture(scope="module")
def arm():
    from pydrake.systems.framework import DiagramBuilder
    from bounded_force.diagrams.arm_plant import add_arm_and_plane

    builder = DiagramBuilder()
    handles = add_arm_and_plane(builder)
    diagram = builder.Build()
    return handles, diagram


@pytest.fixture(scope="session")
def paper_gsf_run():
    """The noise-free paper scenario with the GSF controller, 5 s (shared by tests)."""
    from bounded_force.app.experiment import run
    from bounded_force.diagrams.scenario import load_scenario

    return run(scenario=load_scenario(), keep_step_logs=True)


def paper_run(**changes):
    import dataclasses

    from bounded_force.app.experiment import run
    from bounded_force.diagrams.scenario import load_scenario

    base = load_scenario()
    noise = changes.pop("noise", None)
    if noise is not None:
        changes["noise"] = dataclasses.replace(base.noise, **noise)
    return run(scenario=dataclasses.replace(base, **changes).validate(), keep_step_logs=True)


@pytest.fixture(scope="session")
def paper_ref17_run():
    return paper_run(controller="ref17")


@pytest.fixture(scope="session")
def paper_gsf_noise_run():
    return paper_run(noise=dict(kind="white"))


@pytest.fixture(scope="session")
def client():
    """One embedded Dask cluster per pytest worker, shared by every test that runs on it."""
    from bounded_force.app.batch.engine import open_client

    with open_client(workers=1, tasks=1) as c:  # one per pytest worker: two on CI's two cores
        yield c


def cli_in_process(*args, cwd=None):
    """`bounded-force ARGS` run by main() in this process (no interpreter and Drake start),
    with its exit code and its standard output and error, like subprocess.run's result."""
    from bounded_force.app.cli import main

    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main([str(a) for a in args])
    finally:
        os.chdir(here)
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())
