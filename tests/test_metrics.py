"""Metrics and thesis checks on synthetic logs whose answers are computed by hand."""

import numpy as np
import pytest

from multifinger.control.tasks import FingerTask, RelativeTask
from multifinger.experiments.metrics import _convergence, compute_metrics, evaluate_checks


class FakeLog:
    def __init__(self, cols):
        self.cols = cols
        n = len(cols["t"])
        self.rows = [{k: v[i] for k, v in cols.items()} for i in range(n)]

    def column(self, name):
        return np.asarray(self.cols[name], dtype=float)


class FakeBuilt:
    def __init__(self, tasks, n_m=2):
        self.tasks = tasks
        self.hand = type("H", (), {"n_m": n_m})()


def test_convergence_time_by_hand():
    t = np.arange(10) * 0.1
    e = np.array([5, 4, 3.5, 2, 1, 2.5, 1, 0.5, 0.2, 0.1])
    # last sample above tol=2 is index 5 (2.5): converged from t[6] = 0.6 s
    assert _convergence(t, e, 2.0) == pytest.approx(0.6)
    assert _convergence(t, e, 10.0) == 0.0
    assert _convergence(t, np.r_[e[:-1], 3.0], 2.0) is None  # outside tol at the end: never


def _log(err_m, u, t=None):
    n = len(err_m)
    t = np.arange(n) * 0.1 if t is None else t
    return FakeLog({"t": t, "f_err_0": err_m, "f_xi_0": np.zeros(n), "f_xid_0": err_m,
                    "u_0": u, "u_1": -2 * np.asarray(u), "saturated": np.r_[np.ones(2), np.zeros(n - 2)],
                    "rank": np.full(n, 2), "cond": np.linspace(1, 3, n)})


def test_metrics_values_by_hand():
    err = np.array([0.010, 0.006, 0.004, 0.002, 0.0015, -0.001, 0.0005, -0.0002])  # m
    u = np.array([5.0, 1.0, -0.5, 0.25, 0.1, 0.0, 0.0, 0.0])
    task = FingerTask("f", ["1.y"], gain=1.0)
    cfg = {"tasks": [{"name": "f", "tol": 2.0, "settle": 0.35}]}
    m = compute_metrics(_log(err, u), FakeBuilt([task]), cfg)
    f = m["tasks"]["f"]
    assert f["config_unit"] == "mm" and f["err_unit"] == "m"
    assert f["initial_error"] == pytest.approx(10.0)  # mm
    assert f["convergence_time"] == pytest.approx(0.3)  # first sample inside 2 mm for good
    assert f["max_err_after_convergence"] == pytest.approx(0.002)
    after = err[3:]
    assert f["rms_err_after_convergence"] == pytest.approx(np.sqrt(np.mean(after**2)))
    assert f["max_err_after_settle"] == pytest.approx(0.0015)  # t ≥ 0.35: samples 4..7
    assert m["u"]["max_abs"] == pytest.approx([5.0, 10.0])
    assert m["u"]["max_abs_all_after_first"] == pytest.approx(2.0)
    assert m["u"]["saturation_count"] == 2
    assert m["rank_min"] == 2 and m["cond_max"] == pytest.approx(3.0)


def test_angle_rows_are_not_scaled_like_lengths():
    task = FingerTask("f", ["1.phi3"], gain=1.0)
    err = np.array([0.2, 0.1, 0.01, 0.0])  # rad
    m = compute_metrics(_log(err, np.zeros(4)), FakeBuilt([task]), {"tasks": [{"name": "f", "tol": 0.05}]})
    assert m["tasks"]["f"]["initial_error"] == pytest.approx(0.2)
    assert m["tasks"]["f"]["config_unit"] == "rad"


def test_checks_operators_never_and_empty_convergence():
    metrics = {"tasks": {"r": {"convergence_time": 0.0, "initial_error": 0.5, "tol": 1.0},
                         "o": {"convergence_time": 2.0, "initial_error": 9.0, "tol": 1.0,
                               "max_err_after_settle": 0.004},
                         "n": {"convergence_time": None, "initial_error": 9.0, "tol": 1.0}}}
    checks = [
        {"metric": "o.convergence_time", "op": "<=", "value": 2.0},
        {"metric": "o.convergence_time", "op": "<", "value": 2.0},
        {"metric": "o.max_err_after_settle", "op": "<", "value": 0.003, "scale": 1000, "unit": "mm"},
        {"metric": "n.convergence_time", "op": "<", "value": 5.0},
        {"metric": "r.convergence_time", "op": "<", "value": 5.0},
        {"metric": "missing.thing", "op": "<", "value": 1.0},
    ]
    out = evaluate_checks(checks, metrics)
    assert [c["pass"] for c in out] == [True, False, False, False, False, False]
    assert out[2]["ours"] == "4 mm"
    assert out[3]["ours"] == "no value"  # no reason recorded: compute_metrics records one
    assert out[4]["ours"].startswith("n/a")
    assert out[5]["ours"] == "no such metric"
    with pytest.raises(ValueError, match="op"):
        evaluate_checks([{"metric": "o.tol", "op": "~", "value": 1}], metrics)


def test_relative_task_rows_in_mm():
    task = RelativeTask("r", [1], gain=1.0)
    err = np.array([0.003, 0.0001, 0.0])
    m = compute_metrics(_log(err, np.zeros(3)).__class__({
        "t": np.arange(3) * 0.1, "r_err_0": err, "r_xi_0": np.zeros(3), "r_xid_0": err,
        "u_0": np.zeros(3), "u_1": np.zeros(3), "saturated": np.zeros(3), "rank": np.ones(3),
        "cond": np.ones(3)}), FakeBuilt([task]), {"tasks": [{"name": "r", "tol": 1.0}]})
    assert m["tasks"]["r"]["initial_error"] == pytest.approx(3.0)
    assert m["tasks"]["r"]["convergence_time"] == pytest.approx(0.1)


# ------------------------------------------------------------------ bands, margins, windows
BAND = {"metric": "o.convergence_time", "approx": 3.2, "rel": 0.25, "unit": "s"}  # [2.4, 4.0] s


def _conv(tc):
    return {"tasks": {"o": {"convergence_time": tc, "initial_error": 9.0, "tol": 1.0}}}


@pytest.mark.parametrize("tc, ok, margin", [
    (3.2, True, 0.8),      # the middle: 0.8 s to either edge
    (2.5, True, 0.1),      # 0.1 s above the lower edge 3.2 − 0.8
    (3.9, True, 0.1),      # 0.1 s below the upper edge 3.2 + 0.8
    (0.8, False, -1.6),    # too fast: 1.6 s below the band
    (4.5, False, -0.5),    # too slow: 0.5 s above it
])
def test_band_fails_on_both_sides_with_its_signed_margin(tc, ok, margin):
    (c,) = evaluate_checks([BAND], _conv(tc))
    assert c["pass"] is ok
    assert c["margin"] == pytest.approx(margin)
    assert c["band"] == pytest.approx([2.4, 4.0])
    assert c["op"] == "band"


def test_band_abs_and_explicit_edges_and_scale():
    m = {"r": {"reference_start": [-67.9, 31.1, 0.0]}}
    c_abs, c_edges, c_scaled = evaluate_checks([
        {"metric": "r.reference_start.2", "approx": -1.9, "abs": 3.0, "unit": "mm"},  # [-4.9, 1.1]
        {"metric": "r.reference_start.0", "band": [-70.0, -60.0]},
        {"metric": "r.reference_start.1", "approx": 0.030, "rel": 0.1, "scale": 1000, "unit": "mm"},
    ], m)
    assert c_abs["pass"] and c_abs["margin"] == pytest.approx(1.1)
    assert c_edges["pass"] and c_edges["margin"] == pytest.approx(2.1)
    # 31.1 m against [0.027, 0.033] m: far outside; the margin in the display unit (mm)
    assert not c_scaled["pass"] and c_scaled["margin"] == pytest.approx((0.033 - 31.1) * 1000)


@pytest.mark.parametrize("op, value, v, ok, margin", [
    ("<", 3.0, 2.0, True, 1.0), ("<", 3.0, 3.0, False, 0.0), ("<=", 3.0, 3.0, True, 0.0),
    ("<=", 3.0, 3.5, False, -0.5), (">", 1.0, 1.5, True, 0.5), (">=", 1.0, 0.25, False, -0.75),
])
def test_bound_margin_is_the_signed_distance_to_the_bound(op, value, v, ok, margin):
    (c,) = evaluate_checks([{"metric": "x", "op": op, "value": value}], {"x": v})
    assert c["pass"] is ok
    assert c["margin"] == pytest.approx(margin)


def test_equality_on_a_flag_and_plants_filter():
    checks = [{"metric": "grasp.held", "op": "==", "value": True, "plants": ["mujoco"]},
              {"metric": "u.max", "op": "<", "value": 1.0}]
    held = evaluate_checks(checks, {"plant": "mujoco", "grasp": {"held": True}, "u": {"max": 0.5}})
    lost = evaluate_checks(checks, {"plant": "mujoco", "grasp": {"held": False}, "u": {"max": 0.5}})
    kin = evaluate_checks(checks, {"plant": "kinematic", "u": {"max": 0.5}})
    assert [c["pass"] for c in held] == [True, True]
    assert held[0]["ours"] == "true" and held[0]["margin"] is None
    assert [c["pass"] for c in lost] == [False, True]
    assert [c["metric"] for c in kin] == ["u.max"]  # no physics, no grasp.held to score


def test_empty_windows_and_never_converged_say_so():
    err = np.array([0.010, 0.006, 0.004, 0.003])  # m: never inside 2 mm
    task = FingerTask("f", ["1.y"], gain=1.0)
    cfg = {"tasks": [{"name": "f", "tol": 2.0, "settle": 5.0}], "u_settle": 9.0}  # past the end
    m = compute_metrics(_log(err, np.zeros(4)), FakeBuilt([task]), cfg)
    assert m["tasks"]["f"]["max_err_after_settle"] is None
    out = evaluate_checks([
        {"metric": "f.max_err_after_settle", "op": "<", "value": 1.0},
        {"metric": "f.convergence_time", "op": "<", "value": 1.0},
        {"metric": "f.max_err_after_convergence", "op": "<", "value": 1.0},
        {"metric": "u.max_abs_all_after_settle", "op": "<", "value": 1.0},
    ], m)
    assert [c["pass"] for c in out] == [False] * 4
    assert out[0]["ours"] == "window empty (no samples at t ≥ 5 s)"
    assert out[1]["ours"].startswith("never converged")
    assert out[2]["ours"] == "window empty (never converged)"
    assert out[3]["ours"] == "window empty (no samples at t ≥ 9 s)"
    assert all(c["margin"] is None for c in out)


class _Cam:
    """A pinhole on the palm's z axis looking down it (camera frame = palm frame + 0.5 m)."""

    def __init__(self, f=500.0, cx=320.0, cy=240.0):
        from multifinger.camera import Camera

        self.cam = Camera(fx=f, fy=f, cx=cx, cy=cy, R_cp=np.eye(3), r_cp=np.array([0.0, 0.0, 0.5]))


def test_true_errors_of_object_and_visual_tasks_from_the_balls_truth():
    """Object task: the true error is the reference minus the true ball; IBVS area: minus the
    exact image area of the true ball, here on the optical axis where it is a circle of
    radius f·r/√(z² − r²) (closed form, not the camera's ellipse code)."""
    from multifinger.control.tasks import GraspEstimate, ImageVisualTask, ObjectTask
    from multifinger.grasp import Grasp

    est = GraspEstimate(Grasp(np.array([[0, -0.03, 0], [0.03, 0.01, 0], [-0.03, 0.01, 0]])))
    cam = _Cam().cam
    obj = ObjectTask("o", est, rows=[2], gain=1.0)
    area = ImageVisualTask("a", est, cam, rows=[2], gain=1.0, z0=0.5)
    n = 4
    t = np.arange(n) * 0.1
    z_true = np.array([0.0, 0.01, 0.02, 0.02])  # palm z: depth z_c = 0.5 + z
    z_ref = np.full(n, 0.02)
    r, f = 0.03, 500.0
    a_true = np.pi * f**2 * r**2 / ((0.5 + z_true) ** 2 - r**2)
    a_ref = np.full(n, a_true[-1])
    cols = {"t": t, "o_err_0": z_ref - z_true + 1e-4, "o_xi_0": z_true - 1e-4, "o_xid_0": z_ref,
            "a_err_0": np.zeros(n), "a_xi_0": a_ref, "a_xid_0": a_ref, "a_valid": np.ones(n),
            "u_0": np.zeros(n), "u_1": np.zeros(n), "saturated": np.zeros(n), "rank": np.ones(n),
            "cond": np.ones(n), "truth_ball_x": np.zeros(n), "truth_ball_y": np.zeros(n),
            "truth_ball_z": z_true}
    built = FakeBuilt([obj, area])
    built.camera, built.ball = cam, {"radius": r}
    m = compute_metrics(FakeLog(cols), built, {"tasks": [{"name": "o", "tol": 0.5, "settle": 0.15},
                                                         {"name": "a", "tol": 1.0, "settle": 0.15}]})
    to, ta = m["tasks"]["o"]["truth"], m["tasks"]["a"]["truth"]
    assert to["initial_error"] == pytest.approx(20.0)  # mm
    assert to["convergence_time"] == pytest.approx(0.2)  # |20 − 20| mm from t = 0.2 s on
    assert to["max_err_after_settle"] == pytest.approx(0.0, abs=1e-15)
    assert m["tasks"]["o"]["max_err_after_settle"] == pytest.approx(1e-4)  # the controller's own
    assert ta["initial_error"] == pytest.approx(abs(a_true[-1] - a_true[0]), rel=1e-9)
    assert ta["max_err_after_settle"] == pytest.approx(0.0, abs=1e-6 * a_true[0])


def test_reference_start_state_end_and_rows_in_config_units_by_hand():
    """ξ_rd as the relative task's first reference (mm), the last state, and the error per
    row after the settle time (SI) — what the ξ_rd bands and the p23.x offset bound read."""
    task = RelativeTask("r", [1, 3], gain=1.0)
    t = np.arange(4) * 0.1
    xid = np.array([[-0.0679, 0.0311]] * 4)
    xi = np.array([[-0.1, 0.02], [-0.07, 0.03], [-0.068, 0.0281], [-0.0679, 0.0301]])
    cols = {"t": t, "u_0": np.zeros(4), "u_1": np.zeros(4), "saturated": np.zeros(4),
            "rank": np.ones(4), "cond": np.ones(4)}
    for i in range(2):
        cols[f"r_xid_{i}"], cols[f"r_xi_{i}"], cols[f"r_err_{i}"] = xid[:, i], xi[:, i], xid[:, i] - xi[:, i]
    m = compute_metrics(FakeLog(cols), FakeBuilt([task]), {"tasks": [{"name": "r", "tol": 1.0, "settle": 0.15}]})
    r = m["tasks"]["r"]
    assert r["reference_start"] == pytest.approx([-67.9, 31.1])
    assert r["state_end"] == pytest.approx([-67.9, 30.1])
    assert r["max_err_after_settle_rows"] == pytest.approx([0.0001, 0.003])  # t = 0.2, 0.3 s
    band, offset = evaluate_checks([
        {"metric": "r.reference_start.1", "approx": 30.4, "rel": 0.25},  # [22.8, 38.0] mm
        {"metric": "r.max_err_after_settle_rows.1", "op": "<=", "value": 0.00375, "scale": 1000}], m)
    assert band["pass"] and band["margin"] == pytest.approx(38.0 - 31.1)  # the nearer edge
    assert offset["pass"] and offset["margin"] == pytest.approx(0.75)


def test_a_deviation_is_declared_only_on_its_plants():
    """deviation_plants scopes a known failure: on another plant the row carries no deviation
    (so a passing row there is not a stale declaration)."""
    from multifinger.errors import ConfigError
    from multifinger.experiments.config import validate_check
    from multifinger.experiments.metrics import evaluate_checks

    c = validate_check({"metric": "e", "op": "<=", "value": 1.0, "deviation": "why",
                        "deviation_plants": ["mujoco"]}, "checks[0]")
    on_mj = evaluate_checks([c], {"e": 2.0, "plant": "mujoco"})[0]
    on_kin = evaluate_checks([c], {"e": 0.5, "plant": "kinematic"})[0]
    assert on_mj["deviation"] == "why" and not on_mj["pass"]
    assert "deviation" not in on_kin and on_kin["pass"]
    with pytest.raises(ConfigError, match="deviation_plants"):
        validate_check({"metric": "e", "op": "<=", "value": 1.0, "deviation_plants": ["moon"]},
                       "checks[0]")
