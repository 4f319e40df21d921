"""Grasp selection validated in physics (docs/force.md §4): over objects of perturbed sizes and
poses, does the planner's best grasp hold more often than the thesis's fixed grasp and a
random feasible one?

Each trial draws an object size (±20 % about the thesis's ball, r = 36.2 mm, or a cylinder
or box of similar size) and grasps it three ways: the planner's best
(:func:`~multifinger.planning.plan_grasps`: it chooses the object's pose relative to the
palm — where the arm brings the hand — and the mode), the thesis's grasp (the ball at
(0, −10, 100) mm, pinch, scissor −0.152 rad, 4.2.3) and a feasible grasp drawn at random
from the planner's list.  The object then sits off the intended pose by a positioning error
(±3 mm per axis, uniform; cylinders and boxes also ±10° of yaw), the same for the three
grasps; the controller keeps the intended grasp as its model.  Each grasp is acquired on the
MuJoCo plant (default physics: the fingers close until they touch, 2 mm squeeze) and driven
by the thesis's controller of 4.2.3 — the object y sinusoid (a = 25 mm about its start,
ω = π/5, λ_o = 20) with the prehension task (rows p12.y, p23.x, p23.y, λ_r = 10),
h = 0.1 s.  Success: the object is still held at the end.

    python -m multifinger.experiments.grasp_validation [--trials 20] [--shape sphere] [-T 10]
        [--travel]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..control import ObjectTask, RelativeTask, Sinusoid, run
from ..control.tasks import GraspEstimate, Task
from ..errors import GraspError, MultifingerError
from ..grasp import Grasp
from ..model.hand import HandModel
from ..planning.plan import close_on_shape, plan_grasps
from ..planning.shapes import ObjectShape

THESIS_SCISSOR = -0.152  # rad, the pinch of 4.2.3


def hold_trial(hand: HandModel, shape: ObjectShape, center: np.ndarray, R: np.ndarray,
               theta_a0: np.ndarray, contacts: np.ndarray, *, mu: float, mass: float,
               T: float, h: float = 0.1, options: dict[str, Any] | None = None,
               actual: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """One grasp on the MuJoCo plant under the 4.2.3 controller for T s: {held, lost_at,
    reason}.  The controller's model is the grasp at (center, R); the object sits at
    ``actual`` (centre, R) if given (a positioning error), else there."""
    from ..plants.mujoco import open_plant

    grasp = Grasp.from_contacts(contacts, center, R, contacts="point")
    est = GraspEstimate(grasp)
    ref = Sinusoid([0.025], np.pi / 5, [float(center[1])])
    tasks: list[Task[Any]] = [ObjectTask("object", est, rows=[1], gain=20.0, reference=ref),
             RelativeTask("relative", [1, 3, 4], gain=10.0)]
    c_obj, R_obj = (center, R) if actual is None else actual
    ball: dict[str, Any] = {"radius": shape.bounding_radius, "center": tuple(c_obj),
                            "mass": mass, "friction": mu, "shape": shape, "R": R_obj}
    try:
        plant = open_plant(hand, h=h, theta_a0=theta_a0, ball=ball, options=options)
    except (MultifingerError, ValueError) as exc:
        return {"held": False, "lost_at": 0.0, "reason": f"acquisition: {exc}"}
    try:
        run(plant, tasks, duration=T, zoh=True, progress=False)
        g = plant.metrics()["grasp"]
        return {"held": bool(g["held"]), "lost_at": g["lost_at"], "reason": None,
                "friction_ratio_max": g.get("friction_ratio_max")}
    except (MultifingerError, ValueError) as exc:
        g = plant.metrics()["grasp"]
        return {"held": False, "lost_at": g.get("lost_at"), "reason": f"control: {exc}"}
    finally:
        plant.close()


NOMINAL_CENTER = np.array([0.0, -0.01, 0.10])  # m, the thesis's ball (4.2.3)


def draw_object(rng: np.random.Generator, kind: str) -> ObjectShape:
    """A perturbed object about the thesis's ball: size ±20 %."""
    s = rng.uniform(0.8, 1.2)
    if kind == "sphere":
        return ObjectShape("sphere", radius=0.0362 * s)
    if kind == "cylinder":
        return ObjectShape("cylinder", radius=0.032 * s, height=0.045 * rng.uniform(0.8, 1.2))
    return ObjectShape("box", size=(0.055 * s, 0.06 * s, 0.05 * rng.uniform(0.8, 1.2)))


def draw_error(rng: np.random.Generator, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The positioning error (δ centre, δR): ±3 mm per axis, ±10° yaw for cylinders, boxes."""
    from ..spatial import R_z

    d = rng.uniform(-0.003, 0.003, 3)
    yaw = 0.0 if kind == "sphere" else rng.uniform(-np.radians(10), np.radians(10))
    return d, R_z(yaw)


#: the task's travel the planner may be told about (``--travel``): the 4.2.3 sinusoid's
#: extremes, ±25 mm in y about the start (m, palm frame)
TASK_TRAVEL = ((0.0, -0.025, 0.0), (0.0, 0.025, 0.0))


def validate(hand: HandModel, *, trials: int = 20, kind: str = "sphere", mu: float = 0.3,
             mass: float = 0.1, T: float = 10.0, seed: int = 0, plan_mu: float | None = None,
             log: Any = None, travel: bool = False) -> dict[str, Any]:
    """Success rates of the planned, thesis and random grasps over ``trials`` perturbed
    objects; ``travel``: the planner also scores each grasp where the task will move the
    object (:data:`TASK_TRAVEL`)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(trials):
        shape = draw_object(rng, kind)
        dc, dR = draw_error(rng, kind)
        cands = plan_grasps(hand, shape, mu=mu if plan_mu is None else plan_mu,
                            travel=TASK_TRAVEL if travel else ())
        pick = int(rng.integers(len(cands))) if cands else None
        row: dict[str, Any] = {"trial": i, "object": shape.text(), "error_mm": (dc * 1e3).tolist(),
                               "feasible": len(cands)}
        choices: dict[str, Any] = {}
        if cands:
            for name, cd in (("planned", cands[0]), ("random", cands[pick or 0])):
                choices[name] = (cd.center, cd.R, cd.theta_a, cd.contacts, cd.mode, cd.extra["scissor"])
        try:  # the thesis's routine: close until the fingertips touch, nothing else checked
            th, P, _ = close_on_shape(hand, shape, NOMINAL_CENTER, None, THESIS_SCISSOR,
                                      penetration=np.inf, clearance=-np.inf,
                                      min_facing=-np.inf)
            choices["thesis"] = (NOMINAL_CENTER, np.eye(3), th, P, "pinch", THESIS_SCISSOR)
        except GraspError as exc:
            row["thesis"] = {"held": False, "reason": f"infeasible: {exc}"}
        for name in ("planned", "thesis", "random"):
            if name not in choices:
                row.setdefault(name, {"held": False, "reason": "no feasible grasp"})
                continue
            c, R, th, P, mode, sc = choices[name]
            res = hold_trial(hand, shape, c, R, th, P, mu=mu, mass=mass, T=T,
                             actual=(c + dc, dR @ R))
            res.update(mode=mode, scissor=sc, center_mm=(np.asarray(c) * 1e3).tolist())
            row[name] = res
        rows.append(row)
        if log is not None:
            log(f"trial {i:2d} {shape.text():<44} feasible {len(cands):3d}  "
                + "  ".join(f"{n}: {'held' if row[n]['held'] else 'LOST'}"
                            f" ({row[n].get('mode', '-')}, {row[n].get('scissor', float('nan')):+.3f})"
                            for n in ("planned", "thesis", "random")))
    rates = {n: float(np.mean([r[n]["held"] for r in rows])) for n in ("planned", "thesis", "random")}
    return {"trials": trials, "kind": kind, "mu": mu, "mass": mass, "duration": T, "seed": seed,
            "travel": travel, "success_rate": rates, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    """Command line: run the validation, print the table, write ``--out`` (JSON)."""
    from ..model.robotiq3f import robotiq3f
    from ..plants.mujoco import use_headless_gl

    ap = argparse.ArgumentParser(prog="python -m multifinger.experiments.grasp_validation")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--shape", choices=["sphere", "cylinder", "box"], default="sphere")
    ap.add_argument("--mu", type=float, default=0.3, help="the objects' friction coefficient")
    ap.add_argument("--mass", type=float, default=0.1, help="kg")
    ap.add_argument("-T", "--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--travel", action="store_true",
                    help="the planner also scores the grasp at the task's ±25 mm in y")
    a = ap.parse_args(argv)
    try:
        use_headless_gl()
    except MultifingerError:
        pass
    t0 = time.perf_counter()
    res = validate(robotiq3f(), trials=a.trials, kind=a.shape, mu=a.mu, mass=a.mass,
                   T=a.duration, seed=a.seed, log=print, travel=a.travel)
    print(f"success rates over {a.trials} {a.shape} trials (μ = {a.mu:g}, {a.mass:g} kg, "
          f"{a.duration:g} s): " + ", ".join(f"{k} {v:.0%}" for k, v in res["success_rate"].items())
          + f"  ({time.perf_counter() - t0:.0f} s)")
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
