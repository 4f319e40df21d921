"""Grasp selection (planning/): ε against closed forms, the shapes' geometry against brute
force, the planner's grasps against the thesis's own closing routine, and the CLI's JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multifinger.cli import main
from multifinger.experiments.grasping import close_on_ball
from multifinger.model.robotiq3f import robotiq3f
from multifinger.planning import (
    MODES,
    ObjectShape,
    close_on_shape,
    cone_edges,
    epsilon,
    grasp_epsilon,
    plan_grasps,
)


# ------------------------------------------------------------------ ε, closed forms
@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_epsilon_of_frictionless_contacts_on_a_circle(n):
    # planar forces only: n unit normals at 360°/n; the hull is a regular n-gon inscribed in
    # the unit circle, whose inscribed circle has radius cos(π/n) (1/2 for three contacts)
    ang = 2 * np.pi * np.arange(n) / n
    W = -np.c_[np.cos(ang), np.sin(ang)]
    assert epsilon(W) == pytest.approx(np.cos(np.pi / n), abs=1e-12)


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_epsilon_of_three_frictional_contacts_on_a_circle_with_torque(mu):
    # planar wrenches (f_x, f_y, τ/R), three contacts at 120° on a circle of radius R, cone
    # edges n ± μt.  Each edge's torque is ±μ (R × μt / R), so the three edges with +μ span
    # the plane τ = μ, and those with −μ the plane τ = −μ: the hull's faces normal to the
    # torque axis lie at distance μ; the side faces lie farther for these μ, so ε = μ
    ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    W = []
    for a in ang:
        r = np.array([np.cos(a), np.sin(a)])
        n, t = -r, np.array([-r[1], r[0]])
        for s in (1.0, -1.0):
            f = n + s * mu * t
            W.append([f[0], f[1], r[0] * f[1] - r[1] * f[0]])
    assert epsilon(np.array(W)) == pytest.approx(mu, abs=1e-12)
    # frictionless, the normals pass through the centre: no torque at all, no closure
    W0 = [[*(-np.array([np.cos(a), np.sin(a)])), 0.0] for a in ang]
    assert epsilon(np.array(W0)) == 0.0


@pytest.mark.parametrize("m", [4, 8])
def test_epsilon_of_two_antipodal_cones(m):
    # forces only, contacts pushing along +z and −z with μ = 0.5: the hull is a prism whose
    # m-gon cross-section has inradius μ cos(π/m) and half height 1
    mu = 0.5
    W = np.vstack([cone_edges([0, 0, 1], mu, m), cone_edges([0, 0, -1], mu, m)])
    assert epsilon(W) == pytest.approx(min(1.0, mu * np.cos(np.pi / m)), abs=1e-12)


def test_epsilon_is_zero_without_closure():
    # three frictional contacts on the equator can push the ball in no vertical direction
    ang = 2 * np.pi * np.arange(3) / 3
    P = 0.04 * np.c_[np.cos(ang), np.sin(ang), np.zeros(3)]
    assert grasp_epsilon(P, -P / 0.04, 0.0, np.zeros(3)) == 0.0
    assert grasp_epsilon(P, -P / 0.04, 0.5, np.zeros(3), torque_scale=0.04) > 0.0


# ------------------------------------------------------------------ shapes
@pytest.mark.parametrize("text", ["sphere:radius=0.03", "cylinder:radius=0.03,height=0.08",
                                  "box:size=0.04,0.06,0.08"])
def test_shape_geometry_against_brute_force(text):
    shape = ObjectShape.parse(text)
    assert ObjectShape.parse(shape.text()) == shape
    rng = np.random.default_rng(1)
    # brute force: a dense sample of the surface
    u = rng.normal(size=(40000, 3))
    if shape.kind == "sphere":
        S = shape.radius * u / np.linalg.norm(u, axis=1)[:, None]
    else:
        if shape.kind == "cylinder":  # points on the side and the caps
            th = rng.uniform(0, 2 * np.pi, 30000)
            side = np.c_[shape.radius * np.cos(th), shape.radius * np.sin(th),
                         rng.uniform(-1, 1, 30000) * shape.half[2]]
            rr = shape.radius * np.sqrt(rng.uniform(0, 1, 20000))
            ph = rng.uniform(0, 2 * np.pi, 20000)
            caps = np.c_[rr * np.cos(ph), rr * np.sin(ph), np.sign(rng.uniform(-1, 1, 20000)) * shape.half[2]]
            S = np.vstack([side, caps])
        else:  # box faces
            F = []
            for i in range(3):
                for s in (-1, 1):
                    q = rng.uniform(-1, 1, (8000, 3)) * shape.half
                    q[:, i] = s * shape.half[i]
                    F.append(q)
            S = np.vstack(F)
    for p in rng.normal(size=(25, 3)) * 0.06:
        d = np.min(np.linalg.norm(S - p, axis=1))
        inside = shape.sdf(p) < 0
        assert abs(abs(float(shape.sdf(p))) - d) < 2e-3, (p, shape.sdf(p), d)
        c, n = shape.closest(p)
        assert abs(float(shape.sdf(c))) < 1e-9 and np.linalg.norm(n) == pytest.approx(1.0)
        if not inside:  # the outward normal points from the surface towards an outside point
            assert float(n @ (p - c)) > 0


def test_inertia_of_the_solids():
    m = 0.2
    box = ObjectShape.parse("box:size=0.02,0.04,0.06")
    assert box.inertia(m)[0] == pytest.approx(m * (0.04 ** 2 + 0.06 ** 2) / 12)
    cyl = ObjectShape.parse("cylinder:radius=0.03,height=0.1")
    assert cyl.inertia(m)[2] == pytest.approx(0.5 * m * 0.03 ** 2)


@pytest.mark.parametrize("bad", ["cube:size=1", "sphere", "sphere:radius=-1", "box:size=1,2",
                                 "cylinder:radius=0.1", "sphere:radius=0.1,height=2"])
def test_bad_shapes_are_refused(bad):
    with pytest.raises(ValueError):
        ObjectShape.parse(bad)


# ------------------------------------------------------------------ the planner
def test_modes_are_the_emulators_scissor_positions():
    from multifinger.hardware.bytemap import bytes_to_theta
    from multifinger.hardware.emulator.gripper import MODE_SCISSOR_BYTE
    from multifinger.hardware.registers import MODE_BASIC, MODE_PINCH, MODE_WIDE

    for name, mode in (("basic", MODE_BASIC), ("pinch", MODE_PINCH), ("wide", MODE_WIDE)):
        th = bytes_to_theta([0, 0, 0, MODE_SCISSOR_BYTE[mode]])[3]
        assert MODES[name] == pytest.approx(th, abs=1e-9)


def test_the_thesis_grasp_is_the_thesis_routines():
    hand = robotiq3f()
    c = np.array([0.0, -0.01, 0.1])
    th_ref, grasp = close_on_ball(hand, c, 0.0362, -0.152)
    th, P, N = close_on_shape(hand, ObjectShape.parse("sphere:radius=0.0362"), c, None, -0.152)
    assert np.allclose(th, th_ref, atol=1e-9)
    assert np.allclose(P - c, grasp.r_ko, atol=1e-9)
    assert np.allclose(N, -(P - c) / 0.0362, atol=1e-9)


def test_planned_grasps_are_feasible_and_ranked():
    hand = robotiq3f()
    shape = ObjectShape.parse("box:size=0.05,0.06,0.05")
    poses = [(np.array([0.0, y, z]), np.eye(3)) for y in (-0.02, 0.0) for z in (0.1, 0.12)]
    cands = plan_grasps(hand, shape, poses=poses, mu=0.5, robust=0.0)
    assert cands
    scores = [c.score for c in cands]
    assert scores == sorted(scores, reverse=True)
    assert 0 < scores[-1] and scores[0] <= 1.0
    for c in cands:
        assert np.all(c.theta_a >= hand.motor_lower - 1e-12) and np.all(c.theta_a <= hand.motor_upper + 1e-12)
        q = (c.contacts - c.center) @ c.R
        assert np.all(np.abs(shape.sdf(q)) < 1e-6)  # on the surface
        # the contacts are the fingertips at θ_a (independent: the hand's FK)
        assert np.allclose(hand.configuration(c.theta_a).fingertip_positions, c.contacts, atol=1e-12)
        assert c.epsilon > 0 and c.manipulability > 0 and c.mode in MODES


def test_grasp_plan_json(capsys):
    assert main(["grasp", "plan", "--object", "sphere:radius=0.0362", "--pose", "0,-0.01,0.1",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    g = out["grasps"]
    assert g and [x["score"] for x in g] == sorted((x["score"] for x in g), reverse=True)
    for x in g:
        assert {"theta_a", "mode", "contacts", "score", "manipulability", "epsilon"} <= set(x)
        assert len(x["theta_a"]) == 4 and len(x["contacts"]) == 3
    assert any(abs(x["theta_a"][3] + 0.152) < 1e-12 for x in g)  # the thesis's scissor is tried


def test_grasp_plan_travel_out_of_reach_leaves_no_stability(capsys):
    assert main(["grasp", "plan", "--object", "sphere:radius=0.0362", "--pose", "0,-0.01,0.1",
                 "--travel", "0,0.2,0", "--json"]) == 0
    g = json.loads(capsys.readouterr().out)["grasps"]
    assert g and all(x["epsilon"] == 0.0 for x in g)
    assert main(["grasp", "plan", "--object", "sphere:radius=0.0362", "--travel", "0,1"]) == 2
    assert "dx,dy,dz" in capsys.readouterr().err


def test_grasp_plan_refuses_a_bad_object(capsys):
    assert main(["grasp", "plan", "--object", "cube:size=1"]) == 2
    err = capsys.readouterr().err
    assert "cube:size=1" in err and "sphere" in err


def test_robust_scores_are_worst_cases_over_positioning_errors():
    hand = robotiq3f()
    shape = ObjectShape.parse("sphere:radius=0.0362")
    poses = [(np.array([0.0, y, 0.1]), np.eye(3)) for y in (-0.01, 0.0, 0.01)]
    nominal = plan_grasps(hand, shape, poses=poses, mu=0.5, robust=0.0)
    robust = plan_grasps(hand, shape, poses=poses, mu=0.5, robust=0.003)
    assert len(robust) == len(nominal)
    for c in robust:
        nom = c.extra["nominal"]
        assert c.epsilon <= nom["epsilon"] + 1e-12 and c.manipulability <= nom["manipulability"] + 1e-12
        if c.epsilon > 0:  # survived: every displaced pose still closes (independent re-check)
            for ax in range(3):
                for s in (-1, 1):
                    cc = c.center.copy()
                    cc[ax] += s * 0.003
                    close_on_shape(hand, shape, cc, None, c.extra["scissor"])
    scores = [c.score for c in robust]
    assert scores == sorted(scores, reverse=True)


def test_travel_scores_the_grasp_where_the_task_moves_the_object():
    # the planner told the task's travel: a grasp that survives it closes on the object there
    # too (re-checked here by the closing routine itself); a travel out of the hand's reach
    # (20 cm) leaves no examined grasp a stability
    hand = robotiq3f()
    shape = ObjectShape.parse("sphere:radius=0.0362")
    poses = [(np.array([0.0, y, 0.1]), np.eye(3)) for y in (-0.01, 0.0, 0.01)]
    moves = [(0.0, -0.025, 0.0), (0.0, 0.025, 0.0)]
    told = plan_grasps(hand, shape, poses=poses, mu=0.5, robust=0.0, travel=moves)
    assert told and all(c.extra["travel"] == [list(m) for m in moves] for c in told)
    for c in told:
        if c.epsilon > 0:
            for m in moves:
                close_on_shape(hand, shape, c.center + np.array(m), None, c.extra["scissor"])
    far = plan_grasps(hand, shape, poses=poses, mu=0.5, robust=0.0, travel=[(0.0, 0.2, 0.0)])
    assert far and all(c.epsilon == 0.0 and c.score == 0.0 for c in far)


def test_normals_of_points_on_the_surface_are_the_faces():
    # a contact found by root finding lies on the surface to round-off, either side of it:
    # its normal is the face's, never a fallback direction
    box = ObjectShape.parse("box:size=0.05,0.06,0.05")
    cyl = ObjectShape.parse("cylinder:radius=0.03,height=0.08")
    for eps in (-1e-15, 0.0, 1e-15, 1e-12):
        assert np.allclose(box.normal([0.001, -0.03 - eps, -0.0133]), [0, -1, 0])
        assert np.allclose(box.normal([0.0251 + eps - 0.0001, 0.01, 0.0]), [1, 0, 0])
        assert np.allclose(cyl.normal([0.0, 0.03 + eps, 0.01]), [0, 1, 0])
        assert np.allclose(cyl.normal([0.001, 0.002, 0.04 + eps]), [0, 0, 1])
