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
    from bounded_force.chain_model import chain_model
    from bounded_force.systems.torque_sampler import sample

    chain = chain_model(robot)  # the real arms' kernels: the pose, its IK, the link's sample
    x, R, _, _ = chain.pose_terms(q)
    chain.inverse_kinematics(x, q, R)
    chain.rotations(q[None])
    chain.positions(q[None])
    n = len(q)
    sample(np.zeros(n), np.zeros(1 + n), np.zeros(n), np.r_[np.zeros(3 * n), -1.0], 1, np.ones(n), True, 1e-3,
           1000.0, 0.0)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"numba kernels ready in {warm():.1f} s")
