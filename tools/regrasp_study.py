"""Why object-tracking (4.2.3) converges faster than the thesis's ≈ 3.2 s on our plant
(docs/experiments.md, Known deviations): the regrasp from full opening on the ideal plant,
on the identified real gripper (the thesis ran the real one), and on that gripper with the
ball left out (the hand closes its formation on nothing) or without the scissor's load
zone (identified on bytes 165–175 only; the pinch of 4.2.3 needs byte ≈ 201).  Prints a
markdown table: regrasp time, convergence times, the real ball's error after 3.2 s, the
relative error after 3.2 s and max |u| after the first sample.

    PYTHONPATH=src python tools/regrasp_study.py [--duration 30] [--out DIR]

Eight runs of 30 s simulated, about 10 s on this machine.
"""

from __future__ import annotations

import argparse
import copy
import math
import tempfile
from pathlib import Path

from multifinger.control.log import CsvLog
from multifinger.control.loop import run
from multifinger.experiments.config import apply_overrides, load_config
from multifinger.experiments.factory import build_experiment, make_plant
from multifinger.experiments.metrics import compute_metrics
from multifinger.hardware.actuator import actuator_params
from multifinger.plants.kinematic import KinematicPlant

#: the author's loop on the real gripper: bytes, the identified motors, θ_measured + h·u requests
GRIPPER = ["plant.quantize=true", "plant.actuator=\"robotiq3f-identified\"", "plant.delay=0.0",
           "plant.resync_tol=0.0"]
PRINTED = ["solver.zoh=false"]  # the author's law: u = J⁻¹ (K e + ξ̇_d), no ZOH gain

#: (label, overrides, ball: held by the rig or left out, scissor load zone kept)
VARIANTS: list[tuple[str, list[str], bool, bool]] = [
    ("ideal plant (reproduce)", [], True, True),
    ("identified gripper", GRIPPER, True, True),
    ("identified gripper, printed law", GRIPPER + PRINTED, True, True),
    ("identified gripper, no ball", GRIPPER, False, True),
    ("identified gripper, no ball, printed law", GRIPPER + PRINTED, False, True),
    ("identified gripper, no scissor load zone", GRIPPER, True, False),
    ("identified gripper, no ball, no scissor load zone", GRIPPER, False, False),
    ("identified gripper, no ball, no scissor load zone, printed law", GRIPPER + PRINTED, False, False),
]


def run_variant(overrides: list[str], ball: bool, load_zone: bool, duration: float,
                out: Path) -> dict:
    """One object-tracking run from full opening; its metrics (compute_metrics)."""
    config = apply_overrides(copy.deepcopy(load_config("object-tracking")),
                             [f"duration={duration}", *overrides])
    built = build_experiment(config)
    pc = config.get("plant", {})
    if ball and load_zone:
        plant = make_plant(built, "kinematic", "ideal")
    else:
        act = actuator_params(pc["actuator"])
        if not load_zone:
            act = act.with_motor(3, load_start=math.inf)
        assert built.theta_open is not None
        obj = make_plant(built, "kinematic", "ideal").obj if ball else None  # the held ball
        plant = KinematicPlant(built.hand, built.theta_open, built.h, quantize=True, actuator=act,
                               resync_tol=pc.get("resync_tol", 0.0), obj=obj)
    log = CsvLog(out / "log.csv")
    run(plant, built.tasks, references=built.start_references, duration=built.duration,
        h=built.h, log=log, zoh=config["solver"].get("zoh", False), progress=False,
        label="regrasp-study")
    m = compute_metrics(log, built, config)
    m.update(plant.metrics())
    return m


def _fmt(v, scale: float = 1.0, unit: str = "") -> str:
    return "never" if v is None else f"{v * scale:.3g}{unit}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="regrasp-study-"))
    print("| variant | regrasp at | relative converged | object converged | real ball after 3.2 s "
          "| relative after 3.2 s | max \\|u\\| after the first sample |")
    print("|---|---|---|---|---|---|---|")
    for i, (label, ov, ball, load_zone) in enumerate(VARIANTS):
        out = root / str(i)
        out.mkdir(parents=True, exist_ok=True)
        m = run_variant(ov, ball, load_zone, args.duration, out)
        rel, obj = m["tasks"]["relative"], m["tasks"]["object"]
        at = m.get("regrasp", {}).get("at") if ball else None
        regrasp = ("—" if not ball else _fmt(at, unit=" s"))
        truth = obj.get("truth", {}).get("max_err_after_settle") if ball else None
        print(f"| {label} | {regrasp} | {_fmt(rel['convergence_time'], unit=' s')} "
              f"| {_fmt(obj['convergence_time'], unit=' s')} "
              f"| {'—' if truth is None else _fmt(truth, 1e3, ' mm')} "
              f"| {_fmt(rel['max_err_after_settle'], 1e3, ' mm')} "
              f"| {_fmt(m['u']['max_abs_all_after_first'], unit=' rad/s')} |", flush=True)


if __name__ == "__main__":
    main()
