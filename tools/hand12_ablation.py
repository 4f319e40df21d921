"""Why hand12-ellipse loses the ball in MuJoCo (docs/physics.md §6): the experiment run with
one thing changed at a time — friction, torsional friction, servo stiffness and damping,
contact softness, R_po tracking, the solver, the reference's speed and size — and, for
contrast, the segment of the printed law.  Prints a markdown table: held or lost at, finger
2's pad normal force at the same phase of every period (the squeeze it loses), the share of
time some contact is on its friction cone, the true object error (max over the rows of
|p_ball − p_d| after the settle, up to the loss).

    PYTHONPATH=src python tools/hand12_ablation.py [--out DIR] [--only LABEL ...]

Fourteen runs of 20–60 s simulated, 5–6 min on this machine (2 cores, loaded).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from multifinger.experiments.runner import run_experiment

OMEGA = 2 * math.pi / 5  # the ellipse's ω (hand12-ellipse.toml)

#: (label, experiment, plant options, overrides, period in s)
VARIANTS: list[tuple[str, str, dict, list[str], float]] = [
    ("as configured (μ = 1, torsion 2 mm, kp = 30, kv = 0.6)", "hand12-ellipse", {}, [], 5.0),
    ("μ = 2", "hand12-ellipse", {}, ["object.friction=2.0"], 5.0),
    ("no torsional friction (torsion 0)", "hand12-ellipse", {"torsion": 0.0}, [], 5.0),
    ("torsion 10 mm", "hand12-ellipse", {"torsion": 0.01}, [], 5.0),
    ("servo lag 4 ms (kv = 0.12)", "hand12-ellipse", {"kv": 0.12}, [], 5.0),
    ("servo 10× stiffer (kp = 300, kv = 6)", "hand12-ellipse", {"kp": 300.0, "kv": 6.0}, [], 5.0),
    ("soft contact (solref 20 ms)", "hand12-ellipse", {"solref": [0.02, 1.0]}, [], 5.0),
    ("R_po not tracked", "hand12-ellipse", {}, ["object.track_orientation=false"], 5.0),
    ("pseudo-inverse solver", "hand12-ellipse", {}, ['solver.method="pinv"'], 5.0),
    ("ellipse of half the size (10 mm)", "hand12-ellipse", {},
     ["tasks.object.reference.u=[0.0, 0.0, 10.0]", "tasks.object.reference.v=[10.0, 10.0, 0.0]",
      "tasks.object.reference.center=[0.0, 0.0, 60.0]"], 5.0),
    ("ellipse 4× slower (ω = π/10)", "hand12-ellipse", {},
     [f"tasks.object.reference.omega={OMEGA / 4!r}"], 20.0),
    ("the segment (hand12-segment, 20 s)", "hand12-segment", {}, [], 5.0),
    ("segment, servo lag 4 ms (kv = 0.12)", "hand12-segment", {"kv": 0.12}, [], 5.0),
    ("segment, servo 10× stiffer, 2 ms (kp = 300, kv = 0.6)", "hand12-segment",
     {"kp": 300.0, "kv": 0.6}, [], 5.0),
]


def run_variant(out: Path, label: str, name: str, popt: dict, overrides: list[str],
                period: float) -> str:
    """Run one variant; its markdown row."""
    res = run_experiment(name, out, overrides=overrides, plant="mujoco", plant_options=popt,
                         progress=False, plots=False)
    g = res.metrics["grasp"]
    assert res.log is not None
    t = res.log.column("t")
    f2 = res.log.column("truth_fn_2")
    at = [k * period for k in range(1, 13) if k * period <= t[-1] + 1e-9]
    fn2 = ", ".join(f"{float(f2[min(np.searchsorted(t, s), len(t) - 1)]):.1f}" for s in at)
    held = "yes" if g["held"] else f"**lost at {g['lost_at']:.1f} s**"
    tr = g["truth"]["object"]
    # the true error up to the loss (after it the ball is falling)
    ball = np.column_stack([res.log.column(f"truth_ball_{c}") for c in "xyz"])
    ref = np.column_stack([res.log.column(f"object_xid_{i}") for i in range(3)])
    keep = (t >= tr["settle"]) & (t < (g["lost_at"] if g["lost_at"] is not None else np.inf))
    err = float(np.max(np.abs(ball[keep] - ref[keep]))) * 1e3 if keep.any() else float("nan")
    cells = [label, f"{t[-1]:.0f}", held, f"{float(f2[0]):.1f}; {fn2}",
             f"{g['friction_cone_on_fraction']:.0%}", f"{err:.2f}"]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> int:
    """Run the variants, print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="hand12-ablation", help="output directory")
    ap.add_argument("--only", nargs="+", metavar="LABEL", help="variants whose label starts so")
    args = ap.parse_args(argv)
    out = Path(args.out)
    print("| variant | s | held | f_n finger 2 (N): t = 0; at each period | on the cone "
          "| true error max (mm, to the loss) |\n|---|---|---|---|---|---|")
    for i, (label, name, popt, ov, period) in enumerate(VARIANTS):
        if args.only and not any(label.startswith(o) for o in args.only):
            continue
        print(run_variant(out / f"{i:02d}", label, name, popt, ov, period), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
