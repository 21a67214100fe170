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


def refusal(path=None, overrides=()) -> str:
    """The error of loading scenario `path` (the paper's: None) with `overrides`, asserted to be
    an InputError of one line: what a bad scenario field must raise."""
    from bounded_force.diagrams.scenario import load_scenario
    from bounded_force.errors import InputError

    with pytest.raises(InputError) as err:
        load_scenario(path, overrides=list(overrides)) if path is not None else load_scenario(overrides=list(overrides))
    assert "\n" not in str(err.value), str(err.value)
    return str(err.value)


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


def chain_urdf(num_joints: int, seed: int = 0) -> str:
    """A serial arm of num_joints revolute joints (axes alternating z, x, y, tilted), seeded
    random link offsets, masses and centres of mass, each joint actuated with an effort limit,
    and a "tool" frame with the 1 cm contact sphere: any n for the n-joint tests."""
    rng = np.random.default_rng(seed)
    axes = ["0 0 1", "1 0 0", "0 1 0", "0.6 0.8 0", "0 0.6 0.8"]
    links, joints = ['<link name="base"/>'], []
    for j in range(1, num_joints + 1):
        m = rng.uniform(0.5, 5.0)
        c = rng.uniform(-0.05, 0.05, 3) + [0, 0, -0.1]
        links.append(f'<link name="link{j}"><inertial><origin xyz="{c[0]:.4f} {c[1]:.4f} {c[2]:.4f}"/>'
                     f'<mass value="{m:.3f}"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/>'
                     f'</inertial></link>')
        offset = rng.uniform(-0.05, 0.05, 3) + ([0, 0, 0] if j == 1 else [0.05, 0, -0.25])
        parent = "base" if j == 1 else f"link{j - 1}"
        joints.append(f'<joint name="joint{j}" type="revolute"><parent link="{parent}"/><child link="link{j}"/>'
                      f'<origin xyz="{offset[0]:.4f} {offset[1]:.4f} {offset[2]:.4f}" rpy="0 0 0"/>'
                      f'<axis xyz="{axes[(j - 1) % len(axes)]}"/>'
                      f'<limit lower="-3.14" upper="3.14" effort="100" velocity="10"/></joint>'
                      f'<transmission name="t{j}"><type>transmission_interface/SimpleTransmission</type>'
                      f'<joint name="joint{j}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>'
                      f'<actuator name="m{j}"/></transmission>')
    links.append('<link name="tool"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>')
    joints.append(f'<joint name="tool_joint" type="fixed"><parent link="link{num_joints}"/><child link="tool"/>'
                  f'<origin xyz="0.02 0.01 -0.3"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="chain">' + "".join(links + joints) + "</robot>\n"


@pytest.fixture(scope="session")
def readme_controller(tmp_path_factory):
    """The README's user-controller example, written as my_controllers.py in a fresh folder."""
    import re

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = re.search(r"<!-- user-controller-example -->\n```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 26
    path = tmp_path_factory.mktemp("user") / "my_controllers.py"
    path.write_text(code)
    return path
