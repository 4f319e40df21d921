"""The thesis author's recorded finger-tracking run on the real Robotiq 3F, decoded.

Source: ``exp_04_09_2015_A20_T3_K10and30.mat`` from the author's public repository
teteuZ/GripperKinematicControl (copy in ``experiments/recordings/``, see its README).  The author's
loop (``indep_finger_control.m``) reads the position bytes, converts them with
``byte2o.m``, computes u = J⁻¹(K e + ξ̇_d), integrates θ + h·u into the position request
(``o2byte.m``, bytes 6..255) and sets the speed byte from |u| (``os2byte.m``), with h the
duration of the previous iteration (``h = toc``).  It logs ``joint_ctrl_vec`` = θ + h·u
(the request, rad) and ``dstate_vec`` = u (rad/s), so the measured θ and every byte the
gripper saw can be recovered exactly: θ_k = joint_ctrl_k − h_k u_k falls on the byte grid.

The time stamps hold one backwards step ("clock glitch"): ``time_vec`` steps back by
0.158 s at sample 1114, whose measured angles put it on the byte grid only with
h = 0.1033 s (not the stamp difference).  From sample 1114 on, the samples continue a
trajectory consistent with their own stamps, not with the samples before: sample 1114
(t = 121.579 s) lies between samples 1111 and 1112 by time *and* by position, although
the motors were then running the other way at 45 bytes/s, which no motor can undo in one
0.1 s period.  The data are therefore two stretches of the same periodic tracking, spliced
at sample 1114 — as a MATLAB workspace that was not cleared between two runs keeps the
tail of the longer one.  :attr:`Recording.splices` names where each stretch starts;
compare by time stamp, not by index.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..hardware.actuator import ActuatorParams, Motor
from ..model.robotiq3f import ByteMap
from .recording import find_recording

RECORDING_FILE = "exp_04_09_2015_A20_T3_K10and30.mat"
SOURCE = ("teteuZ/GripperKinematicControl, exp_04_09_2015_A20_T3_K10and30.mat "
          "(the thesis author's recorded hardware run)")

_DEG = math.pi / 180.0
#: the recording's byte maps: the author's byte2o.m / o2byte.m (0.4° and −0.13° per byte)
AUTHOR_FINGER_POSITION = ByteMap(0.4 * _DEG, -2.4 * _DEG)
AUTHOR_SCISSOR_POSITION = ByteMap(-0.13 * _DEG, 17.82 * _DEG)
AUTHOR_POSITION_MIN_BYTE = 6  #: o2byte.m clamps position requests to 6..255
#: os2byte.m: speed byte = round(gain·|u| + offset), clamped to 0..255 (fingers, scissor)
AUTHOR_SPEED_GAIN = (34.5, 34.5, 34.5, 100.0)
AUTHOR_SPEED_OFFSET = -6.5
FIRST_H = 0.1  #: the author's h in the first iteration (before any toc)


def author_bytes_to_theta(a) -> np.ndarray:
    """Position bytes (..., 4) → θ_a (rad) with the author's byte2o.m."""
    a = np.asarray(a, dtype=float)
    out = np.empty_like(a)
    out[..., :3] = AUTHOR_FINGER_POSITION.to_rad(a[..., :3])
    out[..., 3] = AUTHOR_SCISSOR_POSITION.to_rad(a[..., 3])
    return out


def _theta_to_fractional_bytes(theta: np.ndarray) -> np.ndarray:
    out = np.empty_like(theta)
    f, s = AUTHOR_FINGER_POSITION, AUTHOR_SCISSOR_POSITION
    out[..., :3] = (theta[..., :3] - f.offset) / f.slope
    out[..., 3] = (theta[..., 3] - s.offset) / s.slope
    return out


def author_request_bytes(theta_request) -> np.ndarray:
    """Position request bytes of o2byte.m: nearest byte, clamped to 6..255."""
    a = _theta_to_fractional_bytes(np.asarray(theta_request, dtype=float))
    return np.rint(np.clip(a, AUTHOR_POSITION_MIN_BYTE, 255)).astype(int)


def author_speed_bytes(u) -> np.ndarray:
    """Speed bytes of os2byte.m: round(gain·|u| − 6.5), clamped to 0..255."""
    b = np.asarray(AUTHOR_SPEED_GAIN) * np.abs(np.asarray(u, dtype=float)) + AUTHOR_SPEED_OFFSET
    return np.rint(np.clip(b, 0, 255)).astype(int)


@dataclass(frozen=True)
class Recording:
    """The decoded run; arrays have one row per loop iteration (n = 1310)."""

    t: np.ndarray  #: (n,) s, the loop's own time stamps (``time_vec``)
    hold: np.ndarray  #: (n,) s, the h the author integrated with at each iteration
    splices: tuple[int, ...]  #: samples where a new stretch starts (the stamp steps back)
    state: np.ndarray  #: (n, 4) m: [p1.y, p2.y, p3.y, 2·p2.x] as the author logged them
    reference: np.ndarray  #: (n, 4) m
    u: np.ndarray  #: (n, 4) rad/s, the motor velocity commands
    theta_a: np.ndarray  #: (n, 4) rad, measured motor angles (author's byte2o.m)
    position: np.ndarray  #: (n, 4) int, measured position bytes [A, B, C, S]
    request: np.ndarray  #: (n, 4) int, position request bytes sent
    speed: np.ndarray  #: (n, 4) int, speed bytes sent
    source: str = SOURCE

    @property
    def n(self) -> int:
        """Number of loop iterations."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """The loop's last time stamp (s)."""
        return float(self.t[-1])


def _solve_hold(theta_req: np.ndarray, u: np.ndarray, guess: np.ndarray) -> float | None:
    """The h that puts θ_req − h·u on the byte grid of every motor (None if none does)."""
    k = int(np.argmax(np.abs(u)))
    for a in range(int(guess[k]) - 60, int(guess[k]) + 61):
        th_k = (AUTHOR_FINGER_POSITION if k < 3 else AUTHOR_SCISSOR_POSITION).to_rad(a)
        h = float((theta_req[k] - th_k) / u[k])
        if not 0.0 < h < 1.0:
            continue
        frac = _theta_to_fractional_bytes(theta_req - h * u)
        if np.max(np.abs(frac - np.rint(frac))) < 1e-3:
            return h
    return None


def load_recording(path: str | Path | None = None) -> Recording:
    """Read and decode the recorded run (``path`` defaults to :func:`recording_path`)."""
    import scipy.io

    p = Path(path) if path is not None else recording_path()
    if not p.exists():
        raise FileNotFoundError(f"recording not found: {p}")
    d = scipy.io.loadmat(str(p))
    t = np.asarray(d["time_vec"], dtype=float).ravel()
    req = np.asarray(d["joint_ctrl_vec"], dtype=float).T  # θ + h·u, rad
    u = np.asarray(d["dstate_vec"], dtype=float).T
    hold = np.r_[FIRST_H, np.diff(t)]
    for i in range(t.shape[0]):
        frac = _theta_to_fractional_bytes(req[i] - hold[i] * u[i])
        if np.max(np.abs(frac - np.rint(frac))) < 1e-6:
            continue
        h = _solve_hold(req[i], u[i], frac)
        if h is None:
            raise ValueError(f"recording sample {i}: no h puts the measured angles on the byte grid")
        hold[i] = h
    theta = req - hold[:, None] * u
    position = np.rint(_theta_to_fractional_bytes(theta)).astype(int)
    splices = tuple(int(i) + 1 for i in np.nonzero(np.diff(t) < 0)[0])
    return Recording(
        t=t, hold=hold, splices=splices,
        state=np.asarray(d["state_vec"], dtype=float).T * 1e-3,
        reference=np.asarray(d["ref_vec"], dtype=float).T * 1e-3,
        u=u, theta_a=author_bytes_to_theta(position), position=position,
        request=author_request_bytes(req), speed=author_speed_bytes(u))


def replay(rec: Recording, params: ActuatorParams, motors: Sequence[int] = (0, 1, 2, 3),
           until: float | None = None) -> np.ndarray:
    """Open-loop replay: the recorded requests through the actuator model → the positions
    (bytes, before rounding) its status would report at each sample, (n, 4); NaN for motors
    not in ``motors`` and after the time stamp ``until``.  Each stretch after a splice restarts from the model's own state at
    the splice's time stamp (the stretches are the same periodic run)."""
    out = np.full((rec.n, 4), np.nan)
    n = rec.n if until is None else int(np.nonzero(rec.t <= until)[0][-1]) + 1
    for k in motors:
        out[:n, k] = _replay_motor(rec, params.motors[k], k, params.step, n)
    return out


def _replay_motor(rec: Recording, response, k: int, step: float, n: int) -> np.ndarray:
    t = rec.t
    motor = Motor(response, float(rec.position[0, k]), float(t[0]), step)
    # the sample before each splice whose stamp precedes the splice's: snapshot it there
    rewind: dict[int, int] = {}
    for g in rec.splices:
        rewind[int(np.nonzero(t[:g] <= t[g])[0][-1])] = g
    snapshots: dict[int, Motor] = {}
    out = np.empty(n)
    for i in range(n):
        if i in rec.splices:
            motor = copy.deepcopy(snapshots[i])
        out[i] = motor.reported(float(t[i]))
        motor.request(float(t[i]), float(rec.request[i, k]), float(rec.speed[i, k]))
        if i in rewind:
            snapshots[rewind[i]] = copy.deepcopy(motor)
    return out


#: the recorded states [p1.y, p2.y, p3.y, 2·p2.x] and the log columns predicting them
STATE_LABELS = ("p1.y", "p2.y", "p3.y", "p2.x - p3.x")
LOG_COLUMNS = ("fingers_xi_0", "fingers_xi_1", "fingers_xi_2", "shared_xi_0")
SETTLE = 3.0  #: s: the first seconds (the approach from the open gripper) are left out


def predicted_states(log) -> tuple[np.ndarray, np.ndarray]:
    """(t, (n, 4) states) of a run's log in the recording's order (m)."""
    t = log.column("t")
    return t, np.column_stack([log.column(c) for c in LOG_COLUMNS])


def compare_with_recording(log, config: dict, rec: Recording | None = None) -> dict:
    """Predicted − recorded per state (m), at the recording's time stamps, on the fit half
    (SETTLE ≤ t < split) and the validation half (t ≥ split); the tracking errors and the
    motor commands of both; ``{"error": ...}`` if the recording is missing."""
    rc = config.get("hardware_recording", {})
    split = float(rc.get("split", 70.0))
    try:
        rec = rec if rec is not None else load_recording(recording_path(rc.get("file", RECORDING_FILE)))
    except (OSError, ValueError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    try:
        t, pred = predicted_states(log)
    except KeyError as exc:  # pragma: no cover - the columns come from the config's tasks
        return {"error": f"log has no column {exc}"}
    out: dict = {"file": rec.source, "split": split, "settle": SETTLE, "states": list(STATE_LABELS),
                 "recorded_state_4": "2·p2.x (the author's shared state; = p2.x − p3.x when θ_B = θ_C)",
                 "splices": list(rec.splices)}
    inside = (rec.t >= t[0]) & (rec.t <= t[-1])
    halves = {"fit": (rec.t >= SETTLE) & (rec.t < split) & inside, "val": (rec.t >= split) & inside}
    u_pred = np.column_stack([log.column(f"u_{i}") for i in range(4)])
    err_pred = np.column_stack([log.column(f"fingers_err_{i}") for i in range(3)] + [log.column("shared_err_0")])
    for half, sel in halves.items():
        if not sel.any():
            out[half] = None
            continue
        p = np.column_stack([np.interp(rec.t[sel], t, pred[:, j]) for j in range(4)])
        e = p - rec.state[sel]
        sel_p = (t >= (SETTLE if half == "fit" else split)) & (t < (split if half == "fit" else np.inf))
        rec_track = rec.reference[sel] - rec.state[sel]
        out[half] = {
            "t": [float(rec.t[sel].min()), float(rec.t[sel].max())], "samples": int(sel.sum()),
            "rms": np.sqrt(np.mean(e**2, axis=0)).tolist(), "max": np.max(np.abs(e), axis=0).tolist(),
            "rms_fingers": float(np.sqrt(np.mean(e[:, :3] ** 2))),
            "max_fingers": float(np.max(np.abs(e[:, :3]))),
            "rms_shared": float(np.sqrt(np.mean(e[:, 3] ** 2))),
            "max_shared": float(np.max(np.abs(e[:, 3]))),
            "tracking_recorded": {"rms_fingers": float(np.sqrt(np.mean(rec_track[:, :3] ** 2))),
                                  "rms_shared": float(np.sqrt(np.mean(rec_track[:, 3] ** 2)))},
            "tracking_predicted": {"rms_fingers": float(np.sqrt(np.mean(err_pred[sel_p, :3] ** 2))),
                                   "rms_shared": float(np.sqrt(np.mean(err_pred[sel_p, 3] ** 2)))},
            "u_rms_recorded": np.sqrt(np.mean(rec.u[sel] ** 2, axis=0)).tolist(),
            "u_rms_predicted": np.sqrt(np.mean(u_pred[sel_p] ** 2, axis=0)).tolist(),
        }
    return out


def plot_recorded(log, config: dict, out: str | Path, rec: Recording | None = None,
                  plant: str = "") -> Path:
    """out/fig_recorded.png: predicted (ours) over recorded (real gripper) per state with
    the reference, the whole run and two 9-s windows (fit half, validation half), and
    predicted − recorded."""
    from matplotlib.figure import Figure

    rc = config.get("hardware_recording", {})
    split = float(rc.get("split", 70.0))
    rec = rec if rec is not None else load_recording(recording_path(rc.get("file", RECORDING_FILE)))
    t, pred = predicted_states(log)
    order = np.argsort(rec.t, kind="stable")  # the splice: draw by time stamp
    tr = rec.t[order]
    err = np.column_stack([np.interp(tr, t, pred[:, j]) for j in range(4)]) - rec.state[order]
    windows = [(None, None), (30.0, 39.0), (split + 45.0, split + 54.0)]
    fig = Figure(figsize=(16, 12))
    grid = fig.add_gridspec(5, 3, width_ratios=[2.2, 1, 1])
    for c, (lo, hi) in enumerate(windows):
        for j in range(5):
            ax = fig.add_subplot(grid[j, c])
            if j < 4:
                ax.plot(tr, rec.reference[order, j] * 1e3, color="0.65", lw=0.8, label="reference")
                ax.plot(tr, rec.state[order, j] * 1e3, color="k", lw=1.2, label="recorded (real gripper)")
                ax.plot(t, pred[:, j] * 1e3, color="tab:red", lw=1.0, ls="--",
                        label=f"predicted ({plant})" if plant else "predicted")
                if c == 0:
                    ax.set_ylabel(f"{STATE_LABELS[j]} [mm]")
            else:
                for i in range(4):
                    ax.plot(tr, err[:, i] * 1e3, lw=0.8, label=STATE_LABELS[i])
                ax.set_xlabel("t [s]")
                if c == 0:
                    ax.set_ylabel("predicted − recorded [mm]")
            if lo is not None and hi is not None:
                ax.set_xlim(lo, hi)
            ax.axvline(split, color="tab:blue", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_title("whole run" if lo is None or hi is None else
                             f"{'fit' if hi <= split else 'validation'} half, {lo:g}–{hi:g} s")
            if c == 0 and j in (0, 4):
                ax.legend(loc="upper right", fontsize=7, ncol=4)
    fig.suptitle(f"{config.get('name', 'run')}: predicted vs recorded "
                 f"(actuator fitted on t < {split:g} s, validated on t ≥ {split:g} s)")
    fig.tight_layout()
    path = Path(out) / "fig_recorded.png"
    fig.savefig(path, dpi=100)
    return path


def recording_path(name: str = RECORDING_FILE) -> Path:
    """Where the recording is: ``name`` itself if it exists, else the copy shipped with the
    package (:func:`multifinger.experiments.recording.find_recording`)."""
    return find_recording(name)
