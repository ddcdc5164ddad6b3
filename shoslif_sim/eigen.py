"""Dominant eigenvector solvers for symmetric matrices (thesis section 3.2).

* The power method, eqs. (3.1)-(3.4): u_{s+1} = A u_s / ||A u_s||.
* The Rayleigh quotient conjugate gradient (RQCG) method, eqs. (3.5)-(3.7): maximise
  R(x) = (Ax, x) / (x, x) along conjugate directions p_k = -g_k + beta_k p_{k-1} with the
  gradient g = 2Ax - 2R(x)x, the closed-form step delta_k solving max_delta R(x + delta p), and
  the Polak-Ribiere beta_k = (g_{k+1} - g_k, g_{k+1}) / (g_k, g_k).
* The incremental RQCG of section 3.3.3 is RQCG started from the previous estimate with a zero
  appended (``warm_start``).

Each returns (eigenvector of unit length, Rayleigh quotient, iterations used).
"""

from __future__ import annotations

import math

import numpy as np


def _start(n: int, x0, rng) -> np.ndarray:
    if x0 is not None:
        x = np.asarray(x0, dtype=np.float64).copy()
        if np.linalg.norm(x) > 0:
            return x / np.linalg.norm(x)
    rng = rng if rng is not None else np.random.default_rng(0)
    x = rng.normal(size=n)  # random on the unit sphere
    return x / np.linalg.norm(x)


def power_method(
    A: np.ndarray,
    x0=None,
    max_iter: int = 300,
    tol: float = 1e-10,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, float, int]:
    """Eqs. (3.1)-(3.4); stops when the iterate changes by less than ``tol``."""
    A = np.asarray(A, dtype=np.float64)
    u = _start(len(A), x0, rng)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is reported)
        v = A @ u
        nrm = np.linalg.norm(v)
        if nrm == 0.0:
            break
        v /= nrm
        if v @ u < 0:  # keep the orientation, for the test on change
            v = -v
        change = np.abs(v - u).max()
        u = v
        if change < tol:
            break
    return u, float(u @ A @ u), it


def rqcg(
    A: np.ndarray,
    x0=None,
    max_iter: int = 30,
    tol: float = 1e-12,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, float, int]:
    """Eqs. (3.5)-(3.7) with the closed-form step and the Polak-Ribiere beta.

    Stops after ``max_iter`` iterations (the thesis's K_r) or when R changes by less than
    ``tol`` relative to |R|.
    """
    A = np.asarray(A, dtype=np.float64)
    x = _start(len(A), x0, rng)
    Ax = A @ x
    R = float(x @ Ax)
    g = 2.0 * Ax - 2.0 * R * x
    p = -g
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is reported)
        gg = float(g @ g)
        if gg <= 1e-300 or not np.any(p):
            break
        Ap = A @ p
        xp, pp, xAp, pAp = float(x @ p), float(p @ p), float(x @ Ap), float(p @ Ap)
        # (3.7), for ||x|| = 1
        a = xp * pAp - xAp * pp
        b = pAp - R * pp
        c = xAp - R * xp
        if abs(a) > 1e-14 * max(abs(b), abs(c), 1e-300):
            disc = math.sqrt(max(b * b - 4.0 * a * c, 0.0))
            roots = ((-b - disc) / (2.0 * a), (-b + disc) / (2.0 * a))
        elif b != 0.0:
            roots = (-c / b,)
        else:
            break
        best, best_R = None, R
        for d in roots:  # the maximiser of R on the line (3.6)
            y = x + d * p
            ny = float(y @ y)
            if ny <= 0:
                continue
            Ry = (R + 2.0 * d * xAp + d * d * pAp) / ny
            if Ry > best_R:
                best, best_R = d, Ry
        if best is None:
            break
        x_new = x + best * p
        nrm = np.linalg.norm(x_new)
        x_new /= nrm
        Ax_new = (Ax + best * Ap) / nrm
        R_new = float(x_new @ Ax_new)
        g_new = 2.0 * Ax_new - 2.0 * R_new * x_new
        beta = max(float((g_new - g) @ g_new) / gg, 0.0)  # Polak-Ribiere (restarted)
        p = -g_new + beta * p
        done = abs(R_new - R) <= tol * max(abs(R_new), 1e-300)
        x, Ax, R, g = x_new, Ax_new, R_new, g_new
        if done:
            break
    return x, R, it


def warm_start(previous: np.ndarray, new_size: int) -> np.ndarray:
    """Section 3.3.3: the previous eigenvector with zeros appended for the new samples."""
    out = np.zeros(new_size)
    out[: len(previous)] = previous
    return out
