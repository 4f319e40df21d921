"""The single step's fast paths against the slow formulas they replace: the direct solve
(LU / Cholesky) against the SVD pseudo-inverse, the cached stacking plan against the tasks'
own hooks, the fused reference evaluations against the references' methods."""

import numpy as np
import pytest

from multifinger.control import Constant, Ellipse, Sinusoid, build, solve_stacked
from multifinger.control.solver import FAST_COND_MAX, Stacked
from multifinger.control.state import RunState
from multifinger.experiments.runner import build_experiment, load_config, make_plant


def _stacked(J, b):
    return Stacked(J, b * 0, b * 0, b, [str(i) for i in range(len(b))], {}, {}, {})


def _with_cond(rng, m, n, cond):
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    s = np.geomspace(1.0, 1.0 / cond, m) * rng.uniform(0.5, 3.0)
    return U @ np.diag(s) @ V[:m]


@pytest.mark.parametrize("m,n", [(4, 4), (3, 4), (2, 5), (1, 4)])
@pytest.mark.parametrize("cond", [1.0, 30.0, 0.9 * FAST_COND_MAX, 10 * FAST_COND_MAX, 1e7])
def test_solution_is_the_pseudo_inverse_on_either_path(m, n, cond):
    """u = J^† b (numpy's pinv, from its own SVD) to 1e-12 relative, whether the step is
    solved directly (cond ≤ FAST_COND_MAX) or by the SVD; σ, rank and cond as numpy's."""
    rng = np.random.default_rng(int(cond) + 10 * m + n)
    for _ in range(20):
        J = _with_cond(rng, m, n, cond)
        b = rng.normal(size=m)
        sol = solve_stacked(_stacked(J, b))
        u = np.linalg.pinv(J, rcond=1e-12) @ b
        tol = 1e-12 if cond <= FAST_COND_MAX else 4e-15 * cond  # pinv itself: ≈ cond · ε
        np.testing.assert_allclose(sol.u, u, rtol=0, atol=tol * max(1.0, np.abs(u).max()))
        s = np.linalg.svd(J, compute_uv=False)
        np.testing.assert_allclose(sol.singular_values, s, rtol=1e-13, atol=0)
        assert sol.rank == m
        assert sol.condition == pytest.approx(s[0] / s[-1], rel=1e-10)


def test_rank_deficient_and_damped_steps_keep_the_svd_formulas():
    rng = np.random.default_rng(4)
    J = rng.normal(size=(3, 4))
    J[2] = J[0] + J[1]  # rank 2
    b = rng.normal(size=3)
    sol = solve_stacked(_stacked(J, b))
    assert sol.rank == 2 and sol.condition == float("inf")
    np.testing.assert_allclose(sol.u, np.linalg.pinv(J, rcond=1e-9) @ b, atol=1e-12)
    mu = 0.3
    d = solve_stacked(_stacked(J, b), damping=mu).u
    np.testing.assert_allclose(d, J.T @ np.linalg.solve(J @ J.T + mu**2 * np.eye(3), b), atol=1e-12)


@pytest.mark.parametrize("name,ref", [
    ("object", Constant([0.1])), ("object", Sinusoid([0.5], 2.0, [0.1], phase=0.3)),
    ("relative", Constant([0.1, -0.2, 0.03])),
    ("relative", Sinusoid([0.5, 1.0, 0.2], [2.0, 0.5, 1.0], [0.1, 0.0, 0.0])),
    ("relative", Ellipse([0.0, 0.1, 0.0], [0.02, 0.0, 0.01], [0.0, 0.03, 0.0], 1.5))])
def test_plan_reads_references_as_their_methods(name, ref):
    """A task's rows of ξ_d and ξ̇_d in the stack are its reference's value and rate."""
    b = build_experiment(load_config("object-tracking"))
    plant = make_plant(b)
    meas = plant.read()
    cfg = b.hand.configuration(meas.theta_a, policy="clip")
    state = RunState.start(b.tasks, cfg, meas, references={name: ref})
    for t in (0.0, 0.37, 12.9):
        st = build(b.tasks, cfg, meas, t, state)
        np.testing.assert_allclose(st.targets[name], ref.value(t), rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(st.feedforward[st.slices[name]], ref.rate(t), rtol=1e-15,
                                   atol=1e-15)


def test_plan_equals_the_tasks_own_hooks():
    """J_s, ξ, ξ_d, ξ̃, ξ̇_d and ξ̇_d + Λξ̃ (full, non-diagonal Λ included) of build() against
    the task hooks called one by one, over a few steps of a moving hand."""
    b = build_experiment(load_config("object-tracking"))
    plant = make_plant(b)
    meas = plant.read()
    cfg = b.hand.configuration(meas.theta_a, policy="clip")
    obj, rel = b.tasks
    rel.gain = np.array([[10.0, 2.0, 0.0], [2.0, 9.0, 1.0], [0.0, 1.0, 8.0]])  # SPD, not diagonal
    state = RunState.start(b.tasks, cfg, meas)
    oracle = RunState.start(b.tasks, cfg, meas)  # its own odometry, advanced by the hooks
    rng = np.random.default_rng(0)
    for k in range(5):
        t = 0.1 * k
        st = build(b.tasks, cfg, meas, t, state)
        for task in b.tasks:
            ts = oracle.of(task)
            sl = st.slices[task.name]
            J = task.jacobian(cfg, meas, ts.memory)
            xi = task.state(cfg, meas, ts.memory)
            xd, f = task.target(t, ts.reference), task.feedforward(t, ts.reference)
            np.testing.assert_array_equal(st.J_s[sl], J)
            np.testing.assert_array_equal(st.states[task.name], xi)
            np.testing.assert_allclose(st.targets[task.name], xd, rtol=1e-15)
            np.testing.assert_allclose(st.error[sl], xd - xi, rtol=1e-15, atol=1e-18)
            np.testing.assert_allclose(st.rhs[sl], f + ts.gain @ (xd - xi), rtol=1e-14, atol=1e-15)
        plant.command(rng.normal(0.0, 0.2, b.hand.n_m))
        meas = plant.read()
        cfg = b.hand.configuration(meas.theta_a, policy="clip")
