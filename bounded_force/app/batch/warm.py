"""Compiles every numba kernel once into its on-disk cache (`make test` and `make reproduce`
run this first), so that the test and Dask worker processes load the kernels instead of each
compiling them at the same time on a fresh checkout.

    python -m bounded_force.app.batch.warm
"""

import time

import numpy as np


def warm() -> float:
    """Calls each compiled kernel once on the paper's arm; returns the seconds it took."""
    start = time.perf_counter()
    from bounded_force.diagrams.controllers import make_controller
    from bounded_force.diagrams.scenario import load_scenario

    scenario = load_scenario(overrides=["controller=osc"])
    robot = scenario.robot_model()
    q = np.asarray(scenario.q0, dtype=float)
    state = np.concatenate([q, np.zeros(len(q))])
    make_controller(scenario, robot).task_force(state, np.zeros(3), 0.0)  # chain model, the shared law
    gsf = make_controller(load_scenario(), robot)
    gsf.compute(q, np.zeros(len(q)), np.zeros(3), gsf.adaptation.phi0())  # the GSF law
    gsf.compute_batch(q, np.zeros(len(q)), np.zeros(3), gsf.adaptation.phi0())  # and its batch
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"numba kernels ready in {warm():.1f} s")
