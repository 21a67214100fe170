"""The GSF law, Eqs. (7)-(9) and (49), for any arm of n revolute joints and the 3-D position
task, compiled with numba on the arm's closed form (chain_model): the one law the
simulation, the logs' recompute and the tests use.

With x(q), J(q) (3 x n) and G(q) (n x r) of the arm, and w = xdot + eps (s_P + s_F):

    u_x      = -s_P(K_P xbar) - s_F(K_F fbar) - s_D(K_D xdot) + F_e theta_e         (7), (49)
    u        = J^T u_x + G theta_g                       (J^T Y_x theta, Y_x = [J^-T G, F_e])
    phi_dot  = -Gamma [G^T J^+ w ; F_e^T w]                                           (8)
    theta    = s_a(phi)                                                               (9)

J^+ = J^T (J J^T)^-1 is J^-1 on a square J (the paper's case, n = 3): then this is the
paper's law term for term. For n > 3 (a redundant arm) the gravity stays in joint space and
J^+ is the least-norm inverse: what the paper does not prove (docs/model.md §3).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bounded_force.chain_model import packed_terms
from bounded_force.compiled import cholesky, cholesky_solve, sigma_s

# Codes the law returns: the caller raises (too fast) or checks sigma_min(J) exactly (near singular).
OK, NEAR_SINGULAR, TOO_FAST = 0, 1, 2
DET_JJT_MIN = 1e-12  # det(J J^T) below it: check sigma_min(J) exactly (det J = 1e-6 on a square J)

# Rows of the law's table (3 columns each: one per task axis).
LAW_ROWS = ("x_d", "f_d", "K_P", "L_P", "M_P", "K_F", "L_F", "M_F", "K_D", "M_D", "L_e", "M_e", "normal", "origin")
# Its scalars.
SCALARS = ("epsilon", "max_joint_speed", "ideal_force_stiffness")


@njit(cache=True)
def gsf_terms(state, f_e, phi, chain_floats, chain_ints, law, adaptation, basis, scalars, out):
    """out = [u (n), phi_dot (p)] at (q, qdot) = state, and a code (OK, NEAR_SINGULAR,
    TOO_FAST). law: LAW_ROWS; adaptation: rows L_a, M_a, Gamma; basis: G's columns to the
    parameters' (identity, or the paper's map); scalars: SCALARS (an ideal force stiffness
    > 0: f_e is the ideal sensor's, k delta (-n) at x, and the input f_e is unread)."""
    n = chain_ints[0]
    v_max = scalars[1]
    for j in range(n):
        if not abs(state[n + j]) < v_max:
            return TOO_FAST
    x, J, G = packed_terms(state[:n], chain_floats, chain_ints)
    return law_at(x, J, G, state[n:2 * n], f_e, phi, law, adaptation, basis, scalars, out)


@njit(cache=True)
def law_at(x, J, G, qdot, f_e, phi, law, adaptation, basis, scalars, out):
    """gsf_terms given x, J and G."""
    m, n = J.shape
    p = phi.shape[0]
    r = p - m
    epsilon, ideal_k = scalars[0], scalars[2]
    normal, origin = law[12], law[13]
    x_pe3 = 0.0  # (40)
    for i in range(m):
        x_pe3 += normal[i] * (x[i] - origin[i])
    f = np.empty(m)
    for i in range(m):
        f[i] = -ideal_k * max(-x_pe3, 0.0) * normal[i] if ideal_k > 0.0 else f_e[i]
    fe = np.zeros(m)  # F_e of (49): diag(0, -sigma_e2(x_pe3), sigma_e3(x_pe3)) inside
    if x_pe3 < 0:
        fe[1] = -sigma_s(x_pe3, law[10, 1], law[11, 1])
        fe[2] = sigma_s(x_pe3, law[10, 2], law[11, 2])
    theta = np.empty(p)
    for k in range(p):
        theta[k] = sigma_s(phi[k], adaptation[0, k], adaptation[1, k])  # (9), (48)
    u_x = np.empty(m)
    w = np.empty((m, 1))
    for i in range(m):
        xdot = 0.0
        for j in range(n):
            xdot += J[i, j] * qdot[j]
        s_P = sigma_s(law[2, i] * (x[i] - law[0, i]), law[3, i], law[4, i])  # (45)
        s_F = sigma_s(law[5, i] * (f[i] - law[1, i]), law[6, i], law[7, i])  # (46)
        s_D = min(max(law[8, i] * xdot, -law[9, i]), law[9, i])  # (47), (42)
        u_x[i] = -s_P - s_F - s_D + fe[i] * theta[r + i]  # (7)
        w[i, 0] = xdot + epsilon * (s_P + s_F)
    Gb = G @ basis  # n x r, in the parameters' basis
    for j in range(n):  # u = J^T u_x + G theta_g
        acc = 0.0
        for i in range(m):
            acc += J[i, j] * u_x[i]
        for k in range(r):
            acc += Gb[j, k] * theta[k]
        out[j] = acc
    L, det = cholesky(J @ J.T)
    if det > 0.0:
        z = J.T @ cholesky_solve(L, w)  # J^+ w
        for k in range(r):  # (8): -Gamma G^T J^+ w
            acc = 0.0
            for j in range(n):
                acc += Gb[j, k] * z[j, 0]
            out[n + k] = -adaptation[2, k] * acc
    for i in range(m):  # (8): -Gamma F_e^T w
        out[n + r + i] = -adaptation[2, r + i] * fe[i] * w[i, 0]
    return NEAR_SINGULAR if det < DET_JJT_MIN else OK


@njit(cache=True)
def gsf_batch(states, forces, phis, chain_floats, chain_ints, law, adaptation, basis, scalars, u, theta):
    """u (N x n) and theta_hat (N x p) of gsf_terms at N samples (the logs' recompute)."""
    n = chain_ints[0]
    p = phis.shape[1]
    out = np.empty(n + p)
    for i in range(states.shape[0]):
        x, J, G = packed_terms(states[i, :n], chain_floats, chain_ints)
        law_at(x, J, G, states[i, n:2 * n], forces[i], phis[i], law, adaptation, basis, scalars, out)
        u[i] = out[:n]
        for k in range(p):
            theta[i, k] = sigma_s(phis[i, k], adaptation[0, k], adaptation[1, k])
