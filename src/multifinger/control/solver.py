"""Stack tasks and solve u = J_s^† (ξ̇_d + Λ ξ̃), with damping, saturation and diagnostics."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from operator import truediv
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


class _Rows:
    """One task's part of a run's stacking plan: its rows in J_s, its state, how its rows of
    J and ξ are read (``kind``: "relative", "object" or "task" — the task's own hooks), its
    reference as one call (value, rate) and its gain (the diagonal, when Λ is diagonal)."""

    __slots__ = ("constant", "diag", "index", "kind", "sl", "task", "ts", "vr")

    def __init__(self, task: Task[Any], ts: Any, sl: slice):
        from .references import Constant
        from .tasks import ObjectTask, RelativeTask, Task

        self.task, self.ts, self.sl = task, ts, sl
        # exact types only: a subclass may override the hooks, so it keeps them
        plain = type(task).drift is Task.drift  # no drift term (3.35)/(3.43)
        self.kind = ("relative" if type(task) is RelativeTask and plain else
                     "object" if type(task) is ObjectTask and plain else "task")
        rows = getattr(task, "rows", ()) if self.kind != "task" else ()
        self.index = np.asarray(rows, dtype=np.intp)
        g = np.asarray(ts.gain, dtype=float)
        # Λ diagonal: Λ ξ̃ = diag(Λ) ⊙ ξ̃ exactly (the other terms of each row are 0·ξ̃_j = 0)
        square = g.ndim == 2 and g.shape[0] == g.shape[1]
        self.diag = np.diag(g).copy() if square and np.array_equal(g, np.diag(np.diag(g))) else None
        cls, ref = type(task), ts.reference
        self.constant: tuple[np.ndarray, np.ndarray] | None = None
        self.vr: Callable[[float], tuple[Any, Any]] | None
        if cls.target is Task.target and cls.feedforward is Task.feedforward:
            self.vr = _reference_rates(ref)
            if type(ref) is Constant and not ("value" in vars(ref) or "rate" in vars(ref)):
                self.constant = ref.value(0.0), ref.rate(0.0)
        else:  # the task converts its reference (HVS: the depth row to ln z)
            self.vr = lambda t: (task.target(t, ref), task.feedforward(t, ref))


def _reference_rates(ref: Any) -> Callable[[float], tuple[Any, Any]]:
    """t ↦ (ξ_d(t), ξ̇_d(t)) of one run's reference: a Constant's fixed values, a Sinusoid's
    two formulas on one phase ω t + φ (the same operations as its value and rate), else (or
    when the instance replaces them) the reference's own methods."""
    from .references import Constant, Sinusoid

    if "value" in vars(ref) or "rate" in vars(ref):  # methods replaced on the instance
        return lambda t: (ref.value(t), ref.rate(t))
    if type(ref) is Constant:
        value, rate = ref.value(0.0), ref.rate(0.0)
        return lambda t: (value, rate)
    if type(ref) is Sinusoid and ref.dim == 1:  # on floats (sin, cos to within an ulp of NumPy's)
        a1, w1, ph1, b1 = float(ref.a[0]), float(ref.omega[0]), float(ref.phase[0]), float(ref.b[0])
        aw1 = a1 * w1

        def sinusoid1(t: float) -> tuple[Any, Any]:
            arg = w1 * t + ph1
            return a1 * math.sin(arg) + b1, aw1 * math.cos(arg)

        return sinusoid1
    if type(ref) is Sinusoid:
        a, w, ph, b, aw = ref.a, ref.omega, ref.phase, ref.b, ref.a * ref.omega

        def sinusoid(t: float) -> tuple[np.ndarray, np.ndarray]:
            arg = w * t + ph
            return a * np.sin(arg) + b, aw * np.cos(arg)

        return sinusoid
    return lambda t: (ref.value(t), ref.rate(t))


class _Plan:
    """What :func:`build` needs of a run's tasks that does not change from step to step: the
    rows of every task in J_s, the row labels, each task's :class:`_Rows` (cached in the
    run's ``RunState.cache``)."""

    def __init__(self, tasks: Sequence[Task[Any]], run: RunState):
        self.tasks = list(tasks)
        self.rows: list[_Rows] = []
        self.labels: list[str] = []
        self.slices: dict[str, slice] = {}
        r = 0
        for task in self.tasks:
            ts = run.of(task)
            sl = slice(r, r + task.dim)
            self.rows.append(_Rows(task, ts, sl))
            self.labels += ts.labels
            self.slices[task.name] = sl
            r += task.dim
        self.m = r
        self.names = [x.task.name for x in self.rows]
        self.sls = [x.sl for x in self.rows]
        self.held0 = dict.fromkeys(self.names, False)
        # the rows of constant references, filled once (their tasks' vr is then None)
        self.xd0, self.ff0 = np.zeros(r), np.zeros(r)
        for x in self.rows:
            if x.constant is not None:
                self.xd0[x.sl], self.ff0[x.sl] = x.constant
                x.vr = None
        self.diag = (np.concatenate([x.diag for x in self.rows]) if self.rows and
                     all(x.diag is not None for x in self.rows) else None)
        self.linear: _Linear | None | bool = False  # False: not looked at yet (see step)

    @classmethod
    def of(cls, tasks: Sequence[Task[Any]], run: RunState) -> _Plan:
        """The plan of ``tasks`` in ``run`` (made on first use, then kept by the run)."""
        same = tasks if type(tasks) is list else list(tasks)
        last = run.cache.get("solver.plan")  # the loop stacks the same tasks every step
        if last is not None and last.tasks == same:  # (tasks compare by identity)
            return last
        key = ("solver.plan", *(id(t) for t in tasks))
        plan = run.cache.get(key)
        if plan is None:
            plan = run.cache[key] = cls(tasks, run)
        run.cache["solver.plan"] = plan
        return plan


def build(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float,
          state: RunState | None = None) -> Stacked:
    """Stack J_s, ξ̃, ξ̇_d and the right-hand side ξ̇_d + Λξ̃ over the tasks (3.21).

    ``state`` is the run's state (advanced: odometry, last image features); without it the
    tasks are started afresh at (cfg, meas) for this call only, and nothing is changed.
    What does not change within a run (rows, labels, gains, how each reference is read) is
    planned once and kept in ``state.cache``."""
    run = state if state is not None else RunState.start(tasks, cfg, meas)
    plan = _Plan.of(tasks, run)
    m, n = plan.m, cfg.model.n_m
    J_s = np.empty((m, n))
    xi_s, xd_s, ff = np.empty(m), plan.xd0.copy(), plan.ff0.copy()  # constant rows filled
    held_by = dict(plan.held0)  # every task False; the tasks that may hold set theirs
    any_held = False
    for x in plan.rows:
        task, ts, sl = x.task, x.ts, x.sl
        if x.kind == "relative":
            cfg.J_r.take(x.index, axis=0, out=J_s[sl])
            cfg.p_r.take(x.index, out=xi_s[sl])
        elif x.kind == "object":
            ts.memory.position_rows(cfg, x.index, out=(J_s[sl], xi_s[sl]))
        else:
            J_s[sl] = task.jacobian(cfg, meas, ts.memory)
            held = task.holds(meas)
            if held:  # visual dropout: the rows ask for zero velocity
                xi_s[sl] = np.nan
                any_held = True
            else:
                xi_s[sl] = task.state(cfg, meas, ts.memory)
            held_by[task.name] = held
        if x.vr is not None:
            xd_s[sl], ff[sl] = x.vr(t)
        if x.kind == "task" and not held:
            d = task.drift(cfg, meas, ts.memory)  # a moving camera's term of (3.35)/(3.43)
            if d is not None:
                ff[sl] -= d  # ξ̇_d − drift
    err = xd_s - xi_s
    if plan.diag is not None:
        rhs = ff + plan.diag * err
    else:
        rhs = np.empty(m)
        for x in plan.rows:
            e = err[x.sl]
            rhs[x.sl] = ff[x.sl] + (x.diag * e if x.diag is not None else x.ts.gain @ e)
    if any_held:
        for x in plan.rows:
            if held_by[x.task.name]:
                err[x.sl] = ff[x.sl] = rhs[x.sl] = 0.0
    if not math.isfinite(sum(J_s.ravel().tolist()) + sum(rhs.tolist())) and not (
            np.isfinite(J_s).all() and np.isfinite(rhs).all()):
        bad = [x.task.name for x in plan.rows
               if not (np.isfinite(J_s[x.sl]).all() and np.isfinite(rhs[x.sl]).all())]
        raise ValueError(f"task(s) {bad} produced NaN/inf (Jacobian or error) at t={t:.3f}")
    states = dict(zip(plan.names, map(xi_s.__getitem__, plan.sls), strict=True))
    targets = dict(zip(plan.names, map(xd_s.__getitem__, plan.sls), strict=True))
    return Stacked(J_s, err, ff, rhs, list(plan.labels), dict(plan.slices), states, targets, held_by)


_COMPILED: Any = None  # control.compiled_step once imported; None: not tried, False: no numba


def _compiled() -> Any:
    global _COMPILED
    if _COMPILED is None:
        try:
            from . import compiled_step
        except ImportError:  # numba not installed (extra [fast]): the NumPy path
            _COMPILED = False
        else:
            _COMPILED = compiled_step
    return _COMPILED


def warm_up(tasks: Sequence[Task[Any]], n_m: int, n_fingers: int) -> None:
    """Make the compiled step ready before a run starts its clock, if ``tasks`` can take
    it (relative and object tasks only) and numba is installed: nothing otherwise."""
    from .tasks import ObjectTask, RelativeTask

    if tasks and all(type(t) in (ObjectTask, RelativeTask) for t in tasks) and _compiled():
        _COMPILED.warm_up(n_m, n_fingers)


class _Linear:
    """A plan whose tasks all read their rows straight from the configuration (relative
    rows, object rows of an odometry with R_po fixed) with a diagonal Λ, as the compiled
    step (:mod:`~multifinger.control.compiled_step`) takes it: per row of J_s its source
    (0: J_Po/p_o, 1: J_r/p_r) and row, the odometry and its G_Po."""

    def __init__(self, plan: _Plan, odometry: Any, cfg: Configuration):
        self.plan, self.odometry = plan, odometry
        src, idx = [], []
        for x in plan.rows:
            src += [0 if x.kind == "object" else 1] * len(x.index)
            idx += x.index.tolist()
        self.src = np.array(src, dtype=np.intp)
        self.idx = np.array(idx, dtype=np.intp)
        n, nh = cfg.model.n_m, cfg.J_h.shape[0]
        self.G_P = odometry.G_P if odometry is not None else np.zeros((3, nh))
        self.J0, self.p0 = np.zeros((3, n)), np.zeros(3)  # (no object rows: unused)
        self.no_limits = np.ones(n)
        self.n = n

    @staticmethod
    def of(plan: _Plan, cfg: Configuration) -> _Linear | None:
        """The linear form of ``plan``, or None if it has none (or numba is missing)."""
        if plan.diag is None or not plan.rows or not _compiled():
            return None
        odometries = set()
        for x in plan.rows:
            if x.kind == "object":
                odometries.add(x.ts.memory)
            elif x.kind != "relative":
                return None
        if len(odometries) > 1:
            return None
        odometry = odometries.pop() if odometries else None
        if odometry is not None and odometry.G_P is None:  # R_po tracked, or p_o from the tips
            return None
        if cfg.J_h.shape[0] != 6 * cfg.model.n:
            return None
        return _Linear(plan, odometry, cfg)

    def step(self, cfg: Configuration, t: float, mu: float, limits: np.ndarray | None
             ) -> tuple[Stacked, Solution] | None:
        """The step at (cfg, t), or None if the compiled kernel leaves it to the NumPy path
        (nothing is changed then)."""
        plan = self.plan
        xd, ff = plan.xd0.copy(), plan.ff0.copy()
        for x in plan.rows:
            if x.vr is not None:
                xd[x.sl], ff[x.sl] = x.vr(t)
        odo = self.odometry
        if odo is not None:
            last, J0, p0 = odo.last
            prev = last.theta_a
        else:
            last, J0, p0, prev = cfg, self.J0, self.p0, cfg.theta_a
        if limits is None:
            lim, use = self.no_limits, False
        elif type(limits) is np.ndarray and limits.shape == (self.n,) and limits.dtype == np.float64:
            lim, use = limits, True
        else:
            lim, use = np.ascontiguousarray(np.broadcast_to(np.asarray(limits, dtype=float),
                                                            (self.n,))), True
        (status, J, xi, err, rhs, u, s, rank, cond, sat, scale, J1p, p1) = _COMPILED.linear_step(
            cfg.J_h, cfg.J_r, cfg.p_r, cfg.theta_a, prev, J0, p0, self.G_P, self.src, self.idx,
            xd, ff, plan.diag, mu, lim, use)
        if status:
            return None
        if odo is not None and last is not cfg:
            odo.advance(cfg, J1p, p1)
        states, targets = {}, {}
        for name, sl in zip(plan.names, plan.sls, strict=True):
            states[name] = xi[sl]
            targets[name] = xd[sl]
        st = Stacked(J, err, ff, rhs, list(plan.labels), dict(plan.slices), states, targets,
                     dict(plan.held0))
        return st, Solution(u, rank, s, cond, sat, scale, mu)


def step(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float,
         state: RunState | None = None, *, damping: Damping = 0.0,
         limits: np.ndarray | None = None, method: str = "pinv") -> tuple[Stacked, Solution]:
    """One control step: :func:`build` then :func:`solve_stacked` with these options, as
    (Stacked, Solution).

    A plan of relative and object rows with a diagonal Λ, solved by the pseudo-inverse with
    a fixed damping, is done by one compiled call when numba is installed
    (:mod:`~multifinger.control.compiled_step`: the same step to ≈ 1e-15 relative; the
    singular values by Jacobi rotations instead of LAPACK's); any other step, and any step
    the kernel cannot decide (NaN/inf, a zero speed limit), by the NumPy path."""
    run = state if state is not None else RunState.start(tasks, cfg, meas)
    if method == "pinv" and (type(damping) is float or type(damping) is int) and \
            0.0 <= damping < math.inf:
        plan = _Plan.of(tasks, run)
        lin = plan.linear
        if lin is False:
            lin = plan.linear = _Linear.of(plan, cfg)
        if lin is not None:
            assert isinstance(lin, _Linear)
            got = lin.step(cfg, t, float(damping), limits)
            if got is not None:
                return got
    st = build(tasks, cfg, meas, t, run)
    return st, solve_stacked(st, damping=damping, limits=limits, method=method)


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


_LAPACK: Any = None  # scipy.linalg.lapack, imported on first use


def _lapack() -> Any:
    global _LAPACK
    if _LAPACK is None:
        from scipy.linalg import lapack

        _LAPACK = lapack
    return _LAPACK


def _svd(J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The thin SVD J = U diag(s) Vᵀ by LAPACK's dgesdd (``np.linalg.svd``'s own routine,
    called without its per-call wrapping: a few µs on the 4 × 4 of a step)."""
    if J.dtype == np.float64:
        U, s, Vt, info = _lapack().dgesdd(J, compute_uv=1, full_matrices=0)
        if info == 0:
            return U, s, Vt
    U, s, Vt = np.linalg.svd(J, full_matrices=False)  # did not converge: numpy's (raises)
    return U, s, Vt


def _singular_values(J: np.ndarray) -> np.ndarray:
    """The singular values of J, largest first (dgesdd without U, V)."""
    if J.dtype == np.float64:
        _, s, _, info = _lapack().dgesdd(J, compute_uv=0, full_matrices=0)
        if info == 0:
            return s
    return np.linalg.svd(J, compute_uv=False)


#: how :func:`solve_stacked` inverts J_s: the minimum-norm pseudo-inverse (the thesis's
#: J_s^†) or a basic solution (MATLAB's backslash, the author's 4.2.6 code)
METHODS = ("pinv", "basic")


#: the largest condition number σ_max/σ_min for which :func:`solve_stacked` solves a full-rank,
#: undamped square step directly (LU) instead of through U and V: the two agree to
#: ≈ cond · 1e-16 relative, i.e. to 1e-12 or better.  A wide J_s is solved through the
#: Cholesky factor of J_s J_sᵀ, whose condition is cond², up to √FAST_COND_MAX
FAST_COND_MAX = 1e2


def _direct_solve(J: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The minimum-norm solution of J u = b for J of full row rank, well conditioned: J⁻¹b
    (square) or Jᵀ (J Jᵀ)⁻¹ b (wide) (= J^† b, 3.21); None if LAPACK reports a failure."""
    m, n = J.shape
    lp = _lapack()
    if m == n:
        _, _, u, info = lp.dgesv(J, b)
        return u if info == 0 else None
    _, y, info = lp.dposv(J @ J.T, b)
    return J.T @ y if info == 0 else None


def _mu(damping: Damping, smin: float, sigma_threshold: float, error: np.ndarray) -> float:
    """μ of ``damping`` (see :func:`solve_stacked`) at the step's σ_min and ξ̃."""
    if type(damping) is float or type(damping) is int:  # the common case
        mu = float(damping)
    elif isinstance(damping, str):
        if damping != "adaptive":
            raise ValueError(f"damping must be a number, 'adaptive' or ('error', k), got {damping!r}")
        return float(np.sqrt(max(sigma_threshold**2 - smin**2, 0.0)))
    elif isinstance(damping, (tuple, list)):
        if len(damping) != 2 or damping[0] != "error":
            raise ValueError(f"damping tuple must be ('error', k), got {damping!r}")
        return float(damping[1]) * float(np.linalg.norm(error))
    else:
        mu = float(damping)
    if mu < 0 or not math.isfinite(mu):
        raise ValueError(f"damping must be finite and ≥ 0, got {damping!r}")
    return mu


def solve_stacked(st: Stacked, *, damping: Damping = 0.0, sigma_threshold: float = 1e-2,
                  limits: np.ndarray | None = None, method: str = "pinv") -> Solution:
    """Solve one stacked step.

    ``damping``: 0 (pseudo-inverse), a float μ (fixed DLS), ``"adaptive"`` (μ grows as the
    smallest singular value σ_min falls below ``sigma_threshold``: μ² = σ_t² − σ_min²), or
    ``("error", k)``: μ = k‖ξ̃‖ (error-dependent, Levenberg–Marquardt style).
    ``limits``: per-motor |u| bounds; if any is exceeded, u is scaled uniformly (direction kept).
    ``method``: ``"pinv"`` (minimum-norm u, the default) or ``"basic"`` (:func:`basic_solve`,
    undamped only).

    The singular values σ of J_s are always computed (rank, condition, the log).  An
    undamped step of full row rank with σ_max/σ_min ≤ :data:`FAST_COND_MAX` (wide J_s:
    its square root) is solved directly (:func:`_direct_solve`); any other by the SVD,
    u = V diag(σ/(σ² + μ²)) Uᵀ b.
    """
    if method not in METHODS:
        raise ValueError(f"solver method must be one of {METHODS}, got {method!r}")
    J, b = st.J_s, st.rhs
    m, n = J.shape
    u: np.ndarray | None = None
    if J.size and J.dtype == np.float64:  # the singular values (dgesdd without U, V)
        _, s, _, info = (_LAPACK or _lapack()).dgesdd(J, compute_uv=0, full_matrices=0)
        if info:
            s = _singular_values(J)
    else:
        s = _singular_values(J) if J.size else np.zeros(0)
    sv = s.tolist()
    s0, smin = (sv[0], sv[-1]) if sv else (0.0, 0.0)
    mu = damping if type(damping) is float and 0.0 <= damping < math.inf else \
        _mu(damping, smin, sigma_threshold, st.error)
    tol = 1e-9 * max(1.0, s0) if sv else 0.0
    if method == "basic":
        if mu != 0.0:
            raise ValueError("solver method 'basic' is undamped: damping must be 0")
        u = basic_solve(J, b, tol)
    elif (mu == 0.0 and m <= n and s.shape[0] == m and m and smin > tol
          and s0 <= (FAST_COND_MAX if m == n else math.sqrt(FAST_COND_MAX)) * smin):
        if m == n:  # J⁻¹ b by LU (_direct_solve's square case, inline)
            _, _, u, info = _LAPACK.dgesv(J, b)
            if info:
                u = None
        else:
            u = _direct_solve(J, b)
    if u is None:  # one SVD serves the pseudo-inverse, the damped solution, the diagnostics
        if J.size:
            U, s, Vt = _svd(J)
        else:
            U, s, Vt = np.zeros((m, 0)), np.zeros(0), np.zeros((0, n))
        s0, smin = (float(s[0]), float(s[-1])) if s.size else (0.0, 0.0)
        mu = _mu(damping, smin, sigma_threshold, st.error)
        tol = 1e-9 * max(1.0, s0) if s.size else 0.0
        # u = V diag(σ/(σ² + μ²)) Uᵀ b  (μ = 0: V diag(1/σ) Uᵀ b over the non-zero σ)
        if mu == 0.0:
            inv = 1.0 / s if smin > tol else np.where(s > tol, 1.0 / np.where(s > tol, s, 1.0), 0.0)
        else:
            inv = s / (s * s + mu * mu)
        u = Vt.T @ (inv * (U.T @ b))
    scale, sat = 1.0, False
    if limits is not None and u.size:
        lim = limits.tolist() if type(limits) is np.ndarray and limits.shape == (n,) else \
            np.broadcast_to(np.asarray(limits, dtype=float), (n,)).tolist()
        if min(lim) > 0.0:  # inf limits → 0
            over = max(map(truediv, map(abs, u.tolist()), lim))
        else:  # a zero (or NaN) limit: NumPy's division (|u|/0 = inf, 0/0 = NaN)
            over = float(np.max(np.abs(u) / np.asarray(limits, dtype=float)))
        if over > 1.0:
            scale, sat = 1.0 / over, True
            u = u / over
    rank = s.shape[0] if smin > tol else int(np.sum(s > tol))
    cond = s0 / smin if smin > tol else float("inf")
    return Solution(u, rank, s, cond, sat, scale, mu)


def solve(tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, t: float, *,
          damping: Damping = 0.0, limits: np.ndarray | None = None,
          state: RunState | None = None, method: str = "pinv") -> np.ndarray:
    """u for the stacked tasks at (cfg, meas, t) (3.21); ``state`` as for :func:`build`."""
    return step(tasks, cfg, meas, t, state, damping=damping, limits=limits, method=method)[1].u
