"""The ideal kinematic plant: θ̇_a = u, sample-and-hold, with optional measurement delay,
noise, motor limits, byte quantisation like the real gripper, a rigidly grasped object and
a camera sensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .._checks import as_vector, positive
from ..errors import PlantError
from ..grasp import Grasp
from ..hardware.actuator import Actuator, actuator_params
from ..hardware.bytemap import (  # pure: the driver's mapping, no driver, no emulator
    POS_GAIN,
    POS_OFFSET,
    RESYNC_TOL,
    bytes_to_theta,
    speed_byte_to_rate,
    theta_to_bytes,
    velocity_request,
)
from ..sensors import Scene
from ..spatial import integrate_rotation
from .base import Measurement


def _exclusive_motors(hand, theta: np.ndarray) -> list[np.ndarray]:
    """Per finger, the motors that move its fingertip and no other finger's (the Robotiq's
    finger k: motor k; its scissor moves two fingers and belongs to none)."""
    J = hand.configuration(theta, policy="clip").J_h
    moves = np.array([np.any(np.abs(J[6 * k: 6 * k + 3]) > 1e-12, axis=0) for k in range(hand.n)])
    return [np.nonzero(moves[k] & (moves.sum(axis=0) == 1))[0] for k in range(hand.n)]


def _schedule(clock, holds) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Validate a recorded clock (strictly increasing stamps) and its integration steps."""
    if clock is None:
        if holds is not None:
            raise ValueError("holds need a clock")
        return None, None
    c = as_vector(clock, None, "recorded clock")
    if c.shape[0] < 2 or np.any(np.diff(c) <= 0):
        raise ValueError("a recorded clock needs ≥ 2 strictly increasing time stamps")
    if holds is None:
        return c, np.diff(c)
    hk = as_vector(holds, None, "holds")
    if hk.shape[0] not in (c.shape[0] - 1, c.shape[0]) or np.any(hk <= 0):
        raise ValueError(f"holds must be {c.shape[0] - 1} positive steps (one per command), "
                         f"got {hk.shape[0]}")
    return c, hk[: c.shape[0] - 1]


@dataclass
class GraspedObject:
    """A ball held rigidly: its pose follows the fingers through the grasp kinematics."""

    grasp: Grasp
    p_o: np.ndarray
    radius: float

    def __post_init__(self):
        self.p_o = as_vector(self.p_o, 3, "object position p_o")
        self.radius = positive(self.radius, "ball radius")


@dataclass
class HeldBall:
    """A ball the rig holds still at ``p_o`` until the hand closes on it (thesis 4.2.3: "the
    fingers are set to full opening, and the object is held fixed on the same position").

    While held, the ball does not move and a fingertip cannot enter it: a motor step that
    would take fingertip k inside (‖p_k − p_o‖ < r) stops the motors that drive finger k
    alone where the tip meets the surface (the finger stops on the object), and a step of the
    scissor, which moves fingers 2 and 3 together, stops where the first of their tips meets
    it.  When every
    fingertip is within ``tol`` (m) of the surface the hand has regrasped it: from that step
    the ball is a :class:`GraspedObject` whose contacts are where the fingertips touched.
    """

    p_o: np.ndarray
    radius: float
    tol: float = 0.5e-3
    contacts: str = "point"

    def __post_init__(self):
        self.p_o = as_vector(self.p_o, 3, "object position p_o")
        self.radius = positive(self.radius, "ball radius")
        self.tol = positive(self.tol, "contact tolerance")

    def gaps(self, fingertips: np.ndarray) -> np.ndarray:
        """‖p_k − p_o‖ − r per fingertip (m): < 0 inside, ≤ tol touching."""
        return np.linalg.norm(np.asarray(fingertips) - self.p_o, axis=1) - self.radius

    def grasped(self, fingertips: np.ndarray) -> GraspedObject:
        """The rigid grasp of the ball by fingertips on its surface (R_po = I)."""
        g = Grasp.from_contacts(fingertips, self.p_o, np.eye(3), contacts=self.contacts)
        return GraspedObject(g, self.p_o.copy(), self.radius)


class KinematicPlant:
    """θ̇_a = u integrated exactly over each hold h.

    Options: ``delay`` (s, < h: the reading is θ_a(t − delay), thesis ≈ 0.05 s),
    ``noise`` (σ rad on θ_a readings), ``quantize`` (commands become the driver's
    position and speed bytes, :func:`~multifinger.hardware.bytemap.velocity_request`;
    minimum speed 0.1884 rad/s fingers / 0.065 rad/s scissor, the motor moving toward the
    byte target at that speed),
    ``obj`` (a :class:`GraspedObject`, or a :class:`HeldBall` the hand is to regrasp),
    ``sensor`` (a camera sensor with ``measure(scene)``).
    Motors stop at their range limits (``lower``/``upper`` narrow the hand's range, e.g. the
    Robotiq scissor's mechanical stop in pinch mode, thesis 4.2.4).

    ``clock`` replays a recorded loop's timing: time stamps t_0 < t_1 < … (s); reading k
    reports t = clock[k] and command k moves the plant to clock[k+1] (one command per
    stamp after the first; one more raises :class:`PlantError`).  ``holds`` is the
    integration step of each command, θ += holds[k]·u (default clock[k+1] − clock[k]); a
    loop that integrated with the previous step's measured duration, as the author's 4.2.6
    code did, has holds[k] = clock[k] − clock[k−1].  ``h`` stays the nominal period.  A
    clock needs ``delay = 0`` and ``quantize = False`` (both assume a fixed period).

    ``actuator`` (needs ``quantize``): a motor model of :mod:`multifinger.hardware.actuator`
    (a preset name or its parameters) in place of that idealised byte motion: the driver's
    request goes to the model at the command's time, the model runs for the hold, and a
    reading is its status bytes (its latencies included, so ``delay`` must be 0).
    ``"robotiq3f-identified"`` is the real gripper, fitted to the thesis author's recorded
    run (docs/hardware.md).  ``resync_tol`` (rad) is the driver's re-sync tolerance of its
    velocity integrator; 0 makes each request θ_measured + u·h, as the author's loop did.
    """

    def __init__(self, hand, theta_a0, h: float, *, delay: float = 0.0, noise: float = 0.0,
                 quantize: bool = False, obj: GraspedObject | HeldBall | None = None, sensor=None,
                 seed: int | None = 0, clock=None, holds=None, actuator=None,
                 resync_tol: float = RESYNC_TOL, lower=None, upper=None):
        self.hand = hand
        self.h = positive(h, "control period h")
        self.theta = hand.check_theta_a(theta_a0).copy()
        self.lower = hand.motor_lower.copy() if lower is None else as_vector(lower, hand.n_m, "lower")
        self.upper = hand.motor_upper.copy() if upper is None else as_vector(upper, hand.n_m, "upper")
        if np.any(self.lower < hand.motor_lower) or np.any(self.upper > hand.motor_upper) \
                or np.any(self.lower > self.upper):
            raise ValueError("lower/upper must lie within the hand's motor range "
                             f"[{hand.motor_lower}, {hand.motor_upper}], lower ≤ upper")
        if np.any(self.theta < self.lower - 1e-12) or np.any(self.theta > self.upper + 1e-12):
            raise ValueError(f"theta_a0 {self.theta} outside the plant's motor range "
                             f"[{self.lower}, {self.upper}]")
        self.delay = float(delay)
        if not 0.0 <= self.delay < self.h:
            raise ValueError(f"delay must be in [0, h) = [0, {self.h}), got {delay}")
        self.noise = float(noise)
        if self.noise < 0:
            raise ValueError(f"noise must be ≥ 0, got {noise}")
        if not isinstance(quantize, (bool, np.bool_)):
            raise ValueError(f"quantize must be True or False, got {quantize!r}")
        self.quantize = bool(quantize)
        self.obj = obj
        self.held = obj if isinstance(obj, HeldBall) else None  # the rig's ball, until regrasped
        self.regrasp: dict | None = None if self.held is None else {"at": None}
        self._own = _exclusive_motors(hand, self.theta) if self.held is not None else []
        self.sensor = sensor
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self._rate = np.zeros(hand.n_m)  # actual motor velocity during the last hold
        self._prev_obj: tuple[np.ndarray, np.ndarray] | None = None  # (p_o, R_po) a hold ago
        self._theta_ref: np.ndarray | None = None  # quantize: the velocity integrator θ_ref
        if quantize and hand.name != "robotiq3f":
            raise ValueError("quantize=True models the Robotiq 3F's bytes; hand is " + hand.name)
        self._clock, self._holds = _schedule(clock, holds)
        self._k = 0  # commands carried out (index into the clock)
        if self._clock is not None:
            if self.delay or self.quantize:
                raise ValueError("a recorded clock needs delay = 0 and quantize = False")
            self.t = float(self._clock[0])
        self.resync_tol = float(resync_tol)
        if not self.resync_tol >= 0:
            raise ValueError(f"resync_tol must be >= 0 rad, got {resync_tol!r}")
        self._act: Actuator | None = None
        self._reported = self.theta.copy()  # actuator: the angles of the last status bytes
        if actuator is not None:
            if not self.quantize:
                raise ValueError("an actuator model drives the Robotiq 3F's bytes: it needs quantize=True")
            if self.delay:
                raise ValueError("with an actuator model the latencies are the model's: delay must be 0")
            pos = np.clip((self.theta - POS_OFFSET) / POS_GAIN, 0.0, 255.0)  # continuous bytes
            self._act = Actuator(actuator_params(actuator), pos, t0=self.t)

    # -------------------------------------------------------------- the plant seam
    def read(self) -> Measurement:
        if self._act is not None:  # the model's status bytes (its latency included)
            self._reported = bytes_to_theta(self._act.status(self.t))
            th = np.clip(self._reported, self.lower, self.upper)
        else:
            th = self.theta - self._rate * self.delay  # θ_a(t − delay): piecewise linear in t
            th = np.clip(th, self.lower, self.upper)
        if self.noise:
            th = th + self.rng.normal(0.0, self.noise, th.shape)
        truth = {"theta_true_" + str(i): float(v) for i, v in enumerate(self.theta)}
        image = None
        if self.obj is not None:
            p_o, R_po = self._object_at_delay(self.obj)  # what the camera sees (t − delay)
            now = self.obj.p_o  # the ball's true position at t
            truth.update({"ball_x": now[0], "ball_y": now[1], "ball_z": now[2]})
            if self.held is not None:
                truth["grasped"] = int(isinstance(self.obj, GraspedObject))
            if self.sensor is not None:
                cfg = self.hand.configuration(np.clip(self.theta - self._rate * self.delay,
                                                      self.lower, self.upper))
                scene = Scene(p_o, self.obj.radius, R_po, cfg.finger_points, self.t - self.delay)
                image = self.sensor.measure(scene)
        return Measurement(t=self.t, theta_a=th, image=image, truth=truth)

    def _object_at_delay(self, obj: GraspedObject | HeldBall) -> tuple[np.ndarray, np.ndarray]:
        R = obj.grasp.R_po if isinstance(obj, GraspedObject) else np.eye(3)
        if self._prev_obj is None or self.delay == 0.0:
            return obj.p_o.copy(), R
        p0, R0 = self._prev_obj
        s = 1.0 - self.delay / self.h  # fraction of the last hold elapsed at t − delay
        return p0 + s * (obj.p_o - p0), R0 if s < 0.5 else R

    def metrics(self) -> dict:
        """``{"regrasp": {"at": t or None, "contact_gaps_mm": [...], ...}}`` for a plant that
        started with a :class:`HeldBall` (when the hand regrasped it, where the fingertips
        touched); ``{}`` otherwise."""
        return {} if self.regrasp is None else {"regrasp": dict(self.regrasp)}

    def command(self, u) -> None:
        u = as_vector(u, self.hand.n_m, "motor velocity command u")
        lo, hi = self.lower, self.upper
        h = self.h
        if self._holds is not None:
            if self._k >= self._holds.shape[0]:
                raise PlantError(f"the recorded clock has {self._k + 1} time stamps: "
                                 f"no command {self._k + 1} after its last one")
            h = float(self._holds[self._k])
        if self._act is not None:
            new = self._actuated_motion(self._act, u)
        elif self.quantize:
            new = self._quantized_motion(u)
        else:
            new = np.clip(self.theta + u * h, lo, hi)
        t_next = self.t + self.h if self._clock is None else float(self._clock[self._k + 1])
        if isinstance(self.obj, HeldBall):
            self._prev_obj = (self.obj.p_o.copy(), np.eye(3))
            new = self._stop_on_ball(self.obj, self.theta, new)
            self._regrasp(self.obj, new, t_next)
        elif self.obj is not None:
            self._move_object(self.obj, self.theta, new)
        if self._act is not None:  # a motor held back (a stop, the held ball) rests where it stopped
            pos = (new - POS_OFFSET) / POS_GAIN
            for m in np.nonzero(np.abs(self._act.position - pos) > 1e-9)[0]:
                self._act.motors[m].block(float(pos[m]))
        self._rate = (new - self.theta) / h
        self.theta = new
        self._k += 1
        self.t = t_next

    def close(self) -> None:
        pass

    # -------------------------------------------------------------- internals
    def _quantized_motion(self, u: np.ndarray) -> np.ndarray:
        """What the gripper does with the driver's command: the requests of
        :func:`~multifinger.hardware.bytemap.velocity_request` (the driver's mapping: θ_ref
        integrates u·h, so sub-byte commands add up, and re-syncs to the gripper's reported
        position bytes beyond ``RESYNC_TOL``), then each motor moves toward its byte target
        at its speed byte's §4.1 speed for one hold."""
        reported = bytes_to_theta(theta_to_bytes(self.theta))  # what gPO* would read
        req = velocity_request(reported, self._theta_ref, u, self.h, resync_tol=self.resync_tol)
        self._theta_ref = req.theta_ref
        target = bytes_to_theta(req.position)
        speed = speed_byte_to_rate(req.speed)
        step = np.clip(target - self.theta, -speed * self.h, speed * self.h)
        return np.clip(self.theta + step, self.lower, self.upper)

    def _stop_on_ball(self, ball: HeldBall, th0: np.ndarray, th1: np.ndarray) -> np.ndarray:
        """θ after a step th0 → th1 with every fingertip kept out of the held ball: a shared
        motor (the scissor) stops where the first tip it moves meets the surface, then the
        motors of a finger whose tip would enter it stop where that tip meets the surface."""
        new = th1.copy()
        own = np.concatenate(self._own) if self._own else np.zeros(0, dtype=int)
        shared = np.setdiff1d(np.arange(self.hand.n_m), own)  # the scissor: two fingers' motor
        if shared.size:  # first the shared motors, the fingers' own where they were
            def tips_gap(s: float) -> np.ndarray:
                th = th0.copy()
                th[shared] = th0[shared] + s * (th1[shared] - th0[shared])
                tips = self.hand.configuration(th, policy="clip").fingertip_positions
                return np.linalg.norm(tips - ball.p_o, axis=1) - ball.radius

            g0, g1 = tips_gap(0.0), tips_gap(1.0)
            s_stop = 1.0
            for k in (int(i) for i in np.nonzero(g1 < 0.0)[0]):
                if g0[k] <= 0.0:  # a tip on (or in) the surface: pushed further in, the motor stays
                    if g1[k] < g0[k]:
                        s_stop = 0.0
                        break
                    continue
                s_stop = min(s_stop, brentq(lambda s, k=k: float(tips_gap(s)[k]), 0.0, 1.0, xtol=1e-12))
            new[shared] = th0[shared] + s_stop * (th1[shared] - th0[shared])
            th0 = th0.copy()
            th0[shared] = new[shared]  # the fingers' own motors then move from there
        for k, motors in enumerate(self._own):
            def gap(s: float, k: int = k, motors: np.ndarray = motors) -> float:
                th = new.copy()
                th[motors] = th0[motors] + s * (th1[motors] - th0[motors])
                tip = self.hand.configuration(th, policy="clip").fingertip_positions[k]
                return float(np.linalg.norm(tip - ball.p_o) - ball.radius)

            if gap(1.0) >= 0.0:
                continue
            if gap(0.0) <= 0.0:  # already at (or pushed into) the surface: the finger stays
                new[motors] = th0[motors]
                continue
            s = brentq(gap, 0.0, 1.0, xtol=1e-12)
            new[motors] = th0[motors] + s * (th1[motors] - th0[motors])
        return new

    def _regrasp(self, ball: HeldBall, th: np.ndarray, t: float) -> None:
        """Every fingertip on the held ball's surface (within tol): the grasp is rigid from now."""
        tips = self.hand.configuration(th, policy="clip").fingertip_positions
        gaps = ball.gaps(tips)
        if np.all(gaps <= ball.tol):
            self.obj = ball.grasped(tips)
            assert self.regrasp is not None
            self.regrasp.update(at=t, contact_gaps_mm=(gaps * 1e3).tolist(),
                                contacts_mm=((tips - ball.p_o) * 1e3).tolist())

    def _actuated_motion(self, act: Actuator, u: np.ndarray) -> np.ndarray:
        """The driver's request (:func:`~multifinger.hardware.bytemap.velocity_request` on
        the last status) goes to the motor model now; the model then runs for one hold."""
        req = velocity_request(self._reported, self._theta_ref, u, self.h, resync_tol=self.resync_tol)
        self._theta_ref = req.theta_ref
        act.request(self.t, req.position, req.speed)
        act.advance(self.t + self.h)
        return np.clip(POS_GAIN * act.position + POS_OFFSET, self.lower, self.upper)

    def _move_object(self, obj: GraspedObject, th0: np.ndarray, th1: np.ndarray) -> None:
        """Rigid grasp: v_o = J_o(θ) θ̇ integrated with the midpoint rule; R_po by quaternions."""
        self._prev_obj = (obj.p_o.copy(), obj.grasp.R_po)
        d = th1 - th0
        if not np.any(d):
            return
        g = obj.grasp
        cfg0 = self.hand.configuration(th0, policy="clip")
        Jo0 = g.J_o(cfg0)
        w0 = Jo0[3:] @ d
        g_mid = g.with_rotation(integrate_rotation(g.R_po, w0, 0.5))
        cfg_mid = self.hand.configuration(0.5 * (th0 + th1), policy="clip")
        Jo_mid = g_mid.J_o(cfg_mid)
        obj.p_o = obj.p_o + Jo_mid[:3] @ d
        obj.grasp = g.with_rotation(integrate_rotation(g.R_po, Jo_mid[3:] @ d, 1.0))
