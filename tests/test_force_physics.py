"""The force model and the internal-force task in MuJoCo (docs/force.md): a finger stops at
the limit of its force byte and reports gDT = 2; the force experiment regulates the grip; and
the null-space property checked in physics — a squeeze step moves the object far less with
the projection than the naive squeeze does.  Short runs (a few simulated seconds)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from multifinger.control import CsvLog, ObjectTask, run  # noqa: E402
from multifinger.control.force import InternalForceTask  # noqa: E402
from multifinger.control.tasks import GraspEstimate  # noqa: E402
from multifinger.experiments.grasping import close_on_ball  # noqa: E402
from multifinger.hardware.force_model import current_counts, force_limit  # noqa: E402
from multifinger.model.robotiq3f import robotiq3f  # noqa: E402
from multifinger.planning.shapes import ObjectShape  # noqa: E402
from multifinger.plants.mujoco import open_plant  # noqa: E402

C = np.array([0.0, -0.01, 0.1])
R = 0.0362
STIFF = {"kp": 300.0, "kv": 2.0}  # the force experiment's finger drive


@pytest.fixture(scope="module")
def thesis():
    hand = robotiq3f()
    th, grasp = close_on_ball(hand, C, R, -0.152)
    return hand, th, grasp


def _ball(**kw):
    b = {"radius": R, "center": tuple(C), "mass": 0.05, "friction": 1.0}
    b.update(kw)
    return b


def test_finger_stops_at_its_force_limit_and_reports_contact(thesis):
    hand, th, _ = thesis
    byte = 128
    p = open_plant(hand, h=0.05, theta_a0=th, ball=_ball(),
                   options={"force": byte, "grasp_force": 0, **STIFF})
    try:
        lim = float(force_limit(byte))
        acq = p.acquisition
        # the grasp closed each finger until 15 N (byte 0); B and C then push the ball onto A
        assert acq["grasp_force_limit_N"] == pytest.approx([15.0] * 3)
        assert acq["grip_released_N"][0] < lim - 5.0
        u = np.array([0.3, 0.0, 0.0, 0.0])  # keep closing finger A
        ta = []
        for _ in range(30):
            p.command(u)
            m = p.read()
            ta.append(m.theta_a[0])
        assert m.truth["gdt_1"] == 2 and m.forces is not None and m.forces.status[0] == 2
        grip_max = p.metrics()["grasp"]["force"]["grip_max_N"][0]
        assert lim - 1.0 <= grip_max <= lim + 1.0  # it closed up to its limit, and no further
        assert np.ptp(ta[-10:]) < 1e-12  # the motor no longer closes
        assert m.truth["gcu_1"] == int(current_counts(m.truth["grip_1"]))
        # a command the other way releases the stop: the finger opens
        p.command(-u)
        m2 = p.read()
        assert m2.theta_a[0] < ta[-1] and m2.truth["gdt_1"] == 0
    finally:
        p.close()


def test_forces_are_reported_with_and_without_the_model(thesis):
    hand, th, _ = thesis
    p = open_plant(hand, h=0.05, theta_a0=th, ball=_ball())
    try:
        m = p.read()
        assert m.forces is not None and m.forces.limit is None
        assert "gdt_1" not in m.truth  # no force model: the log keeps its columns
        # the fingers' forces balance the ball's weight (physics, not the model)
        total = m.forces.vectors.sum(axis=0)
        assert total == pytest.approx([0.0, 0.0, 0.05 * 9.81], abs=0.02)
    finally:
        p.close()


def test_contact_geometry_lies_on_the_ball(thesis):
    """Each finger's reported contact point lies on the physics' ball surface and its inward
    normal points at the ball's centre (oracle: the ball body's position, ``truth_ball_*``)."""
    hand, th, _ = thesis
    p = open_plant(hand, h=0.05, theta_a0=th, ball=_ball(), options={"force": 170, "grasp_force": 0, **STIFF})
    try:
        m = p.read()
        f = m.forces
        assert f is not None and f.points is not None and f.normals is not None
        c = np.array([m.truth[f"ball_{a}"] for a in "xyz"])
        d = c - f.points
        dist = np.linalg.norm(d, axis=1)
        assert np.all(np.abs(dist - R) < 1.5e-3)  # on the surface, within the contact's penetration
        cos = np.sum(f.normals * d / dist[:, None], axis=1)
        assert np.all(cos > np.cos(np.radians(3.0)))  # inward, towards the centre
        assert np.allclose(np.linalg.norm(f.normals, axis=1), 1.0)
    finally:
        p.close()


class _Step:
    dim = 1

    def __init__(self, a: float, b: float, t: float):
        self.a, self.b, self.t = a, b, t

    def value(self, t: float) -> np.ndarray:
        return np.array([self.a if t < self.t else self.b])

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(1)


def _squeeze_step(thesis, project: bool, tmp_path) -> tuple[float, float]:
    """Ball displacement (mm) over 3 s after a 20 → 30 N grip step at t = 1 s (object y
    held), and the final grip error (N)."""
    hand, th, grasp = thesis
    est = GraspEstimate(grasp)
    p = open_plant(hand, h=0.05, theta_a0=th, ball=_ball(), options={"force": 255, "grasp_force": 0, **STIFF})
    try:
        obj = ObjectTask("object", est, rows=[1], gain=10.0)
        ft = InternalForceTask("force", est, gain=3.0, grip=_Step(20.0, 30.0, 1.0), stiffness=15000.0,
                               project=project)
        log = CsvLog(tmp_path / f"p{int(project)}.csv")
        run(p, [obj, ft], duration=4.0, log=log, zoh=True, progress=False)
        t = log.column("t")
        B = np.column_stack([log.column(f"truth_ball_{a}") for a in "xyz"])
        i1 = int(np.searchsorted(t, 1.0))
        disp = float(np.max(np.linalg.norm(B[i1:] - B[i1], axis=1)) * 1e3)
        err = float(np.max(np.abs([log.column(f"force_err_{i}")[-1] for i in range(3)])))
        assert p.metrics()["grasp"]["held"]
        return disp, err
    finally:
        p.close()


def test_null_space_squeeze_does_not_move_the_object(thesis, tmp_path):
    d_proj, e_proj = _squeeze_step(thesis, True, tmp_path)
    d_naive, _ = _squeeze_step(thesis, False, tmp_path)
    assert e_proj < 1.0  # the projected squeeze reached its 30 N reference
    assert d_proj < 0.2  # mm: the object stays where it was
    assert d_proj < 0.25 * d_naive  # the naive squeeze pushes it (and keeps pushing)


def test_force_experiment_regulates_the_grip(tmp_path):
    from multifinger.experiments.runner import run_experiment

    res = run_experiment("object-tracking-force", tmp_path / "otf", plant="mujoco",
                         overrides=["duration=8.0", "tasks.force.settle=3.0"], plots=False,
                         progress=False)
    by = {c["metric"]: c for c in res.checks}
    # scored on the physics' measured grips (truth_grip_k), not on the controller's state
    assert "force.max_err_after_settle" not in by
    assert by["force.truth.max_err_after_settle"]["pass"], by["force.truth.max_err_after_settle"]
    assert by["grasp.held"]["pass"] and by["grasp.force.within_limit"]["pass"]
    # oracle: the reference's mean normal force is g = 20 N (its definition), so the physics'
    # per-finger grips average to 20 N within the ±2 N of the issue after the settle
    log = res.log
    assert log is not None
    t = log.column("t")
    grips = np.column_stack([log.column(f"truth_grip_{k}") for k in (1, 2, 3)])
    assert np.all(np.abs(grips[t >= 3.0].mean(axis=1) - 20.0) < 2.0)
    g = res.metrics["grasp"]
    lim = g["force"]["limit_N"]
    assert all(15.0 <= v <= 60.0 for v in lim)
    assert all(v <= L + 1.0 for v, L in zip(g["force"]["grip_max_N"], lim, strict=True))


def test_force_experiment_small_ball_within_band(tmp_path):
    """The 30 mm ball: projected with the model's contact points the physics' grips left the
    ±2 N band (2.5 N, already within these 12 s); with the measured contacts they stay inside."""
    from multifinger.experiments.runner import run_experiment

    res = run_experiment("object-tracking-force", tmp_path / "otf30", plant="mujoco",
                         overrides=["duration=12.0", "object.radius=30"], plots=False,
                         progress=False)
    by = {c["metric"]: c for c in res.checks}
    assert by["grasp.held"]["pass"]
    assert by["force.truth.max_err_after_settle"]["pass"], by["force.truth.max_err_after_settle"]
    # oracle independent of the reference's shares: the grips' mean is g = 20 N after the settle
    log = res.log
    assert log is not None
    t = log.column("t")
    grips = np.column_stack([log.column(f"truth_grip_{k}") for k in (1, 2, 3)])
    assert np.all(np.abs(grips[t >= 5.0].mean(axis=1) - 20.0) < 2.0)


def test_box_and_cylinder_in_the_scene(thesis):
    import mujoco

    hand, _, _ = thesis
    from multifinger.planning.plan import close_on_shape

    for shape in (ObjectShape.parse("box:size=0.05,0.06,0.05"),
                  ObjectShape.parse("cylinder:radius=0.032,height=0.045")):
        c = np.array([0.0, -0.02, 0.12])  # a pose the planner finds for both (pinch)
        th, P, _ = close_on_shape(hand, shape, c, None, -0.195)
        p = open_plant(hand, h=0.05, theta_a0=th,
                       ball={"center": tuple(c), "mass": 0.05, "friction": 1.0, "shape": shape})
        try:
            g = p.model.geom("ball_geom")
            want = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}
            assert int(g.type[0]) == int(want[shape.kind])
            kind, size = shape.mjcf_geom()
            assert np.allclose(g.size[:len(size)], size)
            assert np.allclose(p.model.body("ball").inertia, shape.inertia(0.05))
            for _ in range(10):
                p.command(np.zeros(4))
            assert p.metrics()["grasp"]["held"] and p.metrics()["grasp"]["shape"] == shape.text()
        finally:
            p.close()
