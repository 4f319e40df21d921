"""Stack tasks and solve u = J_s^† (ξ̇_d + Λ ξ̃), with damping, saturation and diagnostics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis import deficient_rows, rank_report
from ..errors import RankDeficientError
from .state import RunState

if TYPE_CHECKING:
    from ..measurement import Measurement
    from ..model.hand import Configuration
    from .tasks import Task

#: 0 / μ (fixed DLS), "adaptive", or ("error", k)
Damping = float | str | tuple[str, float] | list[Any]


@dataclass
class Stacked:
    """Everything of one step, stacked over the tasks (for inspection and logging)."""

    J_s: np.ndarray
    error: np.ndarray
    feedforward: np.ndarray
    rhs: np.ndarray  # ξ̇_d − drift + Λ ξ̃ (zero rows for held visual tasks)
    labels: list[str]
    slices: dict[str, slice]  # task name -> slice of rows
    states: dict[str, np.ndarray]  # task name -> ξ (NaN while held)
    targets: dict[str, np.ndarray]  # task name -> ξ_d
    held: dict[str, bool] = field(default_factory=dict)  # task name -> held this step (dropout)


def build(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float,
          state: RunState | None = None) -> Stacked:
    """Stack J_s, ξ̃, ξ̇_d and the right-hand side ξ̇_d + Λξ̃ over the tasks (3.21).

    ``state`` is the run's state (advanced: odometry, last image features); without it the
    tasks are started afresh at (cfg, meas) for this call only, and nothing is changed."""
    run = state if state is not None else RunState.start(tasks, cfg, meas)
    Js, err, ff, rhs, labels = [], [], [], [], []
    slices, states, targets, held_by = {}, {}, {}, {}
    r = 0
    for task in tasks:
        ts = run.of(task)
        J = task.jacobian(cfg, meas, ts.memory)
        held = task.holds(meas)
        if held:  # visual dropout: the rows ask for zero velocity
            e = np.zeros(task.dim)
            f = np.zeros(task.dim)
            b = np.zeros(task.dim)
            xi = np.full(task.dim, np.nan)
            xd = task.target(t, ts.reference)
        else:
            xi = task.state(cfg, meas, ts.memory)
            xd = task.target(t, ts.reference)
            e = xd - xi
            f = task.feedforward(t, ts.reference)
            d = task.drift(cfg, meas, ts.memory)  # a moving camera's term of (3.35)/(3.43)
            if d is not None:
                f = f - d
            b = f + ts.gain @ e
        Js.append(J)
        err.append(e)
        ff.append(f)
        rhs.append(b)
        labels += ts.labels
        slices[task.name] = slice(r, r + task.dim)
        states[task.name] = xi
        targets[task.name] = xd
        held_by[task.name] = held
        r += task.dim
    J_s, rhs_s = np.vstack(Js), np.concatenate(rhs)
    if not (np.isfinite(J_s).all() and np.isfinite(rhs_s).all()):
        bad = [task.name for task, J, b in zip(tasks, Js, rhs, strict=False)
               if not (np.isfinite(J).all() and np.isfinite(b).all())]
        raise ValueError(f"task(s) {bad} produced NaN/inf (Jacobian or error) at t={t:.3f}")
    return Stacked(J_s, np.concatenate(err), np.concatenate(ff), rhs_s, labels, slices, states,
                   targets, held_by)


def check_rank(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float = 0.0,
               tol: float = 1e-6, state: RunState | None = None) -> None:
    """Refuse a stacked Jacobian that is not full row rank, naming the offending rows
    (Proposition 2, thesis 3.4).  Counts nothing: dropouts are the loop's."""
    st = build(tasks, cfg, meas, t, state)
    rep = rank_report(st.J_s, tol)
    if st.J_s.shape[0] > st.J_s.shape[1]:
        raise RankDeficientError(
            f"the stacked Jacobian J_s has {st.J_s.shape[0]} rows but only {st.J_s.shape[1]} motors: "
            f"rows {st.labels} cannot all be controlled"
        )
    if not rep.full_row_rank:
        bad = deficient_rows(st.J_s, st.labels, tol)
        raise RankDeficientError(
            f"the stacked Jacobian J_s is rank deficient (rank {rep.rank} < {rep.rows} rows) at the "
            f"initial configuration; offending rows: {bad} (Proposition 2, thesis 3.4)"
        )


@dataclass
class Solution:
    u: np.ndarray
    rank: int
    singular_values: np.ndarray
    condition: float
    saturated: bool
    scale: float
    damping: float


def basic_solve(J: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """A basic solution of J u = b (3.21 with J_s^† replaced by a left inverse of J_s's
    pivot columns): QR with column pivoting keeps rank(J) columns of J and gives every other
    motor u_i = 0.  It is what MATLAB's ``J\\b`` returns for an underdetermined J, the solver
    of the author's 4.2.6 code (docs/errata.md); for full row rank J it solves J u = b exactly."""
    from scipy.linalg import qr, solve_triangular

    u = np.zeros(J.shape[1])
    if not J.size:
        return u
    Q, R, piv = qr(J, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > tol))
    if r:
        u[piv[:r]] = solve_triangular(R[:r, :r], (Q.T @ b)[:r])
    return u


#: how :func:`solve_stacked` inverts J_s: the minimum-norm pseudo-inverse (the thesis's
#: J_s^†) or a basic solution (MATLAB's backslash, the author's 4.2.6 code)
METHODS = ("pinv", "basic")


def solve_stacked(st: Stacked, *, damping: Damping = 0.0, sigma_threshold: float = 1e-2,
                  limits: np.ndarray | None = None, method: str = "pinv") -> Solution:
    """Solve one stacked step.

    ``damping``: 0 (pseudo-inverse), a float μ (fixed DLS), ``"adaptive"`` (μ grows as the
    smallest singular value σ_min falls below ``sigma_threshold``: μ² = σ_t² − σ_min²), or
    ``("error", k)``: μ = k‖ξ̃‖ (error-dependent, Levenberg–Marquardt style).
    ``limits``: per-motor |u| bounds; if any is exceeded, u is scaled uniformly (direction kept).
    ``method``: ``"pinv"`` (minimum-norm u, the default) or ``"basic"`` (:func:`basic_solve`,
    undamped only).
    """
    if method not in METHODS:
        raise ValueError(f"solver method must be one of {METHODS}, got {method!r}")
    J, b = st.J_s, st.rhs
    if J.size:
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
    else:
        U, s, Vt = np.zeros((J.shape[0], 0)), np.zeros(0), np.zeros((0, J.shape[1]))
    smin = float(s[-1]) if s.size else 0.0
    if isinstance(damping, str):
        if damping != "adaptive":
            raise ValueError(f"damping must be a number, 'adaptive' or ('error', k), got {damping!r}")
        mu = float(np.sqrt(max(sigma_threshold**2 - smin**2, 0.0)))
    elif isinstance(damping, (tuple, list)):
        if len(damping) != 2 or damping[0] != "error":
            raise ValueError(f"damping tuple must be ('error', k), got {damping!r}")
        mu = float(damping[1]) * float(np.linalg.norm(st.error))
    else:
        mu = float(damping)
        if mu < 0 or not np.isfinite(mu):
            raise ValueError(f"damping must be finite and ≥ 0, got {damping!r}")
    # one SVD serves the pseudo-inverse, the damped solution and the diagnostics:
    # u = V diag(σ/(σ² + μ²)) Uᵀ b  (μ = 0: V diag(1/σ) Uᵀ b over the non-zero σ)
    tol = 1e-9 * max(1.0, float(s[0])) if s.size else 0.0
    if mu == 0.0:
        inv = np.where(s > tol, 1.0 / np.where(s > tol, s, 1.0), 0.0)
    else:
        inv = s / (s * s + mu * mu)
    if method == "basic":
        if mu != 0.0:
            raise ValueError("solver method 'basic' is undamped: damping must be 0")
        u = basic_solve(J, b, tol)
    else:
        u = Vt.T @ (inv * (U.T @ b))
    scale, sat = 1.0, False
    if limits is not None and u.size:
        over = float(np.max(np.abs(u) / np.asarray(limits, dtype=float)))  # inf limits → 0
        if over > 1.0:
            scale, sat = 1.0 / over, True
            u = u / over
    rank = int(np.sum(s > tol))
    cond = float(s[0] / smin) if smin > tol else float("inf")
    return Solution(u, rank, s, cond, sat, scale, mu)


def solve(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float, *,
          damping: Damping = 0.0, limits: np.ndarray | None = None,
          state: RunState | None = None, method: str = "pinv") -> np.ndarray:
    """u for the stacked tasks at (cfg, meas, t) (3.21); ``state`` as for :func:`build`."""
    return solve_stacked(build(tasks, cfg, meas, t, state), damping=damping, limits=limits,
                         method=method).u
