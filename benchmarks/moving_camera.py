"""The moving-camera figures of docs/vision.md (thesis future work iv).

1. hvs-moving-camera (the full (3.35)) and hvs-moving-camera-fixed (the fixed-camera law
   (3.37)) on the same camera motion: the true x_v error (the real ball through the true
   moving camera) and the largest |u|, per camera (ideal, rendered) and seed;
2. the palm marker's pose estimate in rendered Kinect frames against the true trajectory
   (fingers still, 10 s): ‖Δr_cp‖, ∠ΔR_cp and the camera-motion term at the ball.

    PYTHONPATH=src python benchmarks/moving_camera.py [--seeds 0 1 2] [--out docs/figures]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from multifinger.camera import camera_motion_term
from multifinger.experiments.config import load_config
from multifinger.experiments.factory import build_experiment, make_plant
from multifinger.experiments.runner import run_experiment


def true_xv_error(out: Path, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(t, x_vd − x_v of the real ball through the true camera, max |u| after the first step)."""
    built = build_experiment(load_config(name))
    with open(out / "log.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    err = np.empty(len(rows))
    for k, r in enumerate(rows):
        p = np.array([float(r[f"truth_ball_{c}"]) for c in "xyz"])
        c, _, _ = built.camera_motion.camera_at(t[k]).sphere_image(p, built.ball["radius"])
        err[k] = float(r["hvs_xid_0"]) - c[0]
    u = np.array([[float(r[f"u_{i}"]) for i in range(built.hand.n_m)] for r in rows])
    return t, err, float(np.abs(u[1:]).max())


def pose_trace(seconds: float = 10.0):
    """Marker pose vs the true trajectory, fingers still, rendered frames (one per read)."""
    built = build_experiment(load_config("hvs-moving-camera"))
    plant = make_plant(built, camera="rendered")
    mo, po = built.camera_motion, built.ball["center"]
    out = []
    for _ in range(int(seconds / built.h)):
        plant.command(np.zeros(built.hand.n_m))
        pose = plant.read().image.camera_pose
        R, r = mo.pose(pose.t)
        w, rd = mo.rates(pose.t)
        cam = mo.camera_at(pose.t)
        pv, z = cam.project(po)
        Om = cam.Omega_z(pv, z)
        ang = np.degrees(np.arccos(np.clip((np.trace(pose.R_cp @ R.T) - 1) / 2, -1, 1)))
        out.append((pose.t, np.linalg.norm(pose.r_cp - r) * 1e3, ang,
                    (Om @ camera_motion_term(pose.R_cp, po, pose.omega_cp, pose.r_cp_dot))[0],
                    (Om @ camera_motion_term(R, po, w, rd))[0]))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    figs = Path(args.out)
    figs.mkdir(parents=True, exist_ok=True)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("hvs-moving-camera", "hvs-moving-camera-fixed"):
            for camera in ("ideal", "rendered"):
                for seed in (args.seeds if camera == "rendered" else [0]):
                    d = Path(tmp) / f"{name}-{camera}-{seed}"
                    run_experiment(name, d, overrides=[f"rendered.seed={seed}"], camera=camera,
                                   plots=False, report=False, progress=False)
                    runs[name, camera, seed] = true_xv_error(d, name)
    print("| law | camera | seed | true x_v error after 5 s, max (px) | rms (px) | max |u| (rad/s) |")
    print("|---|---|---|---|---|---|")
    for (name, camera, seed), (t, e, u) in runs.items():
        sel = t >= 5.0
        law = "moving (3.35)" if name == "hvs-moving-camera" else "fixed (3.37)"
        print(f"| {law} | {camera} | {seed} | {np.abs(e[sel]).max():.2f} | "
              f"{np.sqrt(np.mean(e[sel] ** 2)):.2f} | {u:.3f} |")
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.add_subplot()
    s0 = args.seeds[0]
    for (name, lab, col) in (("hvs-moving-camera-fixed", "fixed-camera law (3.37)", "tab:red"),
                             ("hvs-moving-camera", "moving-camera law (3.35), marker pose", "tab:blue")):
        t, e, _ = runs[name, "rendered", s0]
        ax.plot(t, e, color=col, label=lab)
    ax.axhline(3.0, color="k", ls="--", lw=0.8, label="HVS bound ±3 px")
    ax.axhline(-3.0, color="k", ls="--", lw=0.8)
    ax.axvline(5.0, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("true x_v error (px)")
    ax.set_title("hvs-moving-camera, rendered Kinect frames: the same camera motion, two laws")
    ax.legend(loc="lower left", fontsize=8)
    fig.savefig(figs / "hvs-moving-camera_errors.png", dpi=110)
    P = pose_trace()
    P = P[3:]  # the rate window filled
    print(f"marker pose, {len(P)} frames: |Δr_cp| max {P[:, 1].max():.2f} mm rms "
          f"{np.sqrt(np.mean(P[:, 1] ** 2)):.2f} mm; ∠ΔR_cp max {P[:, 2].max():.3f}° rms "
          f"{np.sqrt(np.mean(P[:, 2] ** 2)):.3f}°; camera-motion term at the ball: error rms "
          f"{np.sqrt(np.mean((P[:, 3] - P[:, 4]) ** 2)):.2f} px/s, max {np.abs(P[:, 3] - P[:, 4]).max():.2f} "
          f"px/s, of |true| ≤ {np.abs(P[:, 4]).max():.1f} px/s")
    fig = Figure(figsize=(8, 6), layout="constrained")
    a1, a2, a3 = fig.subplots(3, 1, sharex=True)
    a1.plot(P[:, 0], P[:, 1])
    a1.set_ylabel("‖Δr_cp‖ (mm)")
    a2.plot(P[:, 0], P[:, 2])
    a2.set_ylabel("∠ΔR_cp (°)")
    a3.plot(P[:, 0], P[:, 4], "k", label="true")
    a3.plot(P[:, 0], P[:, 3], "tab:blue", lw=0.9, label="from the marker (window 3)")
    a3.set_ylabel("Ω_z(Q(ω)R p_o + ṙ), x_v (px/s)")
    a3.set_xlabel("t (s)")
    a3.legend(fontsize=8)
    a1.set_title("palm-marker pose in rendered frames vs the true camera trajectory")
    fig.savefig(figs / "hvs-moving-camera_pose.png", dpi=110)


if __name__ == "__main__":
    main()
