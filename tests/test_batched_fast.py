"""The numba backend of the batched kinematic plant (extra ``[fast]``) against its oracle,
the NumPy backend: the same balls moved to 1e-12 per hold, the same closed loop to 1e-9."""

import numpy as np
import pytest

from multifinger.control.batch import run_batch
from multifinger.experiments.runner import build_experiment, load_config
from multifinger.plants.kinematic_batch import BatchKinematicPlant, fast_available
from multifinger.study import perturb
from multifinger.study import trials as T

pytestmark = pytest.mark.skipif(not fast_available(), reason="numba not installed (extra [fast])")


def _plants(name: str, n: int, duration: float = 2.0, backends=("numpy", "numba")):
    cfg = load_config(name)
    cfg["duration"] = duration
    built = build_experiment(cfg)
    dists = perturb.distributions()
    trials = [T.draw_trial(built, cfg, dists, 5, i) for i in range(n)]
    plants = []
    for backend in backends:
        p = T.batch_plant(built, trials)
        p.backend = backend
        plants.append(p)
    return cfg, built, plants


@pytest.mark.parametrize("name,backend", [("object-tracking", "numba"), ("hand12-ellipse", "numba"),
                                          ("object-tracking", "numba-parallel")])
def test_numba_moves_the_balls_as_numpy(name, backend):
    """Random motor steps (some trials still): p_o and R_po after every hold agree."""
    _, built, (a, b) = _plants(name, 7, backends=("numpy", backend))
    assert isinstance(a, BatchKinematicPlant) and a.obj is not None and b.obj is not None
    rng = np.random.default_rng(3)
    for _ in range(15):
        u = rng.normal(0.0, 0.5, (a.N, a.hand.n_m)) * (rng.random((a.N, 1)) < 0.8)
        a.command(u)
        b.command(u)
        assert b.backend_used == "numba" and a.backend_used == "numpy"  # point contacts
        np.testing.assert_allclose(b.obj.p_o, a.obj.p_o, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.obj.grasp.R_po, a.obj.grasp.R_po, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.theta, a.theta)
    R = b.obj.grasp.R_po  # still rotations, and they did turn
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert np.abs(R - np.eye(3)).max() > 1e-3


def test_numba_closed_loop_equals_numpy():
    cfg, built, (a, b) = _plants("object-tracking", 5, duration=3.0)
    opts = T.solver_options(cfg)
    ra = run_batch(a, built.tasks, built.duration, **opts)
    rb = run_batch(b, built.tasks, built.duration, **opts)
    np.testing.assert_array_equal(rb.steps, ra.steps)
    for key in ("u", "theta_a", "object_xi", "truth_ball_y"):
        np.testing.assert_allclose(rb.records[key], ra.records[key], rtol=1e-9, atol=1e-9, err_msg=key)
