"""The grasp record of the MuJoCo plant: one sample of the ball, the pad forces and the
grasp frame per drive chunk, the rules that call the ball lost, and the grasp metrics
(docs/physics.md, "Metrics")."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

#: a contact whose cone usage is at least this is counted as on the cone (sliding)
ON_CONE = 0.99

KEYS = ("t", "ball", "fn", "ft", "npad", "ncon", "still", "grasp_rel", "cone")


def cone_usage(model: Any, data: Any, ball_geom: int, pad_of: dict[int, int], n: int
               ) -> tuple[np.ndarray, float]:
    """How far each ball contact's force is into MuJoCo's elliptic friction cone:
    ‖(f_1/μ_1, …, f_{d−1}/μ_{d−1})‖ / f_n with the contact's own condim d and friction
    (μ_1 = μ_2 = slide, μ_3 = spin: condim 4 gives (f_t1² + f_t2²)/μ² + τ²/μ_spin² ≤ f_n²),
    forces in the contact frame (``mj_contactForce``).  1 = on the cone (sliding or about
    to), 0 = no friction used.  Returns (the largest per pad, (n,); the largest over
    non-pad ball contacts, 0 without any); a contact with f_n ≤ 0 counts as 0."""
    import mujoco

    per_pad = np.zeros(n)
    other = 0.0
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if ball_geom not in (g1, g2) or c.dist > 0:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        mu = c.friction
        s2 = 0.0
        for j in range(1, int(c.dim)):
            m = float(mu[j - 1])
            if m > 0:  # a zero coefficient admits no force in that direction
                s2 += (float(f6[j]) / m) ** 2
        u = math.sqrt(s2) / float(f6[0]) if f6[0] > 0 else 0.0
        k = pad_of.get(g2 if g1 == ball_geom else g1)
        if k is None:
            other = max(other, u)
        else:
            per_pad[k] = max(per_pad[k], u)
    return per_pad, other


class GraspRecord:
    """Samples taken every drive chunk, and when the ball was lost.

    Lost (``lost_at``, s of run time): no pad contact for ``lost_contact_time`` s, or the
    ball displaced more than ``drop_distance`` m along the unit gravity vector ``g_hat``
    (None: zero gravity, no drop test) from ``ball0``.  The rules apply only once ``ball0``
    is set (the weld released)."""

    def __init__(self, g_hat: np.ndarray | None, drop_distance: float, lost_contact_time: float):
        self.g_hat = g_hat
        self.drop_distance = float(drop_distance)
        self.lost_contact_time = float(lost_contact_time)
        self.samples: dict[str, list[Any]] = {k: [] for k in KEYS}
        self.lost_at: float | None = None
        self.ball0: np.ndarray | None = None  # the drop test measures from here
        self.rel0: np.ndarray | None = None  # ball in the grasp frame at t = 0 (drift origin)
        self.held_from = 0.0  # run time from which the hand holds the ball (a rig's release)
        self._no_pad_since: float | None = None

    def __len__(self) -> int:
        return len(self.samples["t"])

    def clear(self) -> None:
        """Forget the samples (the loss state is kept)."""
        self.samples = {k: [] for k in KEYS}

    def restart(self, ball0: np.ndarray | None, rel0: np.ndarray | None, lost: bool) -> None:
        """Start the experiment's record: no samples, drift measured from ``rel0``, drops
        from ``ball0`` (None: a rig holds the ball, no loss rules until :meth:`release`);
        ``lost``: the ball was already lost (at t = 0)."""
        self.clear()
        self.held_from = 0.0
        self.ball0 = ball0
        self.rel0 = rel0
        self.lost_at = 0.0 if lost else None
        self._no_pad_since = None

    def release(self, t: float, ball0: np.ndarray, rel0: np.ndarray) -> None:
        """The rig let the ball go at run time ``t``: from now the hand holds it, the loss
        rules apply (drops measured from ``ball0``) and drift is measured from ``rel0``."""
        self.held_from = float(t)
        self.ball0 = np.asarray(ball0, dtype=float).copy()
        self.rel0 = np.asarray(rel0, dtype=float).copy()
        self._no_pad_since = None

    def add_time(self, t: float) -> None:
        """A sample without a ball (no object: only the time)."""
        self.samples["t"].append(t)

    def add(self, t: float, ball: np.ndarray, fn: np.ndarray, ft: np.ndarray, npad: np.ndarray,
            ncon: int, still: bool, rel: np.ndarray, cone: np.ndarray | None = None) -> None:
        """One sample; applies the loss rules.  ``cone``: the elliptic-cone usage per pad
        and, last, of the non-pad contacts (:func:`cone_usage`; None: not measured)."""
        S = self.samples
        S["cone"].append(np.full(len(fn) + 1, np.nan) if cone is None else cone)
        S["t"].append(t)
        S["ball"].append(ball)
        S["fn"].append(fn)
        S["ft"].append(ft)
        S["npad"].append(npad)
        S["ncon"].append(ncon)
        S["still"].append(still)
        S["grasp_rel"].append(rel)
        if self.ball0 is None or self.lost_at is not None:
            return
        if npad.sum() == 0:
            if self._no_pad_since is None:
                self._no_pad_since = t
            elif t - self._no_pad_since >= self.lost_contact_time - 1e-12:
                self.lost_at = float(self._no_pad_since)
        else:
            self._no_pad_since = None
        # "falls > 5 cm": displacement along the unit vector of the gravity option (world =
        # palm frame; no drop test in zero gravity); commanded motions of the held ball
        # across gravity (e.g. hvs-planar's ±5 cm in y) are not drops
        if (self.lost_at is None and self.g_hat is not None
                and float(np.dot(ball - self.ball0, self.g_hat)) > self.drop_distance):
            self.lost_at = float(t)


def true_error_figures(rec: GraspRecord, ref: Callable[[float], Any], rows: list[int] | None,
                       *, tol: float | None = None, settle: float = 0.0) -> dict[str, Any]:
    """The object task's error figures measured on the **real** ball over the whole run (after
    a loss too: the ball is wherever it fell), every drive chunk: e = p_ball[rows] − p_d(t).
    The figures mean what experiments.metrics computes from the controller's error (SI, m):
    ``convergence_time`` (first t after which max|e_i| ≤ ``tol`` stays so; None if never),
    ``initial_error``, ``max_err_after_convergence``, ``max_err_after_settle`` and
    ``rms_err_after_settle`` (t ≥ ``settle``), plus ``max_err`` over the run."""
    L = rec.samples
    t = np.asarray(L["t"], dtype=float)
    out: dict[str, Any] = {"tol": tol, "settle": float(settle), "samples": int(len(t)),
                           "source": "plant"}
    if not len(t) or not L["ball"]:
        return out
    ball = np.asarray(L["ball"], dtype=float)
    r = np.array([np.atleast_1d(np.asarray(ref(float(tt)), dtype=float)) for tt in t])
    E = (ball if rows is None else ball[:, rows]) - r
    e = np.max(np.abs(E), axis=1)
    out["initial_error"] = float(e[0])
    out["max_err"] = float(e.max())
    if tol is None:  # as experiments.metrics: 5 % of the initial error
        tol = max(0.05 * float(e[0]), 1e-9)
        out["tol"] = tol
    tc = None
    if e[-1] <= tol:
        bad = np.nonzero(e > tol)[0]
        tc = float(t[0]) if bad.size == 0 else float(t[min(bad[-1] + 1, len(t) - 1)])
    out["convergence_time"] = tc
    out["max_err_after_convergence"] = None if tc is None else float(e[t >= tc].max())
    sel = t >= settle
    out["max_err_after_settle"] = float(e[sel].max()) if sel.any() else None
    out["rms_err_after_settle"] = float(np.sqrt(np.mean(E[sel] ** 2))) if sel.any() else None
    return out


def score(rec: GraspRecord, g: dict[str, Any], *, n: int, mu: float,
          ref: Callable[[float], Any] | None, ref_rows: list[int] | None,
          settle: dict[str, Any]) -> None:
    """Fill ``g`` with the grasp metrics of the held phase (from ``held_from``, up to
    ``lost_at``): drift of the ball in the grasp frame, its rate in still phases, pad
    forces, friction used (ft/fn against μ), contacts and, with a reference ``ref`` (rows ``ref_rows``), the ball's true
    tracking error.  ``settle``: the acquisition's settle drift figures."""
    L0 = rec.samples
    beg = int(np.searchsorted(np.asarray(L0["t"]), rec.held_from - 1e-12))  # a rig's hold: not the hand's
    beg = min(beg, max(len(L0["t"]) - 1, 0))
    L = {k: v[beg:] for k, v in L0.items()}
    t = np.asarray(L["t"])
    end = len(t) if rec.lost_at is None else int(np.searchsorted(t, rec.lost_at))
    end = max(end, 1)
    rel = np.asarray(L["grasp_rel"])[:end]
    rel0 = rec.rel0 if rec.rel0 is not None else rel[0]
    drift = np.linalg.norm(rel - rel0, axis=1) * 1e3
    held_samples = end >= 2  # lost at once (e.g. during the settle): no held phase
    g["drift_max_mm"] = float(drift.max()) if held_samples else None
    g["drift_final_mm"] = float(drift[-1]) if held_samples else None
    g["drift_rate_still_mm_s"] = _still_drift_rate(t, rel, np.asarray(L["still"])[:end], end)
    g["settle_drift_mm"] = settle.get("settle_drift_mm")
    g["settle_drift_rate_mm_s"] = settle.get("settle_drift_rate_mm_s")
    fn = np.asarray(L["fn"])[:end]
    ft = np.asarray(L["ft"])[:end]
    g["normal_force"] = {
        f"finger_{k + 1}": {"min": float(fn[:, k].min()), "mean": float(fn[:, k].mean()),
                            "max": float(fn[:, k].max())}
        for k in range(n)}
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(fn > 1e-6, ft / np.maximum(fn, 1e-12), np.nan)
    usage = float(np.nanmax(ratio)) if np.any(np.isfinite(ratio)) else None
    g["friction_ratio_max"] = usage  # |f_t| / f_n of the summed pad forces (no torsion)
    cone = np.asarray(L["cone"], dtype=float)[:end]  # per pad, then non-pad contacts
    measured = held_samples and cone.size > 0 and bool(np.any(np.isfinite(cone)))
    if measured:  # the full cone, torsion included
        worst = np.nanmax(np.where(np.isfinite(cone), cone, -np.inf), axis=1)
        on = worst >= ON_CONE
        g["friction_cone_usage_max"] = float(worst.max())
        g["friction_cone_margin"] = 1.0 - g["friction_cone_usage_max"]
        g["friction_cone_on_fraction"] = float(np.mean(on))
        g["friction_cone_on_time_s"] = float(np.sum(np.diff(t[:end], prepend=0.0)[on]))
        g["friction_cone_last_on_s"] = float(t[:end][on][-1]) if on.any() else None
        g["friction_cone_usage_per_finger"] = {
            f"finger_{k + 1}": float(np.nanmax(cone[:, k])) for k in range(n)}
    else:  # not measured, or no held phase: the tangential ratio against μ (no torsion)
        g["friction_cone_usage_max"] = None
        g["friction_cone_margin"] = None if usage is None or mu == 0 else float(1 - usage / mu)
        g["friction_cone_on_fraction"] = g["friction_cone_on_time_s"] = None
        g["friction_cone_last_on_s"] = None
        g["friction_cone_usage_per_finger"] = None
    g["friction_ratio_per_finger"] = {
        f"finger_{k + 1}": (float(np.nanmax(ratio[:, k])) if np.any(np.isfinite(ratio[:, k])) else None)
        for k in range(n)}
    g["n_contacts_max"] = int(np.max(L["ncon"][:end]))
    g["non_pad_contacts"] = bool(np.any(np.asarray(L["ncon"][:end]) > np.asarray(L["npad"][:end]).sum(axis=1)))
    if ref is not None and end >= 2:
        ball = np.asarray(L["ball"])[:end]
        r = np.array([np.atleast_1d(np.asarray(ref(float(tt)), dtype=float)) for tt in t[:end]])
        e = (ball if ref_rows is None else ball[:, ref_rows]) - r
        en = np.linalg.norm(e, axis=1) * 1e3
        g["tracking_error_max_mm"] = float(en.max())
        g["tracking_error_rms_mm"] = float(np.sqrt(np.mean(en ** 2)))
        tail = t[:end] >= min(10.0, 0.5 * t[end - 1])
        g["tracking_error_max_after_10s_mm"] = float(en[tail].max()) if tail.any() else None
    else:
        g["tracking_error_max_mm"] = g["tracking_error_rms_mm"] = None
        g["tracking_error_max_after_10s_mm"] = None


def _still_drift_rate(t: np.ndarray, rel: np.ndarray, still: np.ndarray, end: int) -> float | None:
    """Largest |Δrel| / Δt (mm/s) over the runs of still samples lasting ≥ 0.2 s."""
    rates = []
    i = 0
    while i < end:
        if still[i]:
            j = i
            while j + 1 < end and still[j + 1]:
                j += 1
            if t[j] - t[i] >= 0.2:
                rates.append(np.linalg.norm(rel[j] - rel[i]) * 1e3 / (t[j] - t[i]))
            i = j + 1
        else:
            i += 1
    return float(max(rates)) if rates else None
