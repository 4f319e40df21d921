"""One control step of a *linear plan*, compiled by numba: the object odometry, the stacking
and the solve of :func:`multifinger.control.solver.step` in one call.

A plan is linear when every stacked task reads its rows of J_s and ξ straight from the
configuration — relative rows of J_r and p_r (3.24–3.28), object position rows of J_Po and
p_o integrated by the grasp odometry with R_po fixed (2.29, 3.29–3.33) — and Λ is
diagonal: prehension and object tracking (4.2.3).  For such a plan the step is a few hundred
floating-point operations, and on the NumPy path their cost is the ~40 small array calls
that carry them (each small BLAS/LAPACK call — the SVD, the LU, G_Po J_h — costs several µs
on its own).  Here they are one call:

* the odometry: J_Po(θ_a) = G_Po J_h, p_o += ½ (J_Po(θ_a⁻) + J_Po(θ_a)) Δθ_a (trapezoid);
* the stacking: J_s, ξ, ξ̃ = ξ_d − ξ, the right-hand side ξ̇_d + Λ ξ̃ (3.21);
* the solve: the singular values of J_s by one-sided Jacobi rotations (Hestenes), which
  also give U and V, so u = V diag(σ/(σ² + μ²)) Uᵀ b (μ = 0: over the σ above the rank
  tolerance) — the pseudo-inverse J_s^† (3.21) or the fixed-μ damped solution, with the
  rank tolerance, condition number and uniform saturation of
  :func:`~multifinger.control.solver.solve_stacked`.

The oracle is the NumPy path (``build`` + ``solve_stacked``): ``tests/test_compiled_step.py``
holds every output of a step to it (1e-12) and the singular values to LAPACK's.  A step the
kernel cannot decide — a NaN/inf, Jacobi rotations that do not converge, a zero or NaN
speed limit — reports so and is done by the NumPy path, as is any plan that is not linear
or a solver option it does not do (``method="basic"``, adaptive or error-dependent damping).

Imported only when numba is installed (``solver._compiled``); compiled on first use and cached
(numba's cache, next to this file or in the user's cache directory).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: a rotation is skipped when |γ| ≤ JACOBI_TOL √(αβ) (the columns are orthogonal to it)
JACOBI_TOL = 1e-15
#: sweeps of the Jacobi rotations before the kernel gives the step to the NumPy path
MAX_SWEEPS = 60

# status of a step
OK, UNDECIDED = 0, 1


@numba.njit(cache=True, nogil=True)
def _jacobi(A, U, W, s):  # pragma: no cover - compiled
    """One-sided Jacobi SVD of A (m × n, m ≤ n): on return W (n × m) holds the columns
    σ_j v_j, U (m × m) the left singular vectors, s the σ_j, all sorted by σ descending.
    Returns False if the rotations did not converge."""
    m, n = A.shape
    for i in range(n):
        for j in range(m):
            W[i, j] = A[j, i]
    for i in range(m):
        for j in range(m):
            U[i, j] = 1.0 if i == j else 0.0
    converged = False
    for _ in range(MAX_SWEEPS):
        rotated = False
        for p in range(m - 1):
            for q in range(p + 1, m):
                a = 0.0
                b = 0.0
                g = 0.0
                for i in range(n):
                    wp = W[i, p]
                    wq = W[i, q]
                    a += wp * wp
                    b += wq * wq
                    g += wp * wq
                if g == 0.0 or abs(g) <= JACOBI_TOL * math.sqrt(a * b):
                    continue
                rotated = True
                z = (b - a) / (2.0 * g)
                t = (1.0 if z >= 0.0 else -1.0) / (abs(z) + math.sqrt(1.0 + z * z))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for i in range(n):
                    wp = W[i, p]
                    wq = W[i, q]
                    W[i, p] = c * wp - sn * wq
                    W[i, q] = sn * wp + c * wq
                for i in range(m):
                    up = U[i, p]
                    uq = U[i, q]
                    U[i, p] = c * up - sn * uq
                    U[i, q] = sn * up + c * uq
        if not rotated:
            converged = True
            break
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += W[i, j] * W[i, j]
        s[j] = math.sqrt(acc)
    for j in range(m):  # selection sort, descending (m is a handful)
        k = j
        for i in range(j + 1, m):
            if s[i] > s[k]:
                k = i
        if k != j:
            tmp = s[j]
            s[j] = s[k]
            s[k] = tmp
            for i in range(n):
                tmp = W[i, j]
                W[i, j] = W[i, k]
                W[i, k] = tmp
            for i in range(m):
                tmp = U[i, j]
                U[i, j] = U[i, k]
                U[i, k] = tmp
    return converged


@numba.njit(cache=True, nogil=True)
def singular_values(A):  # pragma: no cover - compiled
    """σ of A (m ≤ n) by :func:`_jacobi`, largest first (for tests and diagnostics)."""
    m, n = A.shape
    U = np.empty((m, m))
    W = np.empty((n, m))
    s = np.empty(m)
    _jacobi(A, U, W, s)
    return s


@numba.njit(cache=True, nogil=True)
def linear_step(J_h, J_r, p_r, theta_a, theta_prev, Jp0, p0, G_P, src, idx, xd, ff, diag,
                mu, limits, use_limits):  # pragma: no cover - compiled
    """One step of a linear plan.  ``src[r]``/``idx[r]``: row r of J_s and ξ is row idx[r]
    of J_Po/p_o (src 0) or of J_r/p_r (src 1); ``xd``, ``ff``: ξ_d and ξ̇_d stacked; ``diag``:
    Λ's diagonal; ``mu``: the damping (≥ 0); ``limits``: per-motor |u| bounds.

    Returns (status, J_s, ξ, ξ̃, rhs, u, σ, rank, cond, saturated, scale, J_Po, p_o)."""
    m = src.shape[0]
    n = theta_a.shape[0]
    nh = J_h.shape[0]
    # the odometry: J_Po = G_Po J_h at θ_a, then the trapezoid over Δθ_a
    J1p = np.empty((3, n))
    for i in range(3):
        for j in range(n):
            acc = 0.0
            for k in range(nh):
                acc += G_P[i, k] * J_h[k, j]
            J1p[i, j] = acc
    p1 = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += 0.5 * (Jp0[i, j] + J1p[i, j]) * (theta_a[j] - theta_prev[j])
        p1[i] = p0[i] + acc
    # the stacking (3.21)
    J = np.empty((m, n))
    xi = np.empty(m)
    err = np.empty(m)
    rhs = np.empty(m)
    finite = True
    for r in range(m):
        k = idx[r]
        if src[r] == 0:
            for j in range(n):
                J[r, j] = J1p[k, j]
            xi[r] = p1[k]
        else:
            for j in range(n):
                J[r, j] = J_r[k, j]
            xi[r] = p_r[k]
        err[r] = xd[r] - xi[r]
        rhs[r] = ff[r] + diag[r] * err[r]
        if not math.isfinite(rhs[r]):
            finite = False
        for j in range(n):
            if not math.isfinite(J[r, j]):
                finite = False
    u = np.zeros(n)
    s = np.zeros(m)
    if not finite or m == 0 or m > n:
        return UNDECIDED, J, xi, err, rhs, u, s, 0, 0.0, False, 1.0, J1p, p1
    U = np.empty((m, m))
    W = np.empty((n, m))
    if not _jacobi(J, U, W, s):
        return UNDECIDED, J, xi, err, rhs, u, s, 0, 0.0, False, 1.0, J1p, p1
    s0 = s[0]
    smin = s[m - 1]
    tol = 1e-9 * max(1.0, s0)
    # u = V diag(σ/(σ² + μ²)) Uᵀ b with V's columns w_j/σ_j: the coefficient of w_j is
    # (u_jᵀ b)/(σ_j² + μ²) (μ = 0: 1/σ_j² over the σ_j above the tolerance, 0 below)
    for j in range(m):
        if mu == 0.0 and not s[j] > tol:
            continue
        ub = 0.0
        for i in range(m):
            ub += U[i, j] * rhs[i]
        c = ub / (s[j] * s[j] + mu * mu)
        for i in range(n):
            u[i] += W[i, j] * c
    rank = 0
    for j in range(m):
        if s[j] > tol:
            rank += 1
    cond = s0 / smin if smin > tol else np.inf
    scale = 1.0
    saturated = False
    if use_limits:
        over = 0.0
        for i in range(n):
            if not limits[i] > 0.0:  # a zero or NaN limit: NumPy's division decides it
                return UNDECIDED, J, xi, err, rhs, u, s, 0, 0.0, False, 1.0, J1p, p1
            q = abs(u[i]) / limits[i]
            if q > over:
                over = q
        if not math.isfinite(over):
            return UNDECIDED, J, xi, err, rhs, u, s, 0, 0.0, False, 1.0, J1p, p1
        if over > 1.0:
            scale = 1.0 / over
            saturated = True
            for i in range(n):
                u[i] = u[i] / over
    return OK, J, xi, err, rhs, u, s, rank, cond, saturated, scale, J1p, p1


def warm_up(n_m: int = 4, n_fingers: int = 3) -> None:
    """Compile (or load from numba's cache) :func:`linear_step` for the argument types a
    run's steps pass — the configuration's read-only arrays, a read-only speed limit — so
    that a run's first step does not wait for it (the loop calls this before its first
    measurement).  Other argument types compile on their first use."""

    def ro(a: np.ndarray) -> np.ndarray:
        a.setflags(write=False)
        return a

    nh, nr = 6 * n_fingers, 3 * (n_fingers - 1)
    linear_step(ro(np.zeros((nh, n_m))), ro(np.zeros((nr, n_m))), ro(np.zeros(nr)),
                ro(np.zeros(n_m)), ro(np.zeros(n_m)), np.zeros((3, n_m)), np.zeros(3),
                np.zeros((3, nh)), np.zeros(1, dtype=np.intp), np.zeros(1, dtype=np.intp),
                np.zeros(1), np.zeros(1), np.ones(1), 0.0, ro(np.ones(n_m)), True)
