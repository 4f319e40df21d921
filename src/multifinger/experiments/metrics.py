"""Metrics of a run (from its log) and the comparison with the thesis's figures.

Every task gets its error figures twice when the plant reports the ball's ground truth
(``truth_ball_x/y/z`` in the log): from the controller's own state (what it believes) and,
under ``<task>.truth``, from the real ball (object tasks: the true position against the
reference; visual tasks: the exact image of the true ball against the reference).  A
figure with no samples to compute it from is None, and ``metrics["missing"]`` says why
("window empty", "never converged").

Checks (the ``[[checks]]`` of a config) compare one metric with the thesis:

* a **bound** ``op`` ∈ {<, <=, >, >=} against ``value`` (the thesis's "< X");
* a **band** around the thesis's "≈ X": ``approx = X`` with ``rel`` (a fraction of |X|) or
  ``abs`` (in the metric's units), or ``band = [lo, hi]`` — failing on both sides;
* an **equality** ``op = "=="`` against ``value`` (a flag such as ``grasp.held``).

``plants = [...]`` restricts a check to those plants (a physics truth such as ``grasp.held``
exists on the MuJoCo plant only); ``deviation`` explains a known failure (it still fails).

Each evaluated check records its ``margin``: the signed distance from our value to the
failing edge, in the check's display unit (``scale`` × metric units), positive inside.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from ..control.log import Log
from ..control.tasks import HybridVisualTask, ImageVisualTask, ObjectTask

_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
CHECK_OPS = (*_OPS, "==")


def _convergence(t: np.ndarray, e: np.ndarray, tol: float) -> float | None:
    """First time after which |e| stays ≤ tol (None if it never does)."""
    ok = e <= tol
    if not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return float(t[0]) if bad.size == 0 else float(t[min(bad[-1] + 1, len(t) - 1)])


def _error_figures(t: np.ndarray, E: np.ndarray, scale: np.ndarray, tol: float, settle: float,
                   name: str, missing: dict[str, str]) -> dict[str, Any]:
    """Convergence time, initial error and the error after convergence / after ``settle`` of
    errors E (rows × samples, SI); ``tol`` and the initial error in config units."""
    e_inf = np.nanmax(np.abs(E) / scale[None, :], axis=1) * 1.0  # in config units
    tc_time = _convergence(t, e_inf, tol)
    m: dict[str, Any] = {"convergence_time": tc_time, "initial_error": float(e_inf[0])}
    if tc_time is None:
        missing[f"{name}.convergence_time"] = f"never converged (outside ±{tol:g} at the end)"
    after = t >= (tc_time if tc_time is not None else t[-1] + 1)
    if after.any():
        Ea = E[after]
        m["max_err_after_convergence"] = float(np.max(np.abs(Ea)))
        m["rms_err_after_convergence"] = float(np.sqrt(np.mean(Ea**2)))
        m["max_err_after_convergence_rows"] = np.max(np.abs(Ea), axis=0).tolist()
    else:
        m["max_err_after_convergence"] = None
        m["rms_err_after_convergence"] = None
        for k in ("max_err_after_convergence", "rms_err_after_convergence"):
            missing[f"{name}.{k}"] = "window empty (never converged)"
    sel = t >= settle
    m["settle"] = settle
    m["max_err_after_settle"] = float(np.max(np.abs(E[sel]))) if sel.any() else None
    m["rms_err_after_settle"] = float(np.sqrt(np.mean(E[sel] ** 2))) if sel.any() else None
    if sel.any():
        m["max_err_after_settle_rows"] = np.max(np.abs(E[sel]), axis=0).tolist()
    else:
        for k in ("max_err_after_settle", "rms_err_after_settle", "max_err_after_settle_rows"):
            missing[f"{name}.{k}"] = f"window empty (no samples at t ≥ {settle:g} s)"
    return m


def compute_metrics(log: Log, built, config: dict) -> dict:
    """Per-task convergence and error figures (controller's and true), control effort, rank
    and conditioning of a run."""
    rows = log.rows
    out: dict = {"steps": len(rows), "duration": float(rows[-1]["t"]) if rows else 0.0, "tasks": {}}
    missing: dict[str, str] = {}
    out["missing"] = missing
    if not rows:
        return out
    t = log.column("t")
    columns = getattr(log, "columns", None)
    has = (lambda c: c in columns) if columns is not None else (lambda c: c in rows[0])
    truth_cols = [f"truth_ball_{c}" for c in "xyz"]
    P_true = np.column_stack([log.column(c) for c in truth_cols]) if all(map(has, truth_cols)) else None
    tcfg = {tc["name"]: tc for tc in config.get("tasks", [])}
    for task in built.tasks:
        tc = tcfg.get(task.name, {})
        E = np.column_stack([log.column(f"{task.name}_err_{i}") for i in range(task.dim)])
        scale = np.array(_row_scale(task))
        tol = float(tc.get("tol", np.nan))
        if not math.isfinite(tol):
            e0 = float(np.nanmax(np.abs(E[0]) / scale))
            tol = max(0.05 * e0, 1e-9)
        settle = float(tc.get("settle", 0.0))
        # tol and initial_error are in the config's units (mm, rad, px, px², ln m);
        # every *_err_* figure is SI (m, rad, px, px², ln m), like log.csv
        m: dict[str, Any] = {"tol": tol, "config_unit": _unit(task), "err_unit": _si_unit(task)}
        m.update(_error_figures(t, E, scale, tol, settle, task.name, missing))
        Xd = np.column_stack([log.column(f"{task.name}_xid_{i}") for i in range(task.dim)])
        X = np.column_stack([log.column(f"{task.name}_xi_{i}") for i in range(task.dim)])
        m["reference_start"] = (Xd[0] / scale).tolist()  # config units (mm, px, ...)
        m["state_end"] = (X[-1] / scale).tolist()
        sel = t >= settle
        if isinstance(task, HybridVisualTask) and 2 in task.rows:
            i = task.rows.index(2)
            de = np.exp(Xd[:, i]) - np.exp(X[:, i])
            m["depth_max_err_after_settle"] = float(np.nanmax(np.abs(de[sel]))) if sel.any() else None
            if not sel.any():
                missing[f"{task.name}.depth_max_err_after_settle"] = (
                    f"window empty (no samples at t ≥ {settle:g} s)")
        if task.may_hold:  # visual tasks log <name>_valid
            v = log.column(f"{task.name}_valid")
            m["dropouts"] = int(np.sum(v == 0))
        if P_true is not None:
            true = _true_state(task, P_true, built, t)
            ref = Xd
            n_grips = getattr(getattr(built, "grasp", None), "n", 0)
            grip_cols = [f"truth_grip_{k + 1}" for k in range(n_grips)]
            if grip_cols and all(map(has, grip_cols)):
                # a force task: the physics' measured grips per finger (docs/force.md §2)
                rows = task.truth_rows(Xd, np.column_stack([log.column(c) for c in grip_cols]))
                if rows is not None:
                    ref, true = rows
            if true is not None:
                Et = ref - true
                mt: dict[str, Any] = {"tol": tol}
                mt.update(_error_figures(t, Et, scale, tol, settle, f"{task.name}.truth", missing))
                mt["state_end"] = (true[-1] / scale).tolist()
                if isinstance(task, HybridVisualTask) and 2 in task.rows:
                    i = task.rows.index(2)
                    de = np.exp(Xd[:, i]) - np.exp(true[:, i])
                    mt["depth_max_err_after_settle"] = (float(np.nanmax(np.abs(de[sel])))
                                                        if sel.any() else None)
                m["truth"] = mt
        out["tasks"][task.name] = m
    n_m = built.hand.n_m
    U = np.column_stack([log.column(f"u_{i}") for i in range(n_m)])
    out["u"] = {
        "max_abs": np.max(np.abs(U), axis=0).tolist(),
        "max_abs_after_first": (np.max(np.abs(U[1:]), axis=0).tolist() if len(U) > 1 else [0.0] * n_m),
        "max_abs_all": float(np.max(np.abs(U))),
        "max_abs_all_after_first": float(np.max(np.abs(U[1:]))) if len(U) > 1 else 0.0,
        "saturation_count": int(np.nansum(log.column("saturated"))),
    }
    if len(U) <= 1:
        missing["u.max_abs_all_after_first"] = "window empty (one sample)"
    settle = float(config.get("u_settle", 0.0))
    sel = t >= settle
    out["u"]["settle"] = settle
    out["u"]["max_abs_all_after_settle"] = float(np.max(np.abs(U[sel]))) if sel.any() else None
    if not sel.any():
        missing["u.max_abs_all_after_settle"] = f"window empty (no samples at t ≥ {settle:g} s)"
    out["rank_min"] = int(np.nanmin(log.column("rank")))
    out["cond_max"] = float(np.nanmax(log.column("cond")))
    return out


def _true_state(task, P_true: np.ndarray, built, t: np.ndarray | None = None) -> np.ndarray | None:
    """The task state of the true ball (samples × rows, SI like the log), or None when the
    task has no ball state (finger, relative tasks) or the camera/ball is unknown; with a
    moving camera (``built.camera_motion``) seen by the true camera at each sample's time."""
    if isinstance(task, ObjectTask):
        return P_true[:, task.rows]
    if not isinstance(task, (HybridVisualTask, ImageVisualTask)):
        return None
    cam = getattr(built, "camera", None)
    ball = getattr(built, "ball", None)
    if cam is None or not ball:
        return None
    S = np.full((len(P_true), 3), np.nan)
    motion = getattr(built, "camera_motion", None)
    for k, p in enumerate(P_true):
        try:
            if motion is not None and t is not None:
                cam = motion.camera_at(float(t[k]))
            c, a, z = cam.sphere_image(p, ball["radius"])
        except ValueError:  # the true ball is not in front of the camera
            continue
        S[k] = (c[0], c[1], math.log(z) if isinstance(task, HybridVisualTask) else a)
    return S[:, task.rows]


def _row_scale(task) -> list[float]:
    """Per-row factor from SI to config units: positions m → mm, angles and image rows as is."""
    kind = type(task).__name__
    if kind == "FingerTask":
        return [1e-3 if c < 3 else 1.0 for _, c in task.rows]
    if kind in ("RelativeTask", "ObjectTask"):
        return [1e-3] * task.dim
    return [1.0] * task.dim


def _unit(task) -> str:
    kind = type(task).__name__
    if kind == "FingerTask":
        return " | ".join(sorted({"mm" if c < 3 else "rad" for _, c in task.rows}))
    if kind in ("RelativeTask", "ObjectTask"):
        return "mm"
    if kind == "HybridVisualTask":
        return "px | ln m"
    if kind == "InternalForceTask":
        return "N"
    return "px | px^2"


def _si_unit(task) -> str:
    return _unit(task).replace("mm", "m")


def lookup(metrics: dict, path: str):
    """The value at a dotted metric path (``object.truth.max_err_after_settle``,
    ``u.max_abs.0``; a task's figures are found without the ``tasks.`` prefix)."""
    node = metrics
    for part in path.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and "tasks" in node and part in node["tasks"]:
            node = node["tasks"][part]
        else:
            raise KeyError(path)
    return node


def check_band(c: dict) -> tuple[float, float] | None:
    """(lo, hi) of a band check (``approx`` ± ``rel``·|approx| or ``abs``, or ``band``), in
    metric units; None for a bound or an equality."""
    if "band" in c:
        lo, hi = (float(x) for x in c["band"])
        return (lo, hi) if lo <= hi else (hi, lo)
    if "approx" not in c:
        return None
    x = float(c["approx"])
    d = float(c["abs"]) if "abs" in c else float(c.get("rel", 0.25)) * abs(x)
    return x - d, x + d


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _thesis_text(c: dict, band: tuple[float, float] | None, scale: float, unit: str) -> str:
    if "thesis" in c:
        return str(c["thesis"])
    u = f" {unit}" if unit else ""
    if band is not None:
        return f"in [{_fmt(band[0] * scale)}, {_fmt(band[1] * scale)}]{u}"
    return f"{c.get('op', '<=')} {c['value']}{u}"


def evaluate_checks(checks: list, metrics: dict) -> list[dict]:
    """Each check (see the module docstring) → {metric, thesis, ours, value, op, bound, band,
    unit, margin, pass} (and its ``deviation`` text, if the config explains a known failure);
    a metric with no value fails with the reason (``metrics["missing"]``: "window empty",
    "never converged"; or "no such metric")."""
    out = []
    why_missing = metrics.get("missing", {}) if isinstance(metrics, dict) else {}
    plant = metrics.get("plant") if isinstance(metrics, dict) else None
    for c in checks:
        if "plants" in c and plant is not None and plant not in c["plants"]:
            continue  # scores a quantity this plant does not have (e.g. grasp.held)
        path = c["metric"]
        try:
            v = lookup(metrics, path)
            reason = why_missing.get(path, "no value")
        except KeyError:
            v, reason = None, "no such metric"
        scale = float(c.get("scale", 1.0))
        unit = c.get("unit", "")
        band = check_band(c)
        op = "band" if band is not None else c.get("op", "<=")
        if op != "band" and op not in CHECK_OPS:
            raise ValueError(f"check {path}: op must be one of {list(CHECK_OPS)}")
        if band is None and "value" not in c:
            raise ValueError(f"check {path}: needs a 'value' (bound, equality) or 'approx'/'band'")
        starts_converged = False
        if path.endswith("convergence_time"):
            try:
                task = lookup(metrics, path.rsplit(".", 1)[0])
                starts_converged = task["initial_error"] <= task["tol"]
            except (KeyError, TypeError):
                pass
        margin: float | None = None
        if starts_converged:  # nothing to converge from: the comparison would be empty
            ours, ok = "n/a (starts inside tol)", False
        elif op == "==" and isinstance(v, (bool, np.bool_)):
            ok = bool(v) == bool(c["value"])
            ours = str(bool(v)).lower()
        elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)) \
                or not math.isfinite(float(v)):
            ours, ok = (reason if v is None else str(v)), False
        else:
            x = float(v)
            if band is not None:
                ok = band[0] <= x <= band[1]
                margin = min(x - band[0], band[1] - x) * scale
            elif op == "==":
                ok = x == float(c["value"])
                margin = -abs(x - float(c["value"])) * scale
            else:
                ok = bool(_OPS[op](x, float(c["value"])))
                margin = (float(c["value"]) - x if op in ("<", "<=") else x - float(c["value"])) * scale
            ours = f"{x * scale:.3g} {unit}".strip()
        bound = None if band is not None or isinstance(c.get("value"), bool) else float(c["value"])
        out.append({"metric": path, "thesis": _thesis_text(c, band, scale, unit), "ours": ours,
                    "value": v, "bound": bound, "op": op,
                    "band": None if band is None else [band[0] * scale, band[1] * scale],
                    "unit": unit, "margin": margin, "pass": bool(ok),
                    **({"deviation": c["deviation"]} if _declared(c, plant) else {})})
    return out


def _declared(check: dict, plant: str | None) -> bool:
    """Whether the check's ``deviation`` applies on this plant (``deviation_plants``)."""
    return "deviation" in check and (plant is None or plant in check.get("deviation_plants", [plant]))


def on_truth(checks: list, metrics: dict) -> list:
    """The checks as a physical plant judges them: a plant that scored a grasp
    (``metrics["grasp"]``) measured the real object, so each check of a task figure with a
    true counterpart scores that instead — ``<task>.truth.<figure>`` (the logged truth, the
    same figure at the loop's samples), else the plant's own ``grasp.truth.<task>.<figure>``
    (every drive chunk) — the rest (a check already on the truth, ``u.*``, relative tasks)
    as they are."""
    g = metrics.get("grasp")
    if not isinstance(g, dict):
        return list(checks)
    out = []
    for c in checks:
        task, _, fig = str(c["metric"]).partition(".")
        if fig.startswith("truth."):
            out.append(c)
            continue
        for path in (f"{task}.truth.{fig}", f"grasp.truth.{task}.{fig}"):
            try:
                lookup(metrics, path)
            except KeyError:
                continue
            c = {**c, "metric": path}
            break
        out.append(c)
    return out


def held_check(metrics: dict) -> dict | None:
    """The check row a grasping plant adds (thesis 4.3: the grasp holds by friction alone):
    PASS if the ball was held for the whole run, else FAIL "ball lost at t = … s"; None when
    the plant scored no grasp (kinematic and hardware plants, runs without an object)."""
    g = metrics.get("grasp")
    if not isinstance(g, dict) or "held" not in g:
        return None
    held = bool(g["held"])
    lost = g.get("lost_at")
    dur = g.get("duration")
    if held:
        ours = "held" if dur is None else f"held for {float(dur):.3g} s"
    elif isinstance(g.get("rig"), dict) and g["rig"].get("released_at") is None:
        ours = "never regrasped (the rig held the ball all run)"  # 4.2.3's start, docs/physics.md §4
    else:
        ours = "ball lost" + ("" if lost is None else f" at t = {float(lost):.3g} s")
    return {"metric": "grasp.held", "thesis": "the ball stays grasped", "ours": ours,
            "value": held, "bound": None, "op": "==", "unit": "", "margin": None, "pass": held}
