"""The internal-force task (control/force.py) without physics: the internal forces exert no
wrench (checked by summing forces and moments by hand), the least-friction reference has the
closed form of a symmetric grasp, and the task's state ignores external loads."""

from __future__ import annotations

import numpy as np
import pytest

from multifinger.control import Constant, ObjectTask, RunState
from multifinger.control.force import (
    InternalForceTask,
    contact_map,
    edge_basis,
    internal_basis,
    internal_projector,
    least_friction_internal,
    normal_rows,
)
from multifinger.control.tasks import GraspEstimate
from multifinger.measurement import ContactForces, Measurement
from multifinger.model.robotiq3f import robotiq3f

RNG = np.random.default_rng(7)


def _wrench(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Net force and moment about the object centre, summed by hand."""
    F = f.reshape(-1, 3)
    return np.concatenate([F.sum(axis=0), sum(np.cross(rk, fk) for rk, fk in zip(r, F, strict=True))])


def _random_contacts(n: int = 3) -> np.ndarray:
    return RNG.normal(size=(n, 3)) * 0.03


def test_internal_forces_exert_no_wrench():
    for _ in range(5):
        r = _random_contacts()
        P = internal_projector(r)
        assert np.allclose(P, P.T) and np.allclose(P @ P, P)
        assert np.linalg.matrix_rank(P, tol=1e-9) == 3  # 3n − 6 for n = 3
        for _ in range(3):
            f = P @ RNG.normal(size=9)
            assert np.allclose(_wrench(r, f), 0.0, atol=1e-12)
        E = edge_basis(r)
        for j in range(E.shape[1]):
            assert np.allclose(_wrench(r, E[:, j]), 0.0, atol=1e-12)
        # the edge squeezes span the same space as P_N's range
        assert np.allclose(P @ E, E, atol=1e-12)
        assert internal_basis(r).shape == (9, 3)


def test_external_forces_have_no_internal_part():
    r = _random_contacts()
    A = contact_map(r)
    w = RNG.normal(size=6)
    f = A @ w  # a force field that is "rigid": in range(A_P), orthogonal to N(A_Pᵀ)
    assert np.allclose(internal_projector(r) @ f, 0.0, atol=1e-12)


def test_least_friction_squeeze_of_a_symmetric_grasp_is_normal():
    # three contacts on the equator of a sphere at 120°: pushing equally along the normals
    # is internal and uses no friction, so it must be the least-friction internal force
    ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    r = 0.04 * np.c_[np.cos(ang), np.sin(ang), np.zeros(3)]
    n = -r / 0.04
    f = least_friction_internal(r, n).reshape(3, 3)
    assert np.allclose(f, n, atol=1e-6)
    assert np.allclose(normal_rows(n) @ f.reshape(-1), 1.0, atol=1e-6)


def test_least_friction_squeeze_has_unit_mean_normal_and_no_wrench():
    ang = np.array([np.pi / 2, -np.pi / 6 + 0.3, 7 * np.pi / 6 - 0.2])
    r = 0.04 * np.c_[np.cos(ang), np.sin(ang), np.full(3, 0.2)]
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    f = least_friction_internal(r, n)
    assert np.allclose(_wrench(r, f), 0.0, atol=1e-12)
    assert float(np.mean(normal_rows(n) @ f)) == pytest.approx(1.0)


@pytest.fixture
def thesis_grasp():
    from multifinger.experiments.grasping import close_on_ball

    hand = robotiq3f()
    c = np.array([0.0, -0.01, 0.1])
    th, grasp = close_on_ball(hand, c, 0.0362, -0.152)
    return hand, th, grasp, c


def test_task_reads_the_internal_part_and_ignores_gravity(thesis_grasp):
    hand, th, grasp, c = thesis_grasp
    est = GraspEstimate(grasp)
    task = InternalForceTask("force", est, gain=2.0, grip=Constant([20.0]), stiffness=1e4)
    cfg = hand.configuration(th)
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    # the fingers hold a 0.3 kg object against gravity (any balancing forces) and squeeze
    ext = np.linalg.lstsq(contact_map(r).T, np.array([0, 0, 0.3 * 9.81, 0, 0, 0]), rcond=None)[0]
    ext = contact_map(r) @ np.linalg.lstsq(contact_map(r), ext, rcond=None)[0]  # in range(A_P)
    assert np.allclose(_wrench(r, ext)[:3], [0, 0, 0.3 * 9.81])
    squeeze = 15.0 * least_friction_internal(r, n)
    for f in (squeeze, squeeze + ext):
        meas = Measurement(0.0, th, forces=ContactForces(normal=normal_rows(n) @ f,
                                                         vectors=f.reshape(3, 3)))
        run = RunState()
        st = task.start(cfg, meas, run)
        assert task.grip_force(cfg, meas, st.memory) == pytest.approx(15.0, abs=1e-9)
        # the reference is 20 N of the same squeeze: the error is 5 N of it
        e = task.error(cfg, meas, 0.0, st)
        assert np.allclose(e, 5.0 * task.shares, atol=1e-9)
    J = task.jacobian(cfg, meas, st.memory)
    assert J.shape == (3, 4) and np.all(np.isfinite(J))


def test_task_holds_without_force_sensing(thesis_grasp):
    hand, th, grasp, _ = thesis_grasp
    task = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]))
    assert not task.valid(Measurement(0.0, th))
    with pytest.raises(ValueError, match="contact forces"):
        task.start(hand.configuration(th), Measurement(0.0, th))


def test_stacked_with_the_object_task_the_squeeze_leaves_the_object_row_still(thesis_grasp):
    # model-level null-space property: a pure squeeze command (object row at rest) moves
    # the object estimate not at all along the controlled row
    from multifinger.control.solver import build, solve_stacked

    hand, th, grasp, _ = thesis_grasp
    est = GraspEstimate(grasp)
    obj = ObjectTask("object", est, rows=[1], gain=1.0)
    task = InternalForceTask("force", est, gain=1.0, grip=Constant([30.0]), stiffness=1e4)
    cfg = hand.configuration(th)
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    f = 20.0 * least_friction_internal(r, n)
    meas = Measurement(0.0, th, forces=ContactForces(normal=normal_rows(n) @ f, vectors=f.reshape(3, 3)))
    run = RunState.start([obj, task], cfg, meas)
    st = build([obj, task], cfg, meas, 0.0, run)
    u = solve_stacked(st).u
    assert np.linalg.norm(u) > 1e-4  # it does squeeze
    assert abs(float(grasp.J_Po(cfg)[1] @ u)) < 1e-12


def test_current_sensing_takes_the_grip_along_the_model_normals(thesis_grasp):
    # a hardware plant senses only magnitudes (motor currents): the task puts them along the
    # model normals, so a squeeze along the normals reads the same either way
    hand, th, grasp, _ = thesis_grasp
    task = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]))
    cfg = hand.configuration(th)
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    fn = np.array([25.0, 14.0, 14.0])
    full = ContactForces(normal=fn, vectors=fn[:, None] * n)
    mags = ContactForces(normal=fn, vectors=None, source="current")
    s_full = task.state(cfg, Measurement(0.0, th, forces=full), task.start(cfg, Measurement(0.0, th, forces=full)).memory)
    s_mags = task.state(cfg, Measurement(0.0, th, forces=mags), task.start(cfg, Measurement(0.0, th, forces=mags)).memory)
    assert np.allclose(s_full, s_mags)


def test_truth_rows_compare_measured_grips_with_what_the_reference_asks(thesis_grasp):
    # the metrics score the physics' per-finger grips: an internal force built by hand from
    # edge tensions t (each pair pressed along the line between its contacts) asks finger k
    # for the normal force n_k · f_k, computed here by hand
    _, _, grasp, _ = thesis_grasp
    task = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]))
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    T = np.array([[10.0, 5.0, 5.0], [3.0, 12.0, 1.0]])
    want = []
    for t in T:
        f = np.zeros((3, 3))
        for tij, (i, j) in zip(t, ((0, 1), (0, 2), (1, 2)), strict=True):
            d = (r[j] - r[i]) / np.linalg.norm(r[j] - r[i])
            f[i] += tij * d
            f[j] -= tij * d
        want.append(np.einsum("kj,kj->k", n, f))
    grips = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    ref, true = task.truth_rows(T, grips)
    assert np.allclose(ref, want, atol=1e-9) and np.array_equal(true, grips)
    naive = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]), project=False)
    ref, true = naive.truth_rows(T, grips)
    assert np.array_equal(ref, T) and np.array_equal(true, grips)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def test_measured_contacts_give_the_normal_forces_the_truth_scores(thesis_grasp):
    # the fingers have rolled on the ball: each touches it 8-15° away from the grasp's point.
    # An internal force built by hand at the rolled contacts (edge tensions along the lines
    # between them) plus forces holding a 0.2 kg ball: the state read at the measured contacts
    # asks, through truth_rows, exactly the normal forces n̂_k · f_k of that internal force
    hand, th, grasp, c = thesis_grasp
    task = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]))
    cfg = hand.configuration(th)
    r0 = grasp.r_ko @ grasp.R_po.T
    axes = [np.array([1.0, 0.2, 0.0]), np.array([0.0, 1.0, 0.5]), np.array([0.3, -0.4, 1.0])]
    r = np.array([_rot(a, np.radians(d)) @ rk for a, d, rk in zip(axes, (12.0, 8.0, 15.0), r0, strict=True)])
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    f_int = np.zeros((3, 3))
    for tij, (i, j) in zip((9.0, 11.0, 4.0), ((0, 1), (0, 2), (1, 2)), strict=True):
        d = (r[j] - r[i]) / np.linalg.norm(r[j] - r[i])
        f_int[i] += tij * d
        f_int[j] -= tij * d
    want = np.einsum("kj,kj->k", n, f_int)
    ext = np.linalg.lstsq(contact_map(r).T, np.array([0, 0, 0.2 * 9.81, 0, 0, 0]), rcond=None)[0]
    f = f_int.reshape(-1) + ext
    assert np.allclose(_wrench(r, f)[:3], [0, 0, 0.2 * 9.81])
    sensed = ContactForces(normal=normal_rows(n) @ f, vectors=f.reshape(3, 3),
                           points=np.asarray(c) + r, normals=n)
    meas = Measurement(0.0, th, forces=sensed)
    xi = task.state(cfg, meas, task.start(cfg, meas, RunState()).memory)
    ref, _ = task.truth_rows(xi[None, :], want[None, :])
    assert np.allclose(ref[0], want, atol=1e-9)
    # read at the grasp's contacts (no positions sensed) the same forces ask for other ones
    blind = ContactForces(normal=sensed.normal, vectors=sensed.vectors)
    mb = Measurement(0.0, th, forces=blind)
    xb = task.state(cfg, mb, task.start(cfg, mb, RunState()).memory)
    assert np.max(np.abs(task.truth_rows(xb[None, :], want[None, :])[0][0] - want)) > 0.3
    # a finger without a measured contact falls back to the model's point and normal
    pts = np.asarray(c) + r
    pts[2] = np.nan
    part = ContactForces(normal=sensed.normal, vectors=sensed.vectors, points=pts, normals=n)
    mp = Measurement(0.0, th, forces=part)
    P, N = task.contact_frame(cfg, task.start(cfg, mp, RunState()).memory)
    assert np.allclose(P[2], cfg.fingertip_positions[2]) and np.allclose(N[2], -r0[2] / np.linalg.norm(r0[2]))
    assert np.allclose(P[:2], pts[:2]) and np.allclose(N[:2], n[:2])
