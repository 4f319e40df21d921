"""A camera moving relative to the palm (thesis future work iv; (3.35), (3.43)).

Oracles: central finite differences of the closed-form camera motion and of the projected
ball under it; the rendered camera's true trajectory against the marker-based estimate;
the run's true image error (the real ball through the true moving camera)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multifinger.camera import Camera, CameraMotion, area_from_depth, camera_motion_term
from multifinger.errors import ConfigError
from multifinger.experiments.config import load_config
from multifinger.experiments.factory import build_experiment, make_plant
from multifinger.experiments.runner import run_experiment
from multifinger.measurement import CameraPose, ImageFeatures, Measurement
from multifinger.spatial import skew

R_PLANAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
BASE = Camera(R_cp=R_PLANAR, r_cp=np.array([0.01567, 0.1, 0.9]))
MOTION = CameraMotion(BASE, amplitude=[0.004, 0.025, 0.010], omega=1.2, phase=0.3,
                      rot_axis=[0.2, 1.0, 0.1], rot_amplitude=0.012, rot_omega=0.8, rot_phase=-0.4)
P_O = np.array([0.003, -0.004, 0.1])  # a palm point near the ball's centre (m)


def test_camera_motion_rates_are_the_derivatives_of_its_pose():
    """(3.12) Ṙ_cp = Q(ω_cp) R_cp and ṙ_cp, against central differences of pose(t)."""
    eps = 1e-6
    for t in (0.0, 0.7, 2.3, 5.1):
        (Rm, rm), (Rp, rp) = MOTION.pose(t - eps), MOTION.pose(t + eps)
        R, _ = MOTION.pose(t)
        w, rd = MOTION.rates(t)
        W = (Rp - Rm) / (2 * eps) @ R.T  # Q(ω) from the derivative
        assert np.abs(W - skew(w)).max() < 1e-7
        assert np.abs((rp - rm) / (2 * eps) - rd).max() < 1e-8
    assert np.allclose(CameraMotion(BASE).pose(3.0)[0], BASE.R_cp)
    assert np.allclose(CameraMotion(BASE).pose(3.0)[1], BASE.r_cp)
    # the optical centre swings by the amplitude in palm axes
    c = [-MOTION.pose(t)[0].T @ MOTION.pose(t)[1] for t in np.linspace(0, 2 * np.pi / 1.2, 400)]
    span = (np.max(c, axis=0) - np.min(c, axis=0)) / 2
    assert np.allclose(span, [0.004, 0.025, 0.010], rtol=1e-3)


def test_moving_camera_term_is_the_image_rate_of_a_palm_point():
    """Ω_z (Q(ω_cp) R_cp p_o + ṙ_cp) of (3.35) and Ω_v (…) of (3.43) are d/dt of
    [x_v, y_v, ln z_c] and [x_v, y_v, a_v] of a point fixed in the palm, under the motion
    (θ̇_a = 0), by central differences of its projection."""
    eps = 1e-6
    z0 = float(BASE.to_camera(P_O)[2])
    a0 = 1500.0

    def hvs(t):
        return MOTION.camera_at(t).log_depth_state(P_O)

    def ibvs(t):
        pv, z = MOTION.camera_at(t).project(P_O)
        return np.array([pv[0], pv[1], area_from_depth(z, z0, a0)])

    for t in (0.2, 1.9, 4.4):
        cam = MOTION.camera_at(t)
        R, _ = MOTION.pose(t)
        w, rd = MOTION.rates(t)
        v = camera_motion_term(R, P_O, w, rd)
        pv, z = cam.project(P_O)
        fd = (hvs(t + eps) - hvs(t - eps)) / (2 * eps)
        assert np.allclose(cam.Omega_z(pv, z) @ v, fd, rtol=1e-6, atol=1e-6)
        a = area_from_depth(z, z0, a0)
        fd_v = (ibvs(t + eps) - ibvs(t - eps)) / (2 * eps)
        assert np.allclose(cam.Omega_v(pv, a, z) @ v, fd_v, rtol=1e-6, atol=1e-5)
        assert np.abs(fd[:2]).max() > 1.0  # the camera's motion moves the image (px/s)


def _started(name="hvs-moving-camera", overrides=()):
    from multifinger.control.state import RunState
    from multifinger.experiments.config import apply_overrides

    built = build_experiment(apply_overrides(load_config(name), list(overrides)))
    plant = make_plant(built, camera="ideal")
    meas = plant.read()
    task = built.tasks[0]
    run = RunState.start(built.tasks, built.hand.configuration(meas.theta_a), meas)
    return built, plant, meas, task, run


@pytest.mark.parametrize("kind", ["hvs", "ibvs"])
def test_visual_drift_is_the_rate_of_the_true_ball_image(kind):
    """The task's drift (what the solver subtracts from ξ̇_d) is d x_v/dt of the held ball
    through the true moving camera at rest fingers, by central differences, for HVS (3.35)
    and IBVS (3.43); the fixed law has none."""
    built, _plant, meas, task, run = _started(overrides=[f"tasks.hvs.type={kind}"])
    assert task.moving_camera and task.kind == kind.upper()
    cfg = built.hand.configuration(meas.theta_a)
    st = run.of(task)
    d = task.drift(cfg, meas, st.memory)
    p_o = st.memory.odometry.p_o(cfg)
    eps = 1e-6
    t = float(meas.image.camera_pose.t)
    fd = (built.camera_motion.camera_at(t + eps).project(p_o)[0][0]
          - built.camera_motion.camera_at(t - eps).project(p_o)[0][0]) / (2 * eps)
    assert d is not None and d.shape == (1,)
    assert d[0] == pytest.approx(fd, rel=1e-5, abs=1e-6)
    assert abs(fd) > 5.0  # px/s at t = 0: the camera swings at its fastest
    fixed = build_experiment(load_config("hvs-moving-camera-fixed")).tasks[0]
    assert not fixed.moving_camera and fixed.drift(cfg, meas, st.memory) is None


def test_moving_camera_task_without_pose_is_refused():
    built, _plant, meas, task, run = _started()
    cfg = built.hand.configuration(meas.theta_a)
    bare = Measurement(meas.t, meas.theta_a, ImageFeatures(meas.image.centroid, meas.image.area, meas.image.depth))
    with pytest.raises(ValueError, match="camera pose"):
        task.jacobian(cfg, bare, run.of(task).memory)
    from multifinger.experiments.config import apply_overrides

    b = build_experiment(apply_overrides(load_config("hvs-moving-camera"), ["camera_motion.pose=marker"]))
    with pytest.raises(ConfigError, match="marker"):
        make_plant(b, camera="ideal")


def test_zero_motion_moving_law_is_the_fixed_law(tmp_path):
    """With no motion the full (3.35) reduces to (3.37): identical logs."""
    over = ["duration=3.0", "camera_motion.amplitude=[0.0, 0.0, 0.0]", "camera_motion.rot_amplitude=0.0"]
    a = run_experiment("hvs-moving-camera", tmp_path / "a", overrides=over, plots=False, report=False)
    b = run_experiment("hvs-moving-camera-fixed", tmp_path / "b", overrides=over, plots=False, report=False)
    la, lb = (r.out / "log.csv" for r in (a, b))
    assert la.read_text() == lb.read_text()


def test_marker_pose_tracks_the_rendered_camera_trajectory():
    """R_cp, r_cp and their rates from the palm marker in rendered Kinect frames, against the
    true trajectory the frames were rendered from; what matters for (3.35) is the camera
    motion term at the ball, in px/s of x_v."""
    pytest.importorskip("cv2")
    built = build_experiment(load_config("hvs-moving-camera"))
    plant = make_plant(built, camera="rendered")
    mo = built.camera_motion
    rows = []
    for _ in range(45):  # 4.5 s of 10 Hz control, a frame each
        plant.command(np.zeros(built.hand.n_m))
        pose = plant.read().image.camera_pose
        assert isinstance(pose, CameraPose) and pose.source == "marker" and pose.valid
        R, r = mo.pose(pose.t)
        w, rd = mo.rates(pose.t)
        cam = mo.camera_at(pose.t)
        pv, z = cam.project(built.ball["center"])
        Om = cam.Omega_z(pv, z)
        est = (Om @ camera_motion_term(pose.R_cp, built.ball["center"], pose.omega_cp, pose.r_cp_dot))[0]
        true = (Om @ camera_motion_term(R, built.ball["center"], w, rd))[0]
        ang = np.degrees(np.arccos(np.clip((np.trace(pose.R_cp @ R.T) - 1) / 2, -1, 1)))
        rows.append((np.linalg.norm(pose.r_cp - r) * 1e3, ang, est - true, true))
    E = np.array(rows[3:])  # after the rate window filled
    r_max, ang_max = E[:, 0].max(), E[:, 1].max()
    rate_rms, amp = np.sqrt(np.mean(E[:, 2] ** 2)), np.abs(E[:, 3]).max()
    print(f"marker pose vs true: |Δr_cp| ≤ {r_max:.2f} mm, ∠ΔR_cp ≤ {ang_max:.2f}°, "
          f"camera-motion term at the ball {rate_rms:.2f} px/s rms of {amp:.1f} px/s")
    assert r_max < 10.0 and ang_max < 3.0
    assert amp > 10.0
    assert rate_rms < 0.2 * amp


@pytest.mark.parametrize("name, fixed, task", [
    ("hvs-moving-camera", ("hvs-moving-camera-fixed", []), "hvs"),
    ("ibvs-moving-camera", ("ibvs-moving-camera", ["tasks.ibvs.moving_camera=false"]), "ibvs")])
def test_experiment_passes_and_fixed_law_degrades(tmp_path, name, fixed, task):
    """The moving-camera experiment meets its bounds on the truth (the real ball through the
    true moving camera); the fixed-camera law on the same motion leaves the 3 px bound,
    with at least 4× the moving law's error."""
    over = ["duration=15.0"]
    mov = run_experiment(name, tmp_path / "m", overrides=over, plots=False, report=False)
    fix = run_experiment(fixed[0], tmp_path / "f", overrides=over + fixed[1], plots=False, report=False)
    assert all(c["pass"] for c in mov.checks), mov.checks
    if fixed[0] == "hvs-moving-camera-fixed":
        assert all(c["pass"] for c in fix.checks), fix.checks  # its check: the error exceeds 3 px
    em = json.loads((mov.out / "metrics.json").read_text())["tasks"][task]["truth"]["max_err_after_settle"]
    ef = json.loads((fix.out / "metrics.json").read_text())["tasks"][task]["truth"]["max_err_after_settle"]
    print(f"{name}: true x_v error after settle: moving-camera law {em:.2f} px, fixed-camera law {ef:.2f} px")
    assert ef > 3.0 > em and ef > 4.0 * em


def test_rendered_run_estimates_its_pose_from_the_marker(tmp_path):
    pytest.importorskip("cv2")
    res = run_experiment("hvs-moving-camera", tmp_path, overrides=["duration=6.0"], camera="rendered",
                         plots=False, report=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["camera"] == "rendered"
    assert m["tasks"]["hvs"]["dropouts"] == 0
    assert m["tasks"]["hvs"]["truth"]["max_err_after_settle"] < 3.0
    assert res.completed


def test_fixed_twin_runs_the_same_rig_and_motion():
    """hvs-moving-camera-fixed differs from hvs-moving-camera only in the law (and its
    name, title and checks): the same plant, camera, motion, marker, reference and gains."""
    a, b = load_config("hvs-moving-camera"), load_config("hvs-moving-camera-fixed")
    for key in set(a) | set(b):
        if key in ("name", "title", "checks", "tasks"):
            continue
        assert a.get(key) == b.get(key), key
    ta, tb = ({k: v for k, v in t.items() if k != "moving_camera"} for t in (a["tasks"][0], b["tasks"][0]))
    assert ta == tb and a["tasks"][1:] == b["tasks"][1:]
    assert a["tasks"][0]["moving_camera"] and not b["tasks"][0]["moving_camera"]
