"""The compiled step of a linear plan (control/compiled_step.py) against the NumPy path it
replaces (``build`` + ``solve_stacked``, itself checked against the thesis's formulas and
numpy's pinv in test_solver_fast_paths.py): every output of a step, the odometry over a
sequence of configurations, whole runs, and the steps it must leave to the NumPy path.
The singular values are held to LAPACK's (numpy.linalg.svd)."""

import numpy as np
import pytest

pytest.importorskip("numba")

from multifinger.control import (  # noqa: E402
    Constant,
    RelativeTask,
    Sinusoid,
    build,
    compiled_step,  # noqa: E402
    read_log,
    solve_stacked,
)
from multifinger.control import solver as solver_mod  # noqa: E402
from multifinger.control.solver import _Plan, step  # noqa: E402
from multifinger.control.state import RunState  # noqa: E402
from multifinger.experiments.runner import (  # noqa: E402
    EXPERIMENTS,
    build_experiment,
    load_config,
    make_plant,
    run_experiment,
)


def _setup(name="object-tracking", **overrides):
    b = build_experiment(load_config(name))
    plant = make_plant(b)
    meas = plant.read()
    hand = b.hand
    cfg = hand.configuration(meas.theta_a, policy="clip")
    return b, hand, meas, cfg


def _pair(b, cfg, meas):
    """Two runs started alike: one for the compiled step, one for the NumPy path."""
    return (RunState.start(b.tasks, cfg, meas, zoh_h=0.1), RunState.start(b.tasks, cfg, meas, zoh_h=0.1))


def _numpy_step(tasks, cfg, meas, t, state, **kw):
    st = build(tasks, cfg, meas, t, state)
    return st, solve_stacked(st, **kw)


def _assert_same(a, b, tol=1e-12):
    (st1, s1), (st2, s2) = a, b
    scale = max(1.0, float(np.abs(s2.u).max()))
    np.testing.assert_allclose(s1.u, s2.u, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(s1.singular_values, s2.singular_values, rtol=1e-13, atol=1e-15)
    assert s1.rank == s2.rank and s1.saturated == s2.saturated
    assert s1.scale == pytest.approx(s2.scale, rel=1e-12) and s1.damping == s2.damping
    if np.isfinite(s2.condition):
        assert s1.condition == pytest.approx(s2.condition, rel=1e-10)
    else:
        assert not np.isfinite(s1.condition)
    for f in ("J_s", "error", "feedforward", "rhs"):
        np.testing.assert_allclose(getattr(st1, f), getattr(st2, f), rtol=0, atol=1e-14)
    assert st1.labels == st2.labels and st1.slices == st2.slices and st1.held == st2.held
    for k in st2.states:
        np.testing.assert_allclose(st1.states[k], st2.states[k], rtol=0, atol=1e-14)
        np.testing.assert_allclose(st1.targets[k], st2.targets[k], rtol=0, atol=1e-15)


@pytest.mark.parametrize("shape", [(4, 4), (3, 4), (2, 6), (1, 4), (6, 6)])
def test_jacobi_singular_values_are_lapacks(shape):
    rng = np.random.default_rng(sum(shape))
    for cond in (1.0, 1e2, 1e6, 1e12):
        for _ in range(20):
            m, n = shape
            U, _ = np.linalg.qr(rng.normal(size=(m, m)))
            V, _ = np.linalg.qr(rng.normal(size=(n, n)))
            s = np.geomspace(1.0, 1.0 / cond, m) * rng.uniform(0.1, 10.0)
            A = U @ np.diag(s) @ V[:m]
            ref = np.linalg.svd(A, compute_uv=False)
            got = compiled_step.singular_values(A)
            # LAPACK's own error is ≈ ε σ_max on every σ
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14 * ref[0])


def test_a_rank_deficient_matrix_has_zero_singular_values():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 4))
    A[2] = A[0] - 2 * A[1]
    s = compiled_step.singular_values(A)
    assert s[2] < 1e-14 * s[0]
    np.testing.assert_allclose(s[:2], np.linalg.svd(A, compute_uv=False)[:2], rtol=1e-13)


def test_object_tracking_steps_match_the_numpy_path_along_a_trajectory():
    """A run's sequence of configurations (the odometry integrates over them): every step's
    stacking and solution, and the odometry's p_o and J_Po, as the NumPy path's."""
    b, hand, meas, cfg = _setup()
    r1, r2 = _pair(b, cfg, meas)
    lim = hand.motor_speed_max
    rng = np.random.default_rng(0)
    theta = meas.theta_a.copy()
    lin = None
    for k in range(40):
        c = hand.configuration(theta, policy="clip")
        t = 0.1 * k
        got = step(b.tasks, c, meas, t, r1, limits=lim)
        ref = _numpy_step(b.tasks, c, meas, t, r2, limits=lim)
        _assert_same(got, ref)
        lin = _Plan.of(b.tasks, r1).linear
        theta = np.clip(theta + 0.1 * got[1].u + rng.normal(0, 0.01, 4), hand.motor_lower, hand.motor_upper)
    assert isinstance(lin, solver_mod._Linear)  # the compiled path took these steps
    o1 = r1.odometry(b.tasks[0].estimate, cfg)
    o2 = r2.odometry(b.tasks[0].estimate, cfg)
    c = hand.configuration(theta, policy="clip")
    np.testing.assert_allclose(o1.p_o(c), o2.p_o(c), rtol=0, atol=1e-14)
    np.testing.assert_allclose(o1.J_o(c), o2.J_o(c), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(o1.J_o(c)[:3], o1.J_Po(c))


@pytest.mark.parametrize("damping", [0.0, 0.05, 2])
@pytest.mark.parametrize("limits", ["motor", "tight", None, "scalar"])
def test_damping_and_saturation_match(damping, limits):
    b, hand, meas, cfg = _setup()
    lim = {"motor": hand.motor_speed_max, "tight": hand.motor_speed_max * 1e-3, None: None,
           "scalar": 0.01}[limits]
    r1, r2 = _pair(b, cfg, meas)
    rng = np.random.default_rng(1)
    for k in range(5):
        theta = np.clip(meas.theta_a + rng.normal(0, 0.05, 4), hand.motor_lower, hand.motor_upper)
        c = hand.configuration(theta, policy="clip")
        got = step(b.tasks, c, meas, 0.3 * k, r1, damping=damping, limits=lim)
        ref = _numpy_step(b.tasks, c, meas, 0.3 * k, r2, damping=damping, limits=lim)
        _assert_same(got, ref)
    if limits == "tight" and damping < 1:  # (μ = 2 asks so little that nothing saturates)
        assert got[1].saturated


def test_prehension_alone_and_a_rank_deficient_plan():
    """Relative rows only (no odometry); then rows that repeat (rank 2 of 3): the rank,
    the infinite condition and the minimum-norm u on the rows that remain, as NumPy's."""
    b, hand, meas, cfg = _setup()
    for rows in ([1, 3, 4], [1, 1, 4]):
        task = RelativeTask("relative", rows, gain=10.0, reference=Sinusoid([0.01, 0.0, 0.0], 1.0, [0.0, 0.0, 0.0]))
        r1, r2 = RunState.start([task], cfg, meas), RunState.start([task], cfg, meas)
        got = step([task], cfg, meas, 0.7, r1, limits=hand.motor_speed_max)
        ref = _numpy_step([task], cfg, meas, 0.7, r2, limits=hand.motor_speed_max)
        _assert_same(got, ref)
        assert isinstance(_Plan.of([task], r1).linear, solver_mod._Linear)
    assert got[1].rank == 2 and not np.isfinite(got[1].condition)


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning")  # the NumPy path's |u|/0
def test_steps_it_cannot_decide_go_to_the_numpy_path(monkeypatch):
    """A NaN reference (the NumPy path names the task), a zero speed limit (NumPy's
    division decides it), a solver option it does not do (basic, adaptive damping): the
    result is the NumPy path's, and the odometry is advanced once."""
    b, hand, meas, cfg = _setup()
    calls = []
    real = solver_mod.solve_stacked
    monkeypatch.setattr(solver_mod, "solve_stacked", lambda *a, **k: calls.append(1) or real(*a, **k))
    r1, r2 = _pair(b, cfg, meas)
    theta = np.clip(meas.theta_a + 0.02, hand.motor_lower, hand.motor_upper)
    c = hand.configuration(theta, policy="clip")
    lim0 = hand.motor_speed_max.copy()
    lim0[1] = 0.0
    got = step(b.tasks, c, meas, 0.1, r1, limits=lim0)
    assert calls == [1]
    _assert_same(got, _numpy_step(b.tasks, c, meas, 0.1, r2, limits=lim0))
    for kw in ({"method": "basic"}, {"damping": "adaptive"}, {"damping": ("error", 0.1)}):
        calls.clear()
        step(b.tasks, c, meas, 0.2, r1, **kw)
        assert calls == [1]
    class NaNReference(Constant):
        def value(self, t):
            return np.array([np.nan])

    ts = r1.tasks["object"]
    ts.reference = NaNReference([0.0])
    r1.cache.clear()
    with pytest.raises(ValueError, match="object"):
        step(b.tasks, c, meas, 0.3, r1)


def test_without_numba_the_numpy_path_runs(monkeypatch):
    b, hand, meas, cfg = _setup()
    monkeypatch.setattr(solver_mod, "_COMPILED", False)
    r1, r2 = _pair(b, cfg, meas)
    got = step(b.tasks, cfg, meas, 0.0, r1, limits=hand.motor_speed_max)
    assert _Plan.of(b.tasks, r1).linear is None
    _assert_same(got, _numpy_step(b.tasks, cfg, meas, 0.0, r2, limits=hand.motor_speed_max), tol=0)


@pytest.mark.parametrize("name", ["hvs-planar", "hand12-ellipse", "finger-tracking"])
def test_visual_finger_and_tracked_orientation_plans_are_not_linear(name):
    """HVS rows, finger rows, an odometry integrating R_po (hand12, 4.2.6): the NumPy path."""
    assert name in EXPERIMENTS
    b, hand, meas, cfg = _setup(name)
    run = RunState.start(b.tasks, cfg, meas)
    step(b.tasks, cfg, meas, 0.0, run, limits=hand.motor_speed_max)
    assert _Plan.of(b.tasks, run).linear is None


def test_a_whole_run_matches_the_numpy_path(monkeypatch, tmp_path):
    """object-tracking, 20 s on the ideal plant from the thesis's start (the regrasp):
    every logged value to 1e-9 of the run with the NumPy path."""
    cfg = load_config("object-tracking")
    cfg["duration"] = 20.0
    run_experiment(cfg, tmp_path / "fast", plots=False, report=False, progress=False)
    monkeypatch.setattr(solver_mod, "_COMPILED", False)
    run_experiment(cfg, tmp_path / "numpy", plots=False, report=False, progress=False)
    a, b = read_log(tmp_path / "fast" / "log.csv"), read_log(tmp_path / "numpy" / "log.csv")
    assert a.columns == b.columns and len(a) == len(b) == 201
    for col in a.columns:
        x, y = a.column(col).astype(float), b.column(col).astype(float)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9, err_msg=col)
