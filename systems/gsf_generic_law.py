"""The GSF law, Eqs. (7)-(9) and (49), for any arm given x, J and G(q) (chain_model), compiled
with numba: the generic path's hot loop (the same equations as
GsfAdaptiveController.compute_generic, tested equal to 1e-10)."""

from __future__ import annotations

import numpy as np
from numba import njit

from bounded_force.chain_model import packed_terms


@njit(cache=True)
def _sigma_s(s, L, M):
    """sigma_s (Eqs. 43-44) of one value."""
    if M == 0.0:
        return 0.0
    W = M - L
    if s > L:
        return L + W * np.tanh((s - L) / W) if W > 0.0 else L
    if s < -L:
        return -L + W * np.tanh((s + L) / W) if W > 0.0 else -L
    return s


@njit(cache=True)
def inverse3(J):
    """J^-1 by cofactors, and det J."""
    a, b, c = J[0, 0], J[0, 1], J[0, 2]
    d, e, f = J[1, 0], J[1, 1], J[1, 2]
    g, h, i = J[2, 0], J[2, 1], J[2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    inv = np.empty((3, 3))
    inv[0, 0], inv[1, 0], inv[2, 0] = A / det, B / det, C / det
    inv[0, 1], inv[1, 1], inv[2, 1] = (c * h - b * i) / det, (a * i - c * g) / det, (b * g - a * h) / det
    inv[0, 2], inv[1, 2], inv[2, 2] = (b * f - c * e) / det, (c * d - a * f) / det, (a * e - b * d) / det
    return inv, det


@njit(cache=True)
def gsf_law(x, J, G, basis, qdot, f_e, phi, law, adaptation, epsilon):
    """u (3) and phidot (r) of Eqs. (7)-(9), (49), and det J for the caller's singularity
    check. G: the arm's gravity regressor, times `basis` (identity or the paper's map); law
    and adaptation: see generic_terms."""
    x_d, f_d, K_P, L_P, M_P, K_F, L_F, M_F = law[0], law[1], law[2], law[3], law[4], law[5], law[6], law[7]
    K_D, M_D, L_e, M_e, normal, origin = law[8], law[9], law[10], law[11], law[12], law[13]
    L_a, M_a, Gamma = adaptation[0], adaptation[1], adaptation[2]
    r = phi.shape[0] - 3
    Jinv, det = inverse3(J)
    Gb = np.zeros((3, r))  # G basis
    for i in range(3):
        for k in range(r):
            acc = 0.0
            for m in range(G.shape[1]):
                acc += G[i, m] * basis[m, k]
            Gb[i, k] = acc
    Y = np.zeros((3, r + 3))
    for i in range(3):  # Y[:, :r] = G_x = J^-T G (Eq. 33)
        for k in range(r):
            Y[i, k] = Jinv[0, i] * Gb[0, k] + Jinv[1, i] * Gb[1, k] + Jinv[2, i] * Gb[2, k]
    x_pe3 = normal[0] * (x[0] - origin[0]) + normal[1] * (x[1] - origin[1]) + normal[2] * (x[2] - origin[2])  # (40)
    if x_pe3 < 0:  # F_e of (49)
        Y[1, r + 1] = -_sigma_s(x_pe3, L_e[1], M_e[1])
        Y[2, r + 2] = _sigma_s(x_pe3, L_e[2], M_e[2])
    theta_hat = np.empty(r + 3)
    for k in range(r + 3):
        theta_hat[k] = _sigma_s(phi[k], L_a[k], M_a[k])  # (9), (48)
    u_x = np.zeros(3)
    w = np.zeros(3)
    for i in range(3):
        xdot = J[i, 0] * qdot[0] + J[i, 1] * qdot[1] + J[i, 2] * qdot[2]
        s_P = _sigma_s(K_P[i] * (x[i] - x_d[i]), L_P[i], M_P[i])  # (45)
        s_F = _sigma_s(K_F[i] * (f_e[i] - f_d[i]), L_F[i], M_F[i])  # (46)
        s_D = min(max(K_D[i] * xdot, -M_D[i]), M_D[i])  # (47)
        acc = 0.0
        for k in range(r + 3):
            acc += Y[i, k] * theta_hat[k]
        u_x[i] = -s_P - s_F - s_D + acc  # (7)
        w[i] = xdot + epsilon * (s_P + s_F)
    u = np.empty(3)
    for j in range(3):  # u = J^T u_x
        u[j] = J[0, j] * u_x[0] + J[1, j] * u_x[1] + J[2, j] * u_x[2]
    phidot = np.empty(r + 3)
    for k in range(r + 3):  # (8): -Gamma Y^T w
        phidot[k] = -Gamma[k] * (Y[0, k] * w[0] + Y[1, k] * w[1] + Y[2, k] * w[2])
    return u, phidot, det


@njit(cache=True)
def generic_terms(q, qdot, f_e, phi, ideal_k, chain_floats, chain_ints, law, adaptation, basis, epsilon):
    """x, J, G of the arm (chain_model.packed_terms) and then gsf_law, in one call. ideal_k
    > 0: f_e is the ideal sensor's, k delta (-n) at x (docs/model.md §2), f_e unread. law: rows
    x_d, f_d, K_P, L_P, M_P, K_F, L_F, M_F, K_D, M_D, L_e, M_e, normal, origin; adaptation:
    rows L_a, M_a, Gamma. Returns u, phidot and det J."""
    x, J, G = packed_terms(q, chain_floats, chain_ints)
    if ideal_k > 0.0:
        normal, origin = law[12], law[13]
        depth = -(normal[0] * (x[0] - origin[0]) + normal[1] * (x[1] - origin[1]) + normal[2] * (x[2] - origin[2]))
        f_e = -ideal_k * max(depth, 0.0) * normal
    return gsf_law(x, J, G, basis, qdot, f_e, phi, law, adaptation, epsilon)
