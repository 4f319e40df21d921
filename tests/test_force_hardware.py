"""The hardware plant's force sensing, end to end over real Modbus (the emulator on a pty
RTU link and on loopback TCP): the grip estimate of gCU*, rFR* and gDT* gives back the
force limit of a finger stalled on the object, and the internal-force task receives it.

Oracles: the Robotiq manual's force line (15 N at byte 0, 60 N at 255, straight between,
written here), the ball's geometry (normals from the contact points to the centre) and a
decomposition of the contact forces into edge squeezes plus a rigid wrench solved here as
one square linear system (not the task's projector).
"""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from multifinger.control import Constant
from multifinger.control.force import InternalForceTask
from multifinger.control.tasks import GraspEstimate
from multifinger.experiments.force_setup import grasped_contact
from multifinger.experiments.grasping import close_on_ball
from multifinger.hardware.bytemap import theta_to_bytes
from multifinger.hardware.emulator.contact import contact_at_bytes
from multifinger.hardware.force_model import estimate_force
from multifinger.model.robotiq3f import robotiq3f
from multifinger.planning.shapes import ObjectShape
from multifinger.plants.robotiq import open_plant

pytestmark = pytest.mark.timeout(60)

FAST = dict(activation_time=0.05)
CENTER, RADIUS, SCISSOR = np.array([0.0, -0.01, 0.10]), 0.0362, -0.152  # the 4.2.3 ball


def manual_limit(byte: float) -> float:
    """The manual's force setting: 15 N at 0x00, 60 N at 0xFF, straight between."""
    return 15.0 + 45.0 * byte / 255.0


def read_until_stalled(plant, fingers, timeout: float = 10.0):
    """Plant readings until the given fingers report gDT = 2 (stopped by a contact while
    closing) twice in a row; bounded by ``timeout`` s."""
    t_end = time.monotonic() + timeout
    seen = 0
    while time.monotonic() < t_end:
        m = plant.read()
        if all(m.forces.status[k] == 2 for k in fingers):
            seen += 1
            if seen == 2:
                return m
        else:
            seen = 0
    raise AssertionError(f"fingers {fingers} never stalled: gDT {m.forces.status}")


@pytest.mark.parametrize("transport", ["rtu", "tcp"])
def test_estimate_gives_the_emulators_force_limit_back(transport):
    force = (40, 200, 0)
    with open_plant("emulator", h=0.02, transport=transport, watchdog=None,
                    object=contact_at_bytes([120, 100, None]), **FAST) as plant:
        plant.driver.goto_bytes([200, 200, 60, 137], [255] * 4, force=[*force, 0])
        m = read_until_stalled(plant, [0, 1])
        f = m.forces
        assert f.source == "current" and f.vectors is None
        # A and B stalled on the object: at the limits their bytes set (manual)
        assert f.normal[0] == pytest.approx(manual_limit(force[0]), abs=1e-9)
        assert f.normal[1] == pytest.approx(manual_limit(force[1]), abs=1e-9)
        assert np.allclose(f.limit, [manual_limit(b) for b in force])
        # and the currents alone say the same (the emulator's gCU* is the current model's)
        counts = np.asarray(m.truth["current_mA"][:2]) / 10.0
        assert np.allclose(estimate_force(counts, force[:2]), f.normal[:2], atol=0.5)
        # C reached its request without touching anything: no grip
        deadline = time.monotonic() + 10.0
        while f.status[2] != 3 and time.monotonic() < deadline:
            f = plant.read().forces
        assert f.status[2] == 3 and f.normal[2] == 0.0


def _edge_and_wrench_split(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Edge tensions t (3,) of f = E t + A_P w: three edge squeezes between the contacts
    plus forces of a rigid wrench w (6,), one 9 × 9 solve."""
    cols = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        d = (r[j] - r[i]) / np.linalg.norm(r[j] - r[i])
        e = np.zeros(9)
        e[3 * i:3 * i + 3], e[3 * j:3 * j + 3] = d, -d
        cols.append(e)
    A = np.zeros((9, 6))
    for k, rk in enumerate(r):
        A[3 * k:3 * k + 3, :3] = np.eye(3)
        A[3 * k:3 * k + 3, 3:] = -np.array([[0, -rk[2], rk[1]], [rk[2], 0, -rk[0]],
                                            [-rk[1], rk[0], 0]])
    return np.linalg.solve(np.column_stack([*cols, A]), f)[:3]


def test_internal_force_task_receives_the_stalled_fingers_grip():
    hand = robotiq3f()
    theta0, grasp = close_on_ball(hand, CENTER, RADIUS, SCISSOR)
    contact = grasped_contact(hand, grasp, ObjectShape("sphere", radius=RADIUS))
    force = (76, 5, 5)  # ≈ the 28 / 16 / 16 N the task asks for at g = 20 N
    with open_plant("emulator", h=0.02, theta_a0=theta0, watchdog=None, object=contact,
                    **FAST) as plant:
        beyond = theta_to_bytes(theta0)
        beyond[:3] += 15  # ask every finger to close on through the ball
        plant.driver.goto_bytes(beyond.tolist(), [60] * 4, force=[*force, 0])
        m = read_until_stalled(plant, [0, 1, 2])
    F = np.array([manual_limit(b) for b in force])
    assert np.allclose(m.forces.normal, F, atol=1e-9)
    task = InternalForceTask("force", GraspEstimate(grasp), grip=Constant([20.0]))
    cfg = hand.configuration(m.theta_a)
    state = task.state(cfg, m, task.start(cfg, m).memory)
    # oracle: each grip along the ball's inward normal at its contact, split by hand
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    t = _edge_and_wrench_split(r, (F[:, None] * n).reshape(-1))
    assert np.all(t > 0)  # a squeeze
    assert np.allclose(state, t, atol=1e-9)


def test_force_experiment_runs_on_the_emulator_with_the_current_estimate(tmp_path):
    # `multifinger run object-tracking-force --plant emulator`, short: the task starts on the
    # grip the emulator's registers report, and keeps receiving it
    from multifinger.experiments.runner import run_experiment

    res = run_experiment("object-tracking-force", tmp_path, overrides=["duration=1.0"],
                         plant="emulator", plots=False, progress=False)
    assert res.completed
    with open(tmp_path / "log.csv") as fh:
        log = list(csv.DictReader(fh))
    assert len(log) >= 5
    assert all(r["force_valid"] in ("1", "1.0", "True") for r in log)
    xi = np.array([[float(r[f"force_xi_{i}"]) for i in range(3)] for r in log])
    assert np.all(np.isfinite(xi)) and np.any(xi != 0.0)


def test_hardware_options_only_for_force_experiments_and_one_byte():
    from multifinger.errors import ConfigError
    from multifinger.experiments.force_setup import hardware_options

    force_task = {"type": "internal-force", "name": "force"}
    assert hardware_options({"tasks": [{"type": "object"}], "plant": {"force": 170}},
                            None, None, None, "emulator") == {}
    assert hardware_options({"tasks": [force_task], "plant": {"force": [90, 90, 90]}},
                            None, None, None, "robotiq") == {"force": 90}
    with pytest.raises(ConfigError, match="one force byte"):
        hardware_options({"tasks": [force_task], "plant": {"force": [90, 100, 90]}},
                         None, None, None, "robotiq")


# --------------------------------------------------------------------------- grip-force mode
def manual_byte(newtons: float) -> int:
    """The smallest force byte whose manual limit reaches ``newtons`` (15..60 N)."""
    return int(np.ceil((newtons - 15.0) * 255.0 / 45.0 - 1e-9))


RESOLUTION = 45.0 / 255.0  # N per force byte (the manual's ≈ 0.175)


@pytest.mark.parametrize("transport", ["tcp", "rtu"])
def test_grip_mode_writes_the_inverse_bytes_and_the_stalled_grips_follow(transport):
    # the thesis ball grasp, each finger's grip reference set by its own force byte
    # (individual control, rICF = 1), with a step at t = 0.3 s; the fingers hold still
    # (u = 0), so the grip comes from the force bytes and the press past contact alone
    hand = robotiq3f()
    theta0, grasp = close_on_ball(hand, CENTER, RADIUS, SCISSOR)
    contact = grasped_contact(hand, grasp, ObjectShape("sphere", radius=RADIUS))
    refs = {"before": np.array([28.35, 15.83, 41.2]), "after": np.array([22.0, 33.3, 17.05])}

    def grip(t: float) -> np.ndarray:
        return refs["before"] if t < 0.3 else refs["after"]

    with open_plant("emulator", h=0.05, theta_a0=theta0, watchdog=None, object=contact,
                    grip=grip, transport=transport, **FAST) as plant:
        seen = {"before": 0, "after": 0}
        t0 = None
        t_end = time.monotonic() + 8.0
        while time.monotonic() < t_end and min(seen.values()) < 3:
            m = plant.read()
            t0 = m.t if t0 is None else t0
            held = tuple(plant.emulator.model.cmd.force[:3])  # the bytes the gripper holds
            if all(s == 2 for s in m.forces.status):  # every finger stalled on the ball
                key = next((k for k, F in refs.items()
                            if held == tuple(manual_byte(x) for x in F)), None)
                assert key is not None, held
                # the gripper's own estimate: the limit, at most one byte above the reference
                dF = m.forces.normal - refs[key]
                assert np.all(dF >= -1e-9) and np.all(dF < RESOLUTION), (key, m.forces.normal)
                seen[key] += 1
            plant.command(np.zeros(4))
            # what arrived over Modbus: the manual's inverse of this reading's reference
            written = tuple(plant.emulator.model.cmd.force[:3])
            assert written == tuple(manual_byte(x) for x in grip(m.t - t0))
        assert min(seen.values()) >= 3, seen


def test_force_experiment_on_the_emulator_runs_in_the_grip_mode(tmp_path):
    # the factory's choice: an internal-force task on the emulator → the grip-force mode;
    # the logged force bytes are the manual's inverse of per-finger normal forces whose mean
    # is the config's grip reference (20 N), B and C alike on the symmetric ball grasp
    from multifinger.experiments.runner import run_experiment

    res = run_experiment("object-tracking-force", tmp_path, overrides=["duration=0.5"],
                         plant="emulator", plots=False, progress=False)
    assert res.completed
    with open(tmp_path / "log.csv") as fh:
        log = list(csv.DictReader(fh))
    held = {tuple(int(float(r[f"truth_rFR_{k}"])) for k in "ABC") for r in log}
    assert len(held) == 1
    (b,) = held
    lim = np.array([manual_limit(x) for x in b])
    assert b[1] == b[2]
    # bytes one below would not reach the reference: the mean of the limits is 20 N
    # to within one byte per finger
    assert np.mean(lim) >= 20.0 - 1e-9 and np.mean(lim) < 20.0 + RESOLUTION
    assert np.mean([manual_limit(x - 1) for x in b]) < 20.0


def test_force_experiment_holding_the_ball_keeps_the_grip_on_the_emulator(tmp_path):
    # the object held still (reference amplitude 0): after the settle every finger stays
    # stalled at its force byte's limit, and the task's state is those limits along the
    # ball's normals, split into edge squeezes here (not the task's projector)
    from multifinger.experiments.runner import run_experiment

    res = run_experiment("object-tracking-force", tmp_path, plant="emulator", plots=False,
                         progress=False, overrides=["duration=3.0", "tasks.object.reference.a=[0.0]",
                                                    "tasks.force.settle=1.0"])
    assert res.completed
    with open(tmp_path / "log.csv") as fh:
        log = [r for r in csv.DictReader(fh) if float(r["t"]) >= 1.0]
    assert len(log) >= 10
    _, grasp = close_on_ball(robotiq3f(), CENTER, RADIUS, SCISSOR)
    r = grasp.r_ko @ grasp.R_po.T
    n = -r / np.linalg.norm(r, axis=1)[:, None]
    for row in log:
        F = np.array([manual_limit(float(row[f"truth_rFR_{k}"])) for k in "ABC"])
        xi = np.array([float(row[f"force_xi_{i}"]) for i in range(3)])
        xid = np.array([float(row[f"force_xid_{i}"]) for i in range(3)])
        assert np.allclose(xi, _edge_and_wrench_split(r, (F[:, None] * n).reshape(-1)), atol=1e-6)
        assert np.all(np.abs(xi - xid) < 2.0)  # the issue's ±2 N
