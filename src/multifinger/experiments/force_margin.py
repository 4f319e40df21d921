"""Grasp margin of grip-force control against pure kinematic control (docs/force.md §3): the
4.2.3 object tracking on the MuJoCo plant over friction μ × object mass, side by side.

Controllers (all through the experiment runner, ``--plant mujoco``):

* ``kinematic``: the thesis's controller as the grasp-margin study runs it
  (:func:`multifinger.physics_study.tracking_run`: ``object-tracking``, prehension
  λ_r = 10, the plant's default physics — the fingers close until they touch, then a 2 mm
  squeeze);
* ``kinematic-15N``: the same controller on the force-model plant of the force experiment
  (the gripper grasps at its minimum force, 15 N per finger; stiff finger drive): what the
  force setting alone buys;
* ``force``: ``object-tracking-force``, the hybrid position/force controller (grip 20 N).

    python -m multifinger.experiments.force_margin [--mu ...] [--mass ...] [-T 20] [-o DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

CONTROLLERS = ("kinematic", "kinematic-15N", "force")


def margin_run(controller: str, mu: float, mass: float, T: float, out: Path,
               grip: float | None = None) -> dict[str, Any]:
    """One tracking run through the grasp-margin study's :func:`~multifinger.physics_study.
    tracking_run`: the plant's grasp metrics (held, lost_at, forces, friction used).
    ``grip``: the force controller's grip reference (N; default the experiment's 20 N)."""
    from ..physics_study import study_overrides, tracking_run
    from .runner import apply_overrides, load_config, run_experiment

    sub = out / f"{controller}_mu{mu:g}_m{mass:g}" if grip is None or controller != "force" \
        else out / f"{controller}{grip:g}N_mu{mu:g}_m{mass:g}"
    if controller == "kinematic":
        m = tracking_run(mu=mu, mass=mass, T=T, out=sub)
    elif controller == "kinematic-15N":  # the force experiment's plant under the thesis's law
        plant = load_config("object-tracking-force")["plant"]
        ov = {f"plant.{k}": plant[k] for k in ("force", "grasp_force", "physics")}
        m = tracking_run(mu=mu, mass=mass, T=T, out=sub, overrides=ov)
    else:  # no prehension task to set λ_r on: the study's overrides of μ, mass and T only
        cfg = load_config("object-tracking-force")
        cfg = apply_overrides(cfg, study_overrides(cfg, mu=mu, mass=mass, T=T))
        if grip is not None:
            cfg = apply_overrides(cfg, {"tasks.force.reference.b": [float(grip)]})
        m = run_experiment(cfg, sub, plant="mujoco", plots=False, progress=False).metrics
    g = m.get("grasp") or {}
    nf = g.get("normal_force") or {}
    return {"controller": controller, "mu": mu, "mass": mass, "held": g.get("held"),
            "lost_at": g.get("lost_at"), "friction_ratio_max": g.get("friction_ratio_max"),
            "fn_mean": [v["mean"] for v in nf.values()] if nf else None,
            "tracking_error_max_after_10s_mm": g.get("tracking_error_max_after_10s_mm")}


def sweep(mus: list[float], masses: list[float], T: float, out: Path,
          controllers: tuple[str, ...] = CONTROLLERS, log: Any = None,
          grip: float | None = None) -> list[dict[str, Any]]:
    """Every controller at every (μ, mass); a crashed run is recorded with its error."""
    rows = []
    for mass in masses:
        for mu in mus:
            for c in controllers:
                try:
                    r = margin_run(c, mu, mass, T, out, grip=grip)
                except Exception as exc:  # noqa: BLE001 - a crashed run is a row, not the end
                    r = {"controller": c, "mu": mu, "mass": mass, "held": None,
                         "error": f"{type(exc).__name__}: {exc}"}
                rows.append(r)
                if log is not None:
                    log(f"{c:<14} μ={mu:<4g} m={mass:<5g} held={r['held']} lost_at={r.get('lost_at')}")
    return rows


def table(rows: list[dict[str, Any]], T: float) -> str:
    """The side-by-side grasp-margin table (markdown): per (mass, μ), each controller's
    outcome — "held" or the time of the loss."""
    ctrls = [c for c in CONTROLLERS if any(r["controller"] == c for r in rows)]
    mus = sorted({r["mu"] for r in rows})
    masses = sorted({r["mass"] for r in rows})
    head = "| mass kg | controller | " + " | ".join(f"μ = {m:g}" for m in mus) + " |"
    lines = [head, "|" + "---|" * (len(mus) + 2)]
    for mass in masses:
        for c in ctrls:
            cells = []
            for mu in mus:
                r = next((x for x in rows if (x["controller"], x["mu"], x["mass"]) == (c, mu, mass)), None)
                if r is None or r["held"] is None:
                    cells.append("error")
                elif r["held"]:
                    cells.append("held")
                else:
                    cells.append(f"lost {r['lost_at']:.1f} s" if r.get("lost_at") is not None else "lost")
            lines.append(f"| {mass:g} | {c} | " + " | ".join(cells) + " |")
    lines.append(f"\n{T:g} s runs; 'lost t s': the object was lost t s into the run.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command line: the sweep, its table, ``DIR/force_margin.json``."""
    from ..errors import MultifingerError
    from ..plants.mujoco import use_headless_gl

    ap = argparse.ArgumentParser(prog="python -m multifinger.experiments.force_margin")
    ap.add_argument("--mu", type=float, nargs="+", default=[0.2, 0.3, 0.4, 0.6, 1.0])
    ap.add_argument("--mass", type=float, nargs="+", default=[0.05, 0.2, 0.5])
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("-T", "--duration", type=float, default=20.0)
    ap.add_argument("--grip", type=float, default=None,
                    help="the force controller's grip reference, N (default the experiment's)")
    ap.add_argument("-o", "--out", default="study-force-margin")
    a = ap.parse_args(argv)
    try:
        use_headless_gl()
    except MultifingerError:
        pass
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = sweep(a.mu, a.mass, a.duration, out, tuple(a.controllers), log=print, grip=a.grip)
    (out / "force_margin.json").write_text(json.dumps({"duration": a.duration, "grip": a.grip,
                                                       "rows": rows}, indent=1))
    print(table(rows, a.duration))
    print(f"wrote {out}/force_margin.json ({time.perf_counter() - t0:.0f} s)")
    return 1 if any(r["held"] is None for r in rows) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
