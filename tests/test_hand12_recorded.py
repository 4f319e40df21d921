"""The author's own 12-DoF run (thesis 4.2.6, experiments/recordings/12DOF_exp.mat) as the oracle: what
the recording decodes to, our replay of it (hand12-recorded), and the pieces the replay
needs (the basic solver, the recorded clock, the blended reference, hand12-ellipse)."""

import csv
import json

import numpy as np
import pytest
from scipy.io import loadmat

from multifinger import hand12dof
from multifinger.control.references import BlendIn, Ellipse, Sinusoid
from multifinger.control.solver import basic_solve
from multifinger.errors import PlantError
from multifinger.experiments import recording
from multifinger.experiments.recording import RECORDINGS_DIR
from multifinger.experiments.runner import load_config, run_experiment
from multifinger.grasp import Grasp
from multifinger.plants.kinematic import KinematicPlant

DATA = RECORDINGS_DIR / "12DOF_exp.mat"
RAW = loadmat(str(DATA))  # the author's arrays, read here without our loader
STATE = RAW["state_vec"]
IT = int(RAW["it_ctrl"][0, 0]) - 1


@pytest.fixture(scope="module")
def rec():
    return recording.load_recording(DATA)


@pytest.fixture(scope="module")
def dec(rec):
    return recording.decode(rec)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    out = tmp_path_factory.mktemp("hand12-recorded")
    res = run_experiment("hand12-recorded", out, overrides=[f'recording.file="{DATA}"'], plots=False)
    return res, out


def _tips_mm(theta):
    return hand12dof().configuration(theta).fingertip_positions.reshape(-1) * 1e3


# ------------------------------------------------------------------ what the data says
def test_fk_of_the_decoded_start_is_the_first_recorded_state(dec):
    """His θ_0 = deg2rad(−30, 30, 30, 0 | −30, 30, 30, −10 | −30, 30, 30, −10) through our
    hand12dof gives his first fingertips; his finger-3 scissor joint is our −θ_34."""
    theta0 = np.asarray(dec["theta0"])
    np.testing.assert_allclose(dec["theta0_author_deg"], [-30, 30, 30, 0, -30, 30, 30, -10,
                                                          -30, 30, 30, -10], atol=1e-12)
    assert np.max(np.abs(_tips_mm(theta0) - STATE[:, 0])) < 1e-9
    # without the sign map finger 3 is 44.6 mm off: the sign is in the data, not a choice
    unflipped = theta0 * recording.AUTHOR_SIGN
    assert np.max(np.abs(_tips_mm(unflipped) - STATE[:, 0])) > 40.0
    # and our FK reproduces every recorded state of the run from his recorded θ
    assert dec["fk_error_max_pregrasp"] < 1e-9 and dec["fk_error_max_object"] < 1e-9


def test_the_loop_timing_gains_and_switch(dec, rec):
    assert rec.n == 770 and IT == 25 and dec["t_switch"] == pytest.approx(1.997031, abs=1e-6)
    assert dec["step_residual"] < 1e-12  # θ_k − θ_{k−1} = (t_k − t_{k−1}) u_k exactly
    assert np.allclose(dec["pregrasp_gain"]["K"][1:], 5.0, atol=1e-9)  # row 0: e = 0 throughout
    assert max(dec["pregrasp_gain"]["residual_max"]) < 1e-9
    assert np.allclose(dec["object_gain"]["K"], 5.0, atol=1e-9)
    assert np.allclose(dec["object_gain"]["f"], 1.0, atol=1e-9)  # + the reference's rate
    assert np.allclose(dec["relative_gain"]["K"], 10.0, atol=1e-9)
    assert dec["pregrasp_stop_rule"] and dec["pregrasp_pinv_residual"] < 1e-12
    assert dec["ball_center"] == pytest.approx([0.0, 0.0, 60.0], abs=1e-9)
    assert dec["ball_radius"] == pytest.approx(30.0, abs=1e-9)
    assert dec["object_zero_joints"] == [[2, 6, 10]]  # θ_k3 never move after the switch


def test_the_reference_is_an_ellipse_in_the_plane_x_equals_y(dec):
    """Closed form x = y = 20 sin(2πt/5), z = 50 + 20 cos(2πt/5) on the recorded clock (t = 0
    at the pre-grasp's start) fits every sample to 1e-6 mm; the printed all-sine form does not."""
    ref = dec["reference"]
    assert ref["center"] == [0.0, 0.0, 50.0] and ref["u"] == [0.0, 0.0, 20.0]
    assert ref["v"] == [20.0, 20.0, 0.0] and ref["period"] == 5.0
    assert ref["residual_max"] < 1e-6
    t = RAW["time_vec"].ravel()[IT:]
    X = RAW["ref_vec"][:3, IT:]
    w = 2 * np.pi / 5
    closed = np.vstack([20 * np.sin(w * t), 20 * np.sin(w * t), 50 + 20 * np.cos(w * t)])
    printed = np.vstack([20 * np.sin(w * t), 20 * np.sin(w * t), 50 + 20 * np.sin(w * t)])
    assert np.max(np.abs(closed - X)) < 1e-6 and np.max(np.abs(printed - X)) > 20.0
    assert np.max(np.abs(np.linalg.norm(np.vstack([X[0], X[2] - 50]), axis=0) - 20)) < 1e-9


def test_config_holds_the_decoded_values(dec):
    cfg = load_config("hand12-recorded")
    assert np.allclose(cfg["initial"]["theta_a"], dec["theta0"], atol=1e-12)
    assert cfg["object"]["center"] == pytest.approx(dec["ball_center"], abs=1e-9)
    tasks = {t["name"]: t for t in cfg["tasks"]}
    assert tasks["object"]["gain"] == 5.0 and tasks["relative"]["gain"] == 10.0
    assert cfg["pregrasp"]["gain"] == 5.0
    r = tasks["object"]["reference"]
    for k in ("center", "u", "v"):
        assert r[k] == dec["reference"][k]
    assert r["omega"] == pytest.approx(dec["reference"]["omega"], rel=1e-15)
    assert cfg["recording"]["first_hold"] == recording.AUTHOR_FIRST_HOLD


def test_R_po_cannot_move_the_object_rows():
    """Σ r_ko = 0 for the contacts of 4.2.6, so p_o = mean p_k and J_Po = mean J_Pk whatever
    R_po is: the online R_po of 4.2.6 (his Euler-integrated quaternion, our exact one)
    cannot change the states being compared."""
    from multifinger.spatial import integrate_rotation

    hand = hand12dof()
    cfg = hand.configuration(np.linspace(-0.5, 1.0, 12))
    s, c = np.sin(np.pi / 3), np.cos(np.pi / 3)
    r_ko = np.array([[0, -30, 0], [30 * s, 30 * c, 0], [-30 * s, 30 * c, 0]]) * 1e-3
    mean_JP = np.mean([cfg.J_F[k][:3] for k in range(3)], axis=0)
    for w in ([0, 0, 0], [0.3, -0.5, 0.2], [1.0, 0.4, -0.7]):
        g = Grasp(r_ko, integrate_rotation(np.eye(3), w, 1.0))
        np.testing.assert_allclose(g.J_o(cfg)[:3], mean_JP, atol=1e-14)
        np.testing.assert_allclose(g.object_position(cfg.fingertip_positions),
                                   cfg.fingertip_positions.mean(axis=0), atol=1e-15)


def test_basic_solve_is_the_authors_backslash(rec, dec):
    """At his recorded θ, our basic solution of his v is his u (MATLAB's J\\v), to 1e-9."""
    hand = hand12dof()
    s, c = np.sin(np.pi / 3), np.cos(np.pi / 3)
    g = Grasp(np.array([[0, -30, 0], [30 * s, 30 * c, 0], [-30 * s, 30 * c, 0]]) * 1e-3)
    before = rec.theta_before(dec["theta0"])
    for k in range(IT, rec.n, 37):
        cfg = hand.configuration(before[:, k])
        J = np.vstack([g.J_o(cfg)[:3], cfg.J_r])
        u = basic_solve(J, rec.v[:, k] * 1e-3, 1e-12)
        np.testing.assert_allclose(u, rec.dtheta[:, k], atol=1e-9)
        assert np.allclose(J @ u, rec.v[:, k] * 1e-3, atol=1e-12)
        assert np.linalg.norm(np.linalg.pinv(J) @ (rec.v[:, k] * 1e-3) - u) > 1e-3


# ------------------------------------------------------------------ the replay
def test_replay_reproduces_the_authors_states(replayed):
    res, out = replayed
    assert all(c["pass"] for c in res.checks), res.checks
    m = json.loads((out / "metrics.json").read_text())
    cmp = m["compare"]["state_mm"]
    assert cmp["after_pregrasp"]["object_rms"] <= 0.5  # the goal
    assert max(cmp["whole"]["max"]) < 1e-6  # in fact: the same run to rounding
    assert max(m["compare"]["u_rad_s"]["whole"]["max"]) < 1e-6
    assert m["pregrasp"]["stop_rule_met"]  # our pre-grasp ends where his did, by his rule
    with open(out / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 770
    cols = rows[0].keys()
    for c in [f"object_xi_{i}" for i in range(3)] + [f"relative_xi_{i}" for i in range(6)]:
        assert c in cols
    # the oracle read directly: our logged object position against his state_vec
    ours = np.array([[float(r[f"object_xi_{i}"]) for i in range(3)] for r in rows[IT:]]).T * 1e3
    assert np.sqrt(np.mean((ours - STATE[:3, IT:]) ** 2)) < 1e-6
    t = np.array([float(r["t"]) for r in rows])
    np.testing.assert_array_equal(t, RAW["time_vec"].ravel())  # on his clock
    # the thesis's figures on his run and ours: |u| < 1 rad/s, error 1.08 mm (not ≤ 1 mm)
    tb = m["thesis_bounds"]
    assert tb["author"]["u_max"] < 1.0 and 1.0 < tb["author"]["object_max_err"] < 1.1
    assert tb["ours"]["object_max_err"] == pytest.approx(tb["author"]["object_max_err"], abs=1e-9)


def test_replay_with_the_pseudo_inverse_drifts(tmp_path):
    """The thesis's J^† (3.33) instead of his backslash: the same states to 0.1 mm while the
    null-space motion is small, then finger 1 drifts away and the run parts from his."""
    res = run_experiment("hand12-recorded", tmp_path, plots=False,
                         overrides=[f'recording.file="{DATA}"', 'solver.method="pinv"'])
    assert not res.checks[0]["pass"]  # object RMS > 0.5 mm over the whole run
    with open(tmp_path / "compare.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    d = np.array([[float(r[f"ours_state_{i}"]) - float(r[f"author_state_{i}"]) for i in range(3)]
                  for r in rows])
    early = (t > 3.0) & (t < 45.0)
    assert np.max(np.linalg.norm(d[early], axis=1)) < 0.1
    assert np.max(np.linalg.norm(d[t > 45.0], axis=1)) > 2.0


# ------------------------------------------------------------------ the pieces
def test_kinematic_plant_replays_a_clock():
    hand = hand12dof()
    th0 = np.full(12, 0.2)
    clock = [0.0, 0.3, 0.4, 0.45]
    holds = [0.05, 0.3, 0.1]
    p = KinematicPlant(hand, th0, 0.1, clock=clock, holds=holds)
    u = np.linspace(-1, 1, 12)
    seen = [p.read().t]
    for _ in range(3):
        p.command(u)
        seen.append(p.read().t)
    assert seen == clock
    np.testing.assert_allclose(p.read().theta_a, th0 + u * sum(holds), atol=1e-15)
    with pytest.raises(PlantError):
        p.command(u)
    q = KinematicPlant(hand, th0, 0.1, clock=clock)  # default holds: the clock's steps
    q.command(u)
    np.testing.assert_allclose(q.read().theta_a, th0 + 0.3 * u, atol=1e-15)
    with pytest.raises(ValueError):
        KinematicPlant(hand, th0, 0.1, clock=[0.0, 0.2, 0.1])
    with pytest.raises(ValueError):
        KinematicPlant(hand, th0, 0.1, clock=clock, delay=0.05)
    with pytest.raises(ValueError):
        KinematicPlant(hand, th0, 0.1, holds=holds)


def test_basic_solve_keeps_rank_columns_and_solves():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(4, 7))
    b = rng.normal(size=4)
    u = basic_solve(J, b, 1e-12)
    assert np.sum(u == 0.0) == 3
    keep = np.flatnonzero(u)
    np.testing.assert_allclose(np.linalg.solve(J[:, keep], b), u[keep], atol=1e-12)


def test_blend_in_starts_at_rest_and_becomes_the_reference():
    ell = Ellipse([0, 0, 0.05], [0, 0, 0.02], [0.02, 0.02, 0], 2 * np.pi / 5)
    x0 = np.array([0.0, 0.0, 0.06])
    b = BlendIn(ell, x0, 2.0)
    np.testing.assert_allclose(b.value(0.0), x0)
    np.testing.assert_allclose(b.rate(0.0), 0.0)
    for t in (2.0, 3.7):
        np.testing.assert_allclose(b.value(t), ell.value(t))
        np.testing.assert_allclose(b.rate(t), ell.rate(t))
    eps = 1e-6
    for t in (0.3, 1.0, 1.9):  # the rate is the derivative of the value
        fd = (b.value(t + eps) - b.value(t - eps)) / (2 * eps)
        np.testing.assert_allclose(b.rate(t), fd, atol=1e-8)


def test_hand12_ellipse_passes_from_the_authors_start(tmp_path):
    res = run_experiment("hand12-ellipse", tmp_path, plots=False)
    assert all(c["pass"] for c in res.checks), res.checks
    with open(tmp_path / "log.csv") as f:
        rows = list(csv.DictReader(f))
    p0 = [float(rows[0][f"object_xi_{i}"]) for i in range(3)]
    assert p0 == pytest.approx([0.0, 0.0, 0.06], abs=1e-6)  # his pre-grasp ball
    assert float(rows[0]["object_err_0"]) == 0.0  # the reference starts at the object
    R = np.array([[float(r[f"object_xid_{i}"]) for i in range(3)] for r in rows])
    t = np.array([float(r["t"]) for r in rows])
    after = t >= 2.0  # after the blend: the ellipse in the plane x = y
    np.testing.assert_allclose(R[after, 0], R[after, 1], atol=1e-15)
    np.testing.assert_allclose(np.hypot(R[after, 0], R[after, 2] - 0.05), 0.02, atol=1e-12)


def test_hand12_segment_is_the_printed_law():
    cfg = load_config("hand12-segment")
    spec = next(t for t in cfg["tasks"] if t["name"] == "object")["reference"]
    ref = Sinusoid(spec["a"], spec["omega"], spec["b"], spec.get("phase", 0.0))
    P = np.array([ref.value(t) for t in np.linspace(0, 5, 50)])
    d = P - P[0]
    assert np.linalg.matrix_rank(d, tol=1e-9) == 1  # every point on one line: a segment
