"""The baselines' shared explicit-force law (systems/explicit_force.py's docstring) compiled
with numba on the arm's closed form (chain_model), so that a baseline costs one compiled call
per evaluation besides the plant's mass matrix: F, tau* = J^T F + g_hat, and J M^-1 for the QP."""

from __future__ import annotations

import numpy as np
from numba import njit

from bounded_force.chain_model import packed_terms
from bounded_force.systems.gsf_generic_law import inverse3


@njit(cache=True)
def explicit_force_terms(q, qdot, f_m, z, M, chain_floats, chain_ints, theta_g, law):
    """F (3), tau* (3), g_hat (3), J (3 x 3), J M^-1 (3 x 3), n . (f_d - f_m), det J, whether
    |tau*| <= T at every joint and whether |qdot| < v_max at every joint. law rows: x_d, f_d,
    n, K_p, K_d, (K_Pf, K_If, v_max), T."""
    x, J, G = packed_terms(q, chain_floats, chain_ints)
    x_d, f_d, n, K_p, K_d = law[0], law[1], law[2], law[3], law[4]
    K_Pf, K_If, v_max, T = law[5, 0], law[5, 1], law[5, 2], law[6]
    g_hat = G @ theta_g  # g_hat(q) = G(q) theta_hat_g(0)
    Minv, _ = inverse3(M)
    JMinv = J @ Minv
    Lambda, _ = inverse3(JMinv @ J.T)  # (J M^-1 J^T)^-1
    _, det = inverse3(J)
    xdot = J @ qdot
    e = x_d - x
    e_t = e - n * (n[0] * e[0] + n[1] * e[1] + n[2] * e[2])  # S (x_d - x), S = I - n n^T
    force_error = n[0] * (f_d[0] - f_m[0]) + n[1] * (f_d[1] - f_m[1]) + n[2] * (f_d[2] - f_m[2])
    F = Lambda @ (K_p * e_t - K_d * xdot) + f_d + n * (K_Pf * force_error + K_If * z)
    tau_star = J.T @ F + g_hat
    inside, slow = True, True
    for i in range(3):
        inside = inside and abs(tau_star[i]) <= T[i]
        slow = slow and abs(qdot[i]) < v_max
    return F, tau_star, g_hat, J, JMinv, force_error, det, inside, slow

