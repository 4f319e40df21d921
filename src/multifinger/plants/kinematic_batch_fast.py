"""Numba kernels of the batched kinematic plant (the optional extra ``[fast]``).

:meth:`BatchKinematicPlant._move_object` moves N grasped balls per hold: two object
Jacobians J_o = G_o J_h per trial (at θ_a and at the midpoint), two quaternion integrations
of R_po and the midpoint rule on p_o (2.29).  With NumPy that is a few dozen operations on
stacks of 3 × 3 and 6 × 18 matrices (each a Python-level loop of tiny matrix products); here
it is one fused loop per trial (serial, or ``prange`` over the trials on numba's threads
with ``parallel=True``: on a loaded machine OpenMP's waiting threads spin and slow the
NumPy work between the kernels, so serial is the default).  The arithmetic is that of the
NumPy path — :meth:`GraspBatch.J_o` for contacts whose free motions turn with the object
(blkdiag(R, R) G_o(I) blkdiag(Rᵀ, …) J_h), :func:`spatial.integrate_rotation_batch`
(Shepperd's R → q, exact exponential, renormalised) — so the two agree to rounding (the
tests hold them to 1e-12); the NumPy path is the oracle and the fallback.

Imported only when numba is installed (``kinematic_batch.fast_available``).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)


@njit
def r_to_quat(R, q):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    else:
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sg = 1.0 if q[0] / n >= 0 else -1.0
    for a in range(4):
        q[a] = sg * (q[a] / n)

@njit
def integrate(R, w, dt, out):
    """integrate_rotation_batch for one trial: R(t + dt) under ω (3,)."""
    q = np.empty(4)
    r_to_quat(R, q)
    nw = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    angle = nw * dt
    if angle < 1e-15:
        d0, d1, d2, d3 = 1.0, 0.0, 0.0, 0.0
    else:
        c, s = math.cos(angle / 2), math.sin(angle / 2)
        d0, d1, d2, d3 = c, s * (w[0] / nw), s * (w[1] / nw), s * (w[2] / nw)
    w1, x1, y1, z1 = d0, d1, d2, d3
    w2, x2, y2, z2 = q[0], q[1], q[2], q[3]
    a0 = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    a1 = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    a2 = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    a3 = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
    a0, a1, a2, a3 = a0 / n, a1 / n, a2 / n, a3 / n
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)  # quat_to_R normalises again
    w_, x, y, z = a0 / n, a1 / n, a2 / n, a3 / n
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w_ * z)
    out[0, 2] = 2 * (x * z + w_ * y)
    out[1, 0] = 2 * (x * y + w_ * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w_ * x)
    out[2, 0] = 2 * (x * z - w_ * y)
    out[2, 1] = 2 * (y * z + w_ * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)

@njit
def object_jacobian(R, G, Jh, out):
    """J_o = blkdiag(R, R) G_o(I) blkdiag(Rᵀ, …) J_h for one trial (out: 6 × n_m)."""
    rows, n_m = Jh.shape
    turned = np.empty((rows, n_m))
    for b in range(rows // 3):
        for i in range(3):
            for m in range(n_m):
                turned[3 * b + i, m] = (R[0, i] * Jh[3 * b, m] + R[1, i] * Jh[3 * b + 1, m]
                                        + R[2, i] * Jh[3 * b + 2, m])
    v = np.zeros((6, n_m))
    for i in range(6):
        for j in range(rows):
            g = G[i, j]
            for m in range(n_m):
                v[i, m] += g * turned[j, m]
    for b in range(2):
        for i in range(3):
            for m in range(n_m):
                out[3 * b + i, m] = (R[i, 0] * v[3 * b, m] + R[i, 1] * v[3 * b + 1, m]
                                     + R[i, 2] * v[3 * b + 2, m])

@njit
def matvec(J, d, r0):
    """Rows r0..r0+2 of J times d."""
    out = np.zeros(3)
    for i in range(3):
        acc = 0.0
        for m in range(d.shape[0]):
            acc += J[r0 + i, m] * d[m]
        out[i] = acc
    return out


def _move_objects_py(Jh0, Jhm, G, R, p, d, moved, p_out, R_out):
    N, _, n_m = Jh0.shape
    for t in numba.prange(N):
        if not moved[t]:
            p_out[t] = p[t]
            R_out[t] = R[t]
            continue
        Jo = np.empty((6, n_m))
        object_jacobian(R[t], G[t], Jh0[t], Jo)
        w0 = matvec(Jo, d[t], 3)
        Rh = np.empty((3, 3))
        integrate(R[t], w0, 0.5, Rh)
        object_jacobian(Rh, G[t], Jhm[t], Jo)
        v = matvec(Jo, d[t], 0)
        for i in range(3):
            p_out[t, i] = p[t, i] + v[i]
        integrate(R[t], matvec(Jo, d[t], 3), 1.0, R_out[t])


def _move_objects_fk_py(kern, th0, th1, Q, slots, consts, G, R, p, moved, p_out, R_out):
    """_move_objects with J_h evaluated here: ``kern`` the hand's straight-line kernel
    (θ_a, q) → outputs, ``slots``/``consts`` (6n, n_m) where J_h's entries sit in them."""
    N, n_m = th0.shape
    rows = slots.shape[0]
    none = np.empty(0)
    for t in numba.prange(N):
        if not moved[t]:
            p_out[t] = p[t]
            R_out[t] = R[t]
            continue
        d = th1[t] - th0[t]
        mid = 0.5 * (th0[t] + th1[t])
        Jh0 = consts.copy()
        Jhm = consts.copy()
        v0 = kern(th0[t], none, none, Q[t])
        vm = kern(mid, none, none, Q[t])
        for i in range(rows):
            for m in range(n_m):
                k = slots[i, m]
                if k >= 0:
                    Jh0[i, m] = v0[k]
                    Jhm[i, m] = vm[k]
        Jo = np.empty((6, n_m))
        object_jacobian(R[t], G[t], Jh0, Jo)
        w0 = matvec(Jo, d, 3)
        Rh = np.empty((3, 3))
        integrate(R[t], w0, 0.5, Rh)
        object_jacobian(Rh, G[t], Jhm, Jo)
        v = matvec(Jo, d, 0)
        for i in range(3):
            p_out[t, i] = p[t, i] + v[i]
        integrate(R[t], matvec(Jo, d, 3), 1.0, R_out[t])


# each loop twice: serial (the default: no threads, so nothing spins on a loaded machine)
# and with prange over the trials on numba's threads (parallel=True)
_KERNELS = {
    (name, par): numba.njit(parallel=par, nogil=True, cache=cache)(fn)
    for name, fn, cache in (("move", _move_objects_py, True), ("move_fk", _move_objects_fk_py, False))
    for par in (False, True)
}

_HAND_KERNELS: dict[int, tuple[Any, Any]] = {}


def hand_kernel(kernel: Any) -> Any:
    """A HandKernel's straight-line code (``kernel.scalar.source``) compiled by numba, as
    f(θ_a, θ, j_c, q) (q unused by a kernel without parameters)."""
    got = _HAND_KERNELS.get(id(kernel))
    if got is not None and got[0] is kernel:
        return got[1]
    env: dict[str, Any] = {"cos": math.cos, "sin": math.sin, "min": min}
    exec(compile(kernel.scalar.source, "<multifinger kernel hand_kernel (numba)>", "exec"), env)
    fn = numba.njit(nogil=True)(env["hand_kernel"])
    if not kernel.parametric:
        inner = fn

        @numba.njit(nogil=True)
        def fn(ta, th, jc, q):
            return inner(ta, th, jc)

    _HAND_KERNELS[id(kernel)] = (kernel, fn)
    return fn


def jh_layout(kernel: Any, n_rows: int, n_m: int) -> tuple[np.ndarray, np.ndarray]:
    """Where J_h's entries are in a kernel's outputs: (slots, constants), each (n_rows, n_m):
    the output index of each entry that varies (−1 for a constant), and the constants."""
    idx = np.arange(kernel.o_Jh, kernel.o_Jh + n_rows * n_m)
    slots = np.asarray(kernel.slot, dtype=np.int64)[idx].reshape(n_rows, n_m)
    consts = np.where(slots < 0, kernel.template[idx].reshape(n_rows, n_m), 0.0)
    return np.ascontiguousarray(slots), np.ascontiguousarray(consts)


def move_objects_fk(kernel: Any, th0: np.ndarray, th1: np.ndarray, Q: np.ndarray,
                    layout: tuple[np.ndarray, np.ndarray], G_I: np.ndarray, R: np.ndarray,
                    p: np.ndarray, moved: np.ndarray,
                    parallel: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """:func:`move_objects` with J_h at θ_a and at the midpoint evaluated per trial by the
    hand's kernel compiled by numba (``Q`` (N, n_q): each trial's hand parameters, or
    (N, 0) for a kernel without them)."""
    c = np.ascontiguousarray
    p_out, R_out = np.empty(p.shape), np.empty(R.shape)
    _KERNELS["move_fk", parallel](hand_kernel(kernel), c(th0, dtype=float), c(th1, dtype=float),
                     c(Q, dtype=float), layout[0], layout[1], c(G_I, dtype=float),
                     c(R, dtype=float), c(p, dtype=float), c(moved, dtype=np.bool_), p_out, R_out)
    return p_out, R_out


def move_objects(Jh0: np.ndarray, Jh_mid: np.ndarray, G_I: np.ndarray, R: np.ndarray,
                 p: np.ndarray, d: np.ndarray, moved: np.ndarray,
                 parallel: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(p_o, R_po) after one hold for N trials (midpoint rule on v_o = J_o θ̇, R_po by
    quaternions, 2.29): J_h at θ_a and at the midpoint (N, 6n, n_m), G_o at R_po = I
    (N, 6, 6n), R_po (N, 3, 3), p_o (N, 3), Δθ_a (N, n_m); unmoved trials are kept.
    ``parallel``: the trials over numba's threads (prange)."""
    c = np.ascontiguousarray
    p_out, R_out = np.empty_like(p, dtype=float), np.empty(R.shape)
    _KERNELS["move", parallel](c(Jh0, dtype=float), c(Jh_mid, dtype=float), c(G_I, dtype=float),
                  c(R, dtype=float), c(p, dtype=float), c(d, dtype=float),
                  c(moved, dtype=np.bool_), p_out, R_out)
    return p_out, R_out
