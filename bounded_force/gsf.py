"""Generalized saturation functions (GSFs) of the paper, vectorized over numpy arrays.

sigma_h (Eq. 42) is the hard saturation M sat(s / M); sigma_s (Eqs. 43-44) is linear
on |s| <= L and a tanh beyond, so it is a strictly increasing linear GSF (Definitions
1-2) with derivative bound sigma'_M = 1. A component whose bound M is 0 is off: it is
identically zero (docs/model.md §3: M_a5 and M_e1).
"""

from __future__ import annotations

import math

import numpy as np

DERIVATIVE_BOUND = 1.0  # sigma'_M of both functions (Property 2)


def check_bounds(L, M, *, name: str = "", need_L: bool = True):
    """Validates bounds: each component has 0 < L <= M, or M = 0 (the component is off).

    Returns (L, M) as float arrays of one shape. `name` prefixes the error message.
    """
    M = np.atleast_1d(np.asarray(M, dtype=float))
    L = M.copy() if L is None else np.atleast_1d(np.asarray(L, dtype=float))
    label = f"{name}: " if name else ""
    if L.shape != M.shape:
        raise ValueError(f"{label}L has {L.size} components but M has {M.size}")
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(L))):
        raise ValueError(f"{label}bounds must be finite, got L={L.tolist()}, M={M.tolist()}")
    for i, (l, m) in enumerate(zip(L, M)):
        if m < 0:
            raise ValueError(f"{label}M[{i}] = {m} must be >= 0 (0 switches the component off)")
        if m == 0:
            if l != 0:
                raise ValueError(f"{label}M[{i}] = 0 switches the component off, so L[{i}] "
                                 f"must be 0 too, got {l}")
        elif need_L and not 0 < l <= m:
            raise ValueError(f"{label}L[{i}] = {l} must satisfy 0 < L <= M = {m}")
    return L, M


def hard_saturation(s, M):
    """sigma_h(s; M) = M sat(s / M) (Eq. 42)."""
    M = np.asarray(M, dtype=float)
    return np.clip(s, -M, M)


def linear_tanh_saturation(s, L, M):
    """sigma_s(s; L, M) (Eqs. 43-44): s on |s| <= L, else
    sign(s) L + (M - L) tanh((s - sign(s) L) / (M - L)). L = M is the hard saturation."""
    s = np.asarray(s, dtype=float)
    L = np.asarray(L, dtype=float)
    M = np.asarray(M, dtype=float)
    width = M - L
    sign = np.sign(s)
    beyond = s - sign * L
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = sign * L + np.where(width > 0, width * np.tanh(beyond / np.where(width > 0, width, 1.0)), 0.0)
    out = np.where(np.abs(s) <= L, s, rho)  # (43)-(44)
    return np.where(M > 0, out, 0.0)


def linear_tanh_saturation_inverse(y, L, M, *, name: str = "value"):
    """The inverse of sigma_s on (-M, M); raises ValueError outside it."""
    y = np.asarray(y, dtype=float)
    L = np.asarray(L, dtype=float)
    M = np.asarray(M, dtype=float)
    yf, Mf = np.broadcast_arrays(np.ravel(y), np.ravel(M))
    bad = np.flatnonzero(np.where(Mf > 0, np.abs(yf) >= Mf, yf != 0))
    if bad.size:
        raise ValueError(
            f"{name} must lie strictly inside (-M, M) (and be 0 where M = 0): components "
            f"{bad.tolist()} are {yf[bad].tolist()} with M = {Mf[bad].tolist()}")
    width = M - L
    sign = np.sign(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        beyond = np.where(width > 0, width * np.arctanh((y - sign * L) / np.where(width > 0, width, 1.0)), 0.0)
    return np.where(np.abs(y) <= L, y, sign * L + beyond)


def linear_tanh_saturation_derivative(s, L, M):
    """d sigma_s / ds: 1 on |s| <= L, sech^2 beyond; never above DERIVATIVE_BOUND."""
    s = np.asarray(s, dtype=float)
    L = np.asarray(L, dtype=float)
    M = np.asarray(M, dtype=float)
    width = M - L
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d_beyond = np.where(width > 0, 1.0 / np.cosh((np.abs(s) - L) / np.where(width > 0, width, 1.0)) ** 2, 0.0)
    out = np.where(np.abs(s) <= L, 1.0, d_beyond)
    return np.where(M > 0, out, 0.0)
