"""The compiled pieces every law shares (numba): the GSF sigma_s of one value and small
symmetric positive-definite solves (Cholesky), for any n."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def sigma_s(s, L, M):
    """sigma_s (Eqs. 43-44) of one value; L = M is the hard saturation."""
    if M == 0.0:
        return 0.0
    W = M - L
    if s > L:
        return L + W * np.tanh((s - L) / W) if W > 0.0 else L
    if s < -L:
        return -L + W * np.tanh((s + L) / W) if W > 0.0 else -L
    return s


@njit(cache=True)
def saturate(phi, L, M, out):
    """out = sigma_s(phi; L, M), per component (Eq. 48)."""
    for k in range(phi.shape[0]):
        out[k] = sigma_s(phi[k], L[k], M[k])


@njit(cache=True)
def cholesky(A):
    """The lower factor of a symmetric positive-definite A and det A (0.0 where A is not
    positive definite: then the factor is unusable)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    det = 1.0
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, 0.0
        det *= d
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return L, det


@njit(cache=True, error_model="numpy")
def cholesky_solve(L, B):
    """X with (L L^T) X = B, B of one or more columns (2-D); inf or NaN, never an exception,
    where L is singular (the caller checks)."""
    n, m = B.shape
    X = B.copy()
    for c in range(m):
        for i in range(n):  # L y = b
            acc = X[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):  # L^T x = y
            acc = X[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    return X
