"""The baselines' shared explicit-force law (systems/explicit_force.py's docstring) compiled
with numba on the arm's closed form (chain_model, its mass matrix included), for any n: F,
tau* = J^T F + g_hat, and J M^-1 for the QP, in one compiled call per evaluation."""

from __future__ import annotations

import numpy as np
from numba import njit

from bounded_force.chain_model import packed_mass_matrix, packed_terms
from bounded_force.compiled import cholesky, cholesky_solve
from bounded_force.systems.gsf_law import DET_JJT_MIN

# Rows of the law's table: x_d, f_d, n, K_p, K_d (3 columns each), then (K_Pf, K_If, v_max).
LAW_ROWS = ("x_d", "f_d", "normal", "K_p", "K_d", "K_Pf, K_If, v_max")


@njit(cache=True)
def explicit_force_terms(state, f_m, z, chain_floats, chain_ints, inertials, theta_g, law, T):
    """F (3), tau* (n), g_hat (n), J M^-1 (3 x n), n . (f_d - f_m), whether J is near singular
    (det J J^T < DET_JJT_MIN), whether |tau*| <= T at every joint and whether |qdot| < v_max."""
    n = chain_ints[0]
    q, qdot = state[:n], state[n:2 * n]
    x, J, G = packed_terms(q, chain_floats, chain_ints)
    M = packed_mass_matrix(q, chain_floats, chain_ints, inertials)
    x_d, f_d, normal, K_p, K_d = law[0], law[1], law[2], law[3], law[4]
    K_Pf, K_If, v_max = law[5, 0], law[5, 1], law[5, 2]
    g_hat = G @ theta_g  # g_hat(q) = G(q) theta_hat_g(0)
    L_M, _ = cholesky(M)
    MinvJt = cholesky_solve(L_M, np.ascontiguousarray(J.T))  # M^-1 J^T
    JMinv = np.ascontiguousarray(MinvJt.T)
    L_L, _ = cholesky(J @ MinvJt)  # Lambda = (J M^-1 J^T)^-1
    _, det = cholesky(J @ J.T)
    xdot = J @ qdot
    e = x_d - x
    e_t = e - normal * (normal[0] * e[0] + normal[1] * e[1] + normal[2] * e[2])  # S (x_d - x), S = I - n n^T
    force_error = normal[0] * (f_d[0] - f_m[0]) + normal[1] * (f_d[1] - f_m[1]) + normal[2] * (f_d[2] - f_m[2])
    v = np.empty((3, 1))
    for i in range(3):
        v[i, 0] = K_p[i] * e_t[i] - K_d[i] * xdot[i]
    F = cholesky_solve(L_L, v)[:, 0] + f_d + normal * (K_Pf * force_error + K_If * z)
    tau_star = J.T @ F + g_hat
    inside, slow = True, True
    for i in range(n):
        inside = inside and abs(tau_star[i]) <= T[i]
        slow = slow and abs(qdot[i]) < v_max
    return F, tau_star, g_hat, JMinv, force_error, det < DET_JJT_MIN, inside, slow
