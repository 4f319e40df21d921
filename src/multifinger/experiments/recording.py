"""The thesis author's own recording of his 12-DoF run (section 4.2.6, the data behind
Figs. 4.14–4.15): load it and decode it.

The file is ``12DOF_exp.mat`` from the author's public repository
teteuZ/GripperKinematicControl (``experiments/recordings/README.md``).  :func:`decode` recovers, from the
data alone, everything a replay needs:

* the author's start θ_0 (his ``joint_ctrl_vec`` holds θ *after* each step, his first step
  is integrated with h = 0.05 s) and the sign of his finger-3 scissor joint (our θ_34 = −his);
* the loop's timing: step k integrates θ += h_k·u_k with h_k = t_k − t_{k−1} (the previous
  step's measured duration), and the reference is evaluated at the recorded t_k, whose
  origin is the start of the pre-grasp;
* the pre-grasp (fingertips to the contact points of a ball of radius 30 mm at
  (0, 0, 60) mm, u = J_Ph^† 5 e, until ‖e‖ < 10⁻³ mm) and the switch ``it_ctrl``;
* the gains (v = K ξ̃ + ξ̇_d per row: 5 for the object, 10 for the relative positions);
* the object reference, x = y = 20 sin ωt, z = 50 + 20 cos ωt with ω = 2π/5 (an ellipse in
  the plane x = y, errata 15), and the relative reference p_r at the end of the pre-grasp;
* the object-phase solver: every step leaves θ_k3 still (three zero joint rates out of 12),
  a basic solution of J_s u = v (MATLAB's backslash), not the pseudo-inverse (errata 17).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..grasp import Grasp
from ..model.hand12 import hand12dof
from .grasping import contact_points_12dof

MM = 1e-3
RECORDING_FILE = "12DOF_exp.mat"
SOURCE = "teteuZ/GripperKinematicControl (the thesis author's public repository)"
#: θ_ours = AUTHOR_SIGN · θ_author: the author's 12-DoF kinematics turn finger 3's scissor
#: joint the other way, p_3,x = −(l_c + l_0) sin θ_C4 − 36.5 mm (``Hand_Direct_Kinematics_Free``)
AUTHOR_SIGN = np.array([1.0] * 11 + [-1.0])
#: the author's loop integrates its first step with h = 0.05 s, then each step with the
#: previous step's measured duration (``h = toc``)
AUTHOR_FIRST_HOLD = 0.05
#: names of the nine recorded state rows in each phase
PREGRASP_STATES = tuple(f"p{k}.{c}" for k in (1, 2, 3) for c in "xyz")
OBJECT_STATES = tuple([f"po.{c}" for c in "xyz"] + [f"p{a}{a + 1}.{c}" for a in (1, 2) for c in "xyz"])


#: the author's recordings ship with the package (``experiments/recordings/``, its README)
RECORDINGS_DIR = Path(__file__).resolve().parent / "recordings"


def find_recording(name: str | Path = RECORDING_FILE) -> Path:
    """The recording's path: ``name`` itself (absolute or from the working directory), else
    the copy shipped with the package (``multifinger/experiments/recordings/``)."""
    p = Path(name)
    candidates = [p]
    if not p.is_absolute():
        candidates.append(RECORDINGS_DIR / p.name)
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError(
        f"recording {str(name)!r} not found (looked in {', '.join(str(c) for c in candidates)}); "
        f"it is {p.name} from {SOURCE}: pass --set recording.file=PATH")


@dataclass(frozen=True)
class Recording:
    """The author's logged loop, in our joint convention (mm, rad, s; column k = step k)."""

    path: Path
    t: np.ndarray        # (N,) loop time stamps t_k
    ref: np.ndarray      # (9, N) ξ_d
    state: np.ndarray    # (9, N) ξ: fingertips p_1..p_3 in the pre-grasp, [p_o; p_r] after
    error: np.ndarray    # (9, N) ξ_d − ξ
    v: np.ndarray        # (9, N) task-space command
    theta: np.ndarray    # (12, N) θ after step k
    dtheta: np.ndarray   # (12, N) joint rates u_k
    it_ctrl: int         # first step of the object controller (0-based)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    def holds(self, first: float = AUTHOR_FIRST_HOLD) -> np.ndarray:
        """h_k of θ_k = θ_{k−1} + h_k u_k: h_0 = ``first``, h_k = t_k − t_{k−1}."""
        return np.concatenate([[first], np.diff(self.t)])

    def theta_before(self, theta0) -> np.ndarray:
        """(12, N) θ in effect at step k (θ_0, then θ after step k − 1)."""
        return np.column_stack([np.asarray(theta0, dtype=float), self.theta[:, :-1]])


def load_recording(path: str | Path = RECORDING_FILE) -> Recording:
    """Read ``12DOF_exp.mat`` (scipy.io.loadmat) into a :class:`Recording`."""
    from scipy.io import loadmat

    p = find_recording(path)
    d = loadmat(str(p))
    try:
        t = np.asarray(d["time_vec"], dtype=float).ravel()
        it_ctrl = int(np.asarray(d["it_ctrl"]).ravel()[0]) - 1  # MATLAB counts from 1
        mats = {k: np.asarray(d[k], dtype=float) for k in
                ("ref_vec", "state_vec", "error_vec", "v_ctrl_vec", "joint_ctrl_vec", "dstate_vec")}
    except KeyError as exc:
        raise ConfigError(f"{p}: not the author's 12-DoF recording (no {exc.args[0]!r})") from None
    n = t.shape[0]
    want = {"ref_vec": 9, "state_vec": 9, "error_vec": 9, "v_ctrl_vec": 9, "joint_ctrl_vec": 12,
            "dstate_vec": 12}
    for k, rows in want.items():
        if mats[k].shape != (rows, n):
            raise ConfigError(f"{p}: {k} has shape {mats[k].shape}, expected ({rows}, {n})")
    if not 0 < it_ctrl < n - 1:
        raise ConfigError(f"{p}: it_ctrl = {it_ctrl + 1} is outside the run (1..{n})")
    s = AUTHOR_SIGN[:, None]
    return Recording(p, t, mats["ref_vec"], mats["state_vec"], mats["error_vec"], mats["v_ctrl_vec"],
                     mats["joint_ctrl_vec"] * s, mats["dstate_vec"] * s, it_ctrl)


# ------------------------------------------------------------------------------ decoding
def recorded_states(hand, theta: np.ndarray, grasp: Grasp | None = None) -> np.ndarray:
    """The nine recorded quantities at θ (mm): the fingertips p_1..p_3 if ``grasp`` is
    None (pre-grasp), else [p_o; p_12; p_23] with p_o = mean(p_k − R_po r_ko)."""
    P = hand.configuration(theta, policy="clip").fingertip_positions
    if grasp is None:
        return P.reshape(-1) / MM
    return np.concatenate([grasp.object_position(P), P[0] - P[1], P[1] - P[2]]) / MM


def fit_ellipse(t: np.ndarray, X: np.ndarray) -> dict:
    """Least-squares p(t) = c + u cos ωt + v sin ωt (the ``ellipse`` reference) to samples X
    (3, n): linear in (c, u, v) for each ω, ω by a bounded scalar search. Residual in X's unit."""
    from scipy.optimize import minimize_scalar

    def coeffs(w):
        A = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
        C = np.linalg.lstsq(A, X.T, rcond=None)[0]
        return C, A @ C - X.T

    span = float(t[-1] - t[0])
    grid = np.linspace(2 * np.pi / span, np.pi / float(np.median(np.diff(t))), 4000)
    w0 = grid[int(np.argmin([np.sum(coeffs(w)[1] ** 2) for w in grid]))]
    dw = grid[1] - grid[0]
    w = float(minimize_scalar(lambda w: float(np.sum(coeffs(w)[1] ** 2)), bounds=(w0 - dw, w0 + dw),
                              method="bounded", options={"xatol": 1e-15}).x)
    C, res = coeffs(w)
    return {"center": C[0].tolist(), "u": C[1].tolist(), "v": C[2].tolist(), "omega": w,
            "residual_max": float(np.max(np.abs(res)))}


def fit_gains(error: np.ndarray, v: np.ndarray, rate: np.ndarray | None = None) -> dict:
    """Per row, least squares v_i = K_i ξ̃_i + f_i ξ̇_d,i (f_i = 1 for the thesis's law, 3.33;
    without ``rate`` a constant c_i instead): K, f (or c) and the worst residual per row."""
    K, f, res = [], [], []
    for i in range(error.shape[0]):
        second = np.ones_like(error[i]) if rate is None or not np.any(rate[i]) else rate[i]
        A = np.column_stack([error[i], second])
        c = np.linalg.lstsq(A, v[i], rcond=None)[0]
        K.append(float(c[0]))
        f.append(float(c[1]))
        res.append(float(np.max(np.abs(A @ c - v[i]))))
    return {"K": K, "f": f, "residual_max": res}


def basic_zero_joints(dtheta: np.ndarray, tol: float = 0.0) -> list[list[int]]:
    """The distinct sets of joints whose rate is exactly zero (|u_i| ≤ tol), over the steps."""
    sets = {tuple(int(i) for i in np.flatnonzero(np.abs(col) <= tol)) for col in dtheta.T}
    return [list(s) for s in sorted(sets)]


def decode(rec: Recording, hand=None) -> dict:
    """Everything the replay needs, recovered from the recording (see the module docstring),
    with the residual of each fit (mm, mm/s or rad/s)."""
    hand = hand12dof() if hand is None else hand
    it, holds = rec.it_ctrl, rec.holds()
    pre, obj = slice(0, it), slice(it, None)
    # integration: θ_k − θ_{k−1} = h_k u_k (k ≥ 1) → the start θ_0 from step 0
    step_res = float(np.max(np.abs(np.diff(rec.theta, axis=1) - holds[1:] * rec.dtheta[:, 1:])))
    theta0 = rec.theta[:, 0] - AUTHOR_FIRST_HOLD * rec.dtheta[:, 0]
    before = rec.theta_before(theta0)
    # the pre-grasp targets: fingertips on a ball (contacts r_ko of 4.2.6)
    targets = rec.ref[:, 0].reshape(3, 3)
    center = targets.mean(axis=0)
    radius = float(np.mean(np.linalg.norm(targets - center, axis=1)))
    r_ko = contact_points_12dof(radius * MM) / MM
    grasp = Grasp(r_ko * MM, np.eye(3))
    fk_pre = max(float(np.max(np.abs(recorded_states(hand, before[:, k]) - rec.state[:, k])))
                 for k in range(it))
    fk_obj = max(float(np.max(np.abs(recorded_states(hand, before[:, k], grasp) - rec.state[:, k])))
                 for k in range(it, rec.n))
    # the object reference: the fit, then its closed form (fit rounded to 1e-6 mm and a
    # period of 1e-6 s), and the closed form's residual against every recorded sample
    ell = fit_ellipse(rec.t[obj], rec.ref[:3, obj])
    period = round(2 * np.pi / ell["omega"], 6)
    closed = {k: (np.round(ell[k], 6) + 0.0).tolist() for k in ("center", "u", "v")}
    closed["omega"] = 2 * np.pi / period
    closed["period"] = period
    w = closed["omega"]
    c, u, v = (np.asarray(closed[k])[:, None] for k in ("center", "u", "v"))
    tt = rec.t[obj][None, :]
    closed["residual_max"] = float(np.max(np.abs(c + u * np.cos(w * tt) + v * np.sin(w * tt)
                                                 - rec.ref[:3, obj])))
    rate = -u * w * np.sin(w * tt) + v * w * np.cos(w * tt)
    rate9 = np.vstack([rate, np.zeros((6, rate.shape[1]))])
    g_pre = fit_gains(rec.error[:, pre], rec.v[:, pre])
    g_obj = fit_gains(rec.error[:, obj], rec.v[:, obj], rate9)
    p_end = rec.state[:, it - 1].reshape(3, 3)
    pr_end = np.concatenate([p_end[0] - p_end[1], p_end[1] - p_end[2]])
    e_norm = np.linalg.norm(rec.error[:, pre], axis=0)
    # the pre-grasp solver: is u the minimum-norm J^† v?
    pinv_res = 0.0
    for k in range(it):
        cfg = hand.configuration(before[:, k], policy="clip")
        J = np.vstack([cfg.J_F[i][:3] for i in range(hand.n)])
        pinv_res = max(pinv_res, float(np.max(np.abs(np.linalg.pinv(J) @ (rec.v[:, k] * MM)
                                                     - rec.dtheta[:, k]))))
    return {
        "steps": rec.n, "it_ctrl": it, "t_switch": float(rec.t[it]),
        "step_residual": step_res, "first_hold": AUTHOR_FIRST_HOLD,
        "hold_median": float(np.median(holds[1:])),
        "theta0": theta0.tolist(), "theta0_author_deg": np.rad2deg(theta0 * AUTHOR_SIGN).tolist(),
        "fk_error_max_pregrasp": fk_pre, "fk_error_max_object": fk_obj,
        "ball_center": center.tolist(), "ball_radius": radius,
        "pregrasp_gain": g_pre, "pregrasp_tol": 1e-3,
        "pregrasp_stop_rule": bool(np.all(e_norm[:-1] >= 1e-3) and e_norm[-1] < 1e-3),
        "pregrasp_pinv_residual": pinv_res,
        "object_gain": {k: val[:3] for k, val in g_obj.items()},
        "relative_gain": {k: val[3:] for k, val in g_obj.items()},
        "reference_fit": ell, "reference": closed,
        "relative_reference": pr_end.tolist(),
        "relative_reference_residual": float(np.max(np.abs(rec.ref[3:, obj] - pr_end[:, None]))),
        "object_zero_joints": basic_zero_joints(rec.dtheta[:, obj]),
    }
