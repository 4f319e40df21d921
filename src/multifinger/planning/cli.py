"""``multifinger grasp plan``: ranked Robotiq 3F grasps of an object (docs/force.md §4)."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .plan import MODES, plan_grasps, pose_matrix
from .shapes import ObjectShape


def _pose(text: str) -> tuple[np.ndarray, np.ndarray]:
    """``x,y,z`` (m) or ``x,y,z,roll,pitch,yaw`` (m, rad) → (centre, R)."""
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"pose {text!r}: numbers x,y,z[,roll,pitch,yaw]") from None
    if len(v) not in (3, 6) or not np.all(np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"pose {text!r}: x,y,z (m) or x,y,z,roll,pitch,yaw (m, rad)")
    rpy = v[3:] if len(v) == 6 else [0.0, 0.0, 0.0]
    return np.array(v[:3]), pose_matrix(rpy)


def _move(text: str) -> np.ndarray:
    """``dx,dy,dz`` (m): a displacement of the object the task will make."""
    try:
        v = np.array([float(s) for s in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"travel {text!r}: numbers dx,dy,dz (m)") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise argparse.ArgumentTypeError(f"travel {text!r}: three finite numbers dx,dy,dz (m)")
    return v


def _shape(text: str) -> ObjectShape:
    try:
        return ObjectShape.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cli_grasp(argv: list[str] | None = None) -> int:
    """``multifinger grasp plan --object SHAPE [--pose x,y,z[,r,p,y]] [--mu μ] [--travel d]...
    [--top N] [--json]``."""
    from ..model.robotiq3f import robotiq3f

    ap = argparse.ArgumentParser(prog="multifinger grasp",
                                 description="Grasp selection for the Robotiq 3F (docs/force.md).")
    sub = ap.add_subparsers(dest="action", required=True)
    p = sub.add_parser("plan", help="enumerate feasible grasps, ranked by manipulability and ε")
    p.add_argument("--object", required=True, type=_shape, metavar="SHAPE",
                   help="sphere:radius=R | cylinder:radius=R,height=H | box:size=X,Y,Z (m)")
    p.add_argument("--pose", type=_pose, metavar="X,Y,Z[,R,P,Y]",
                   help="object pose in the palm frame (m, rad); default: a grid of poses")
    p.add_argument("--mu", type=float, default=0.5, help="friction coefficient for ε (default 0.5)")
    p.add_argument("--modes", nargs="+", choices=sorted(MODES), default=["basic", "pinch", "wide"])
    p.add_argument("--robust", type=float, default=0.003, metavar="M",
                   help="score the best grasps by their worst case over ±M m of object "
                        "positioning error (0: nominal only; default 0.003)")
    p.add_argument("--travel", type=_move, action="append", default=[], metavar="DX,DY,DZ",
                   help="a displacement (m) the task will move the object by; the best grasps "
                        "are scored by their worst case there too (repeatable; e.g. "
                        "--travel 0,-0.025,0 --travel 0,0.025,0 for the 4.2.3 sinusoid)")
    p.add_argument("--top", type=int, default=10, help="print the best N (0: all; default 10)")
    p.add_argument("--json", action="store_true", help='print {"grasps": [...]} best first')
    a = ap.parse_args(argv)
    if not (np.isfinite(a.mu) and a.mu >= 0):
        print("multifinger grasp: error: --mu must be finite and ≥ 0", file=sys.stderr)
        return 2
    poses = None if a.pose is None else [a.pose]
    if not (np.isfinite(a.robust) and a.robust >= 0):
        print("multifinger grasp: error: --robust must be finite and ≥ 0", file=sys.stderr)
        return 2
    cands = plan_grasps(robotiq3f(), a.object, poses=poses, mu=a.mu, modes=a.modes, robust=a.robust,
                        travel=a.travel)
    shown = cands if a.top <= 0 else cands[:a.top]
    if a.json:
        print(json.dumps({"object": a.object.text(), "mu": a.mu,
                          "grasps": [c.as_dict() for c in shown]}, indent=1))
    else:
        print(f"{len(cands)} feasible grasps of {a.object.text()} (μ = {a.mu:g}); best first:")
        print(f"{'#':>3} {'mode':<6} {'centre mm':<14} {'rpy rad':<18} {'theta_a rad':<28} "
              f"{'score':>6} {'manip':>9} {'eps':>7}")
        for i, c in enumerate(shown):
            d = c.as_dict()
            ctr = ",".join(f"{v * 1e3:.0f}" for v in c.center)
            rpy = ",".join(f"{v:.2f}" for v in d["rpy"])
            th = ",".join(f"{v:.3f}" for v in c.theta_a)
            print(f"{i + 1:>3} {c.mode:<6} {ctr:<14} {rpy:<18} {th:<28} {c.score:6.3f} "
                  f"{c.manipulability:9.3g} {c.epsilon:7.4f}")
    if not cands:
        print("multifinger grasp: no feasible grasp", file=sys.stderr)
        return 1
    return 0
