"""The five kinematic control tasks of thesis chapter 3.

Each task describes its state ξ = S·(something), error ξ̃ = ξ_d − ξ, Jacobian S·J (rows × n_m),
feed-forward S·ξ̇_d and gain Λ = Λᵀ > 0.  The solver stacks them:
u = J_s^† (ξ̇_d + Λ ξ̃)  (3.21, 3.28, 3.33, 3.41, 3.49).

* :class:`FingerTask`       rows of the finger poses h_k (3.16–3.23)
* :class:`RelativeTask`     prehension, rows of p_r (3.24–3.28)
* :class:`ObjectTask`       object position p_o through the grasp's J_Po (3.29–3.33)
* :class:`HybridVisualTask` HVS, [x_v, y_v, ln z_c] with Ω_z (3.34–3.41)
* :class:`ImageVisualTask`  IBVS, [x_v, y_v, a_v] with Ω_v and area-based depth (3.42–3.49)

A task is a description and never changes while it runs.  What a run changes (the resolved
reference, the effective gain, the task's memory, its dropouts) is the run's
:class:`~multifinger.control.state.TaskState`, made by :meth:`Task.start`.

Visual tasks read the ball's image features from ``Measurement.image`` only (never the
plant's ground truth).  With ``moving_camera`` they also read the camera's pose and rates
(``ImageFeatures.camera_pose``) and use the full (3.35)/(3.43): R_cp of the frame in the
Jacobian, and the camera-motion term S·Ω·(Q(ω_cp)·R_cp·p_o + ṙ_cp) as the task's
:meth:`Task.drift`, which the solver subtracts from ξ̇_d.  When the image is invalid they hold: their rows ask for zero
velocity (ξ̇_d + Λξ̃ := 0) with the last valid Jacobian, so prehension keeps running.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar, cast

import numpy as np
from numpy.typing import ArrayLike

from .._checks import spd_gain
from ..camera import Camera, camera_motion_term, depth_from_area
from ..grasp import Grasp
from ..measurement import CameraPose, ImageFeatures, Measurement
from ..model.hand import Configuration
from ..spatial import R_to_euler, integrate_rotation
from .references import Constant, Reference
from .state import RunState, TaskState

_COORDS = {"x": 0, "y": 1, "z": 2, "phi1": 3, "phi2": 4, "phi3": 5}

M = TypeVar("M")


class Task(ABC, Generic[M]):
    """A control task: a description (name, row labels, gain Λ, optional reference).

    ``M`` is the type of the task's run memory (``None`` for memoryless tasks).  The hooks
    the loop calls, in order: :meth:`start` once at t = 0 (→ the run's
    :class:`TaskState`; it calls :meth:`new_memory` and, without a reference,
    :meth:`initial_target`); then every step :meth:`valid` (tasks with ``may_hold`` hold
    while it is False), :meth:`jacobian`, :meth:`state`, :meth:`target` and
    :meth:`feedforward`.  Subclasses set ``name``, ``labels``, ``reference``, the gain
    (:meth:`_set_gain`) and implement :meth:`state` and :meth:`jacobian`.
    """

    name: str
    labels: list[str]
    reference: Reference | None
    gain: np.ndarray
    #: True if the task's rows hold (ask for zero velocity) while ``valid(meas)`` is False;
    #: the log then has a ``<name>_valid`` column
    may_hold: ClassVar[bool] = False

    @property
    def dim(self) -> int:
        return len(self.labels)

    def _set_gain(self, gain: Any) -> None:
        self.gain = spd_gain(gain, self.dim, f"gain of task '{self.name}'")

    # ------------------------------------------------------------------ run start
    def new_memory(self, cfg: Configuration, meas: Measurement, run: RunState) -> M:
        """What this task remembers over one run, made at its start (default: nothing)."""
        return cast(M, None)

    def initial_target(self, cfg: Configuration, meas: Measurement, memory: M) -> np.ndarray:
        """The reference value (in the reference's units) when none is given: ξ(0)."""
        return self.state(cfg, meas, memory)

    def start(self, cfg: Configuration, meas: Measurement, run: RunState | None = None, *,
              reference: Reference | None = None) -> TaskState[M]:
        """This task's state for a run starting at (cfg, meas): ``reference`` (a run's
        override) or the task's own, else ``Constant(initial_target)``; the task's gain;
        fresh memory (shared parts, such as a GraspEstimate's odometry, come from ``run``)."""
        memory = self.new_memory(cfg, meas, run if run is not None else RunState())
        ref = reference if reference is not None else self.reference
        if ref is None:
            ref = Constant(self.initial_target(cfg, meas, memory))
        elif ref.dim != self.dim:
            raise ValueError(
                f"task '{self.name}': reference has {ref.dim} components, task has {self.dim} rows"
            )
        return TaskState(self, ref, self.gain, memory, [f"{self.name}:{lab}" for lab in self.labels])

    # ------------------------------------------------------------------ every step
    @abstractmethod
    def state(self, cfg: Configuration, meas: Measurement, memory: M) -> np.ndarray:
        """ξ at (cfg, meas)."""

    @abstractmethod
    def jacobian(self, cfg: Configuration, meas: Measurement, memory: M) -> np.ndarray:
        """The task Jacobian (dim × n_m) at (cfg, meas)."""

    def _reference(self, reference: Reference | None) -> Reference:
        ref = reference if reference is not None else self.reference
        if ref is None:
            raise ValueError(f"task '{self.name}' has no reference: start() it (or give one)")
        return ref

    def target(self, t: float, reference: Reference | None = None) -> np.ndarray:
        """ξ_d(t) of ``reference`` (default: the task's own)."""
        return self._reference(reference).value(t)

    def feedforward(self, t: float, reference: Reference | None = None) -> np.ndarray:
        """ξ̇_d(t) of ``reference`` (default: the task's own)."""
        return self._reference(reference).rate(t)

    def valid(self, meas: Measurement) -> bool:
        """False when the measurement cannot drive this task (only tasks with ``may_hold``)."""
        return True

    def drift(self, cfg: Configuration, meas: Measurement, memory: M) -> np.ndarray | None:
        """The part of ξ̇ that u does not drive (ξ̇ = J u + drift), known from the
        measurement, or None (every task but a visual one with a moving camera: the
        S·Ω·(Q(ω_cp) R_cp p_o + ṙ_cp) of (3.35), (3.43)).  The solver uses
        u = J_s^† (ξ̇_d − drift + Λ ξ̃)."""
        return None

    def truth_rows(self, reference: ArrayLike, grips: ArrayLike) -> tuple[np.ndarray, np.ndarray] | None:
        """(reference, true) to score the task on forces measured outside the controller
        (per-finger grips, samples × n), or None: only a force task has such rows."""
        return None

    def holds(self, meas: Measurement) -> bool:
        """True when the task's rows ask for zero velocity this step (a dropout)."""
        return self.may_hold and not self.valid(meas)

    def error(self, cfg: Configuration, meas: Measurement, t: float,
              state: TaskState[M] | None = None) -> np.ndarray:
        """ξ̃ = ξ_d − ξ (zero while the task holds); without ``state``, as at a run's start."""
        st = state if state is not None else self.start(cfg, meas)
        if self.holds(meas):
            return np.zeros(self.dim)
        return self.target(t, st.reference) - self.state(cfg, meas, st.memory)


def parse_rows(rows: Sequence[Any], n_fingers: int) -> list[tuple[int, int]]:
    """Finger-task rows: "2.x", "1.phi1" or (k, coord) with k from 1 → [(k0, index)]."""
    out = []
    for r in rows:
        if isinstance(r, str):
            if "." not in r:
                raise ValueError(f"finger row {r!r} must look like '<finger>.<coord>', e.g. '2.x'")
            k_raw, c = r.split(".", 1)
        else:
            k_raw, c = r
        try:
            k = int(k_raw)
        except ValueError:
            raise ValueError(f"finger row {r!r}: finger must be an integer") from None
        if not 1 <= k <= n_fingers:
            raise ValueError(f"finger row {r!r}: finger must be 1..{n_fingers}")
        if c not in _COORDS:
            raise ValueError(f"finger row {r!r}: coordinate must be one of {sorted(_COORDS)}")
        out.append((k - 1, _COORDS[c]))
    return out


class FingerTask(Task[None]):
    """Finger pose control (3.16–3.23): ξ = [S_k h_k], J = S T_A J_F^k."""

    def __init__(self, name: str, rows: Sequence[Any], gain: Any = 1.0,
                 reference: Reference | None = None, n_fingers: int = 3, convention: str = "zyx"):
        self.name = name
        self.rows = parse_rows(rows, n_fingers)
        inv = {v: k for k, v in _COORDS.items()}
        self.labels = [f"p{k + 1}.{inv[c]}" for k, c in self.rows]
        self.convention = convention
        self.reference = reference
        self._set_gain(gain)
        self._uses_angles = any(c >= 3 for _, c in self.rows)

    def state(self, cfg: Configuration, meas: Measurement, memory: None = None) -> np.ndarray:
        out = np.empty(self.dim)
        for i, (k, c) in enumerate(self.rows):
            if c < 3:
                out[i] = cfg.fingertip_positions[k, c]
            else:
                out[i] = R_to_euler(cfg.fingertip_rotations[k], self.convention)[c - 3]
        return out

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: None = None) -> np.ndarray:
        J = np.empty((self.dim, cfg.model.n_m))
        cache: dict[int, np.ndarray] = {}
        for i, (k, c) in enumerate(self.rows):
            if c < 3:
                J[i] = cfg.J_F[k][c]
            else:
                if k not in cache:
                    cache[k] = cfg.J_A(k, self.convention)
                J[i] = cache[k][c]
        return J


class RelativeTask(Task[None]):
    """Prehension (3.24–3.28): ξ_r = S_r p_r, J = S_r J_r; ξ_rd defaults to ξ_r(0)."""

    def __init__(self, name: str, rows: Sequence[int], gain: Any = 1.0,
                 reference: Reference | None = None, n_fingers: int = 3):
        self.name = name
        self.rows = [int(r) for r in rows]
        m = 3 * (n_fingers - 1)
        for r in self.rows:
            if not 0 <= r < m:
                raise ValueError(f"relative row {r} out of range 0..{m - 1}")
        self.labels = [f"p{r // 3 + 1}{r // 3 + 2}.{'xyz'[r % 3]}" for r in self.rows]
        self.reference = reference
        self._set_gain(gain)

    def state(self, cfg: Configuration, meas: Measurement, memory: None = None) -> np.ndarray:
        return cfg.p_r[self.rows]

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: None = None) -> np.ndarray:
        return cfg.J_r[self.rows]


class GraspEstimate:
    """The controller's model of the grasped object (firm grasp, thesis 2.4): a description.

    Contact points r_ko are fixed.  Over a run, the object pose is advanced by the object
    Jacobian between consecutive measured configurations — v_o = J_o θ̇_a (2.29), integrated
    with the trapezoidal rule on the measured Δθ_a — so the task state is exactly the integral
    of the Jacobian the controller uses.  R_po is either fixed (the thesis's R_po ≈ I of
    4.2.3) or integrated online from J_Oo with quaternions (4.2.6).  ``mode="fingertips"``
    instead estimates p_o from the fingertips each step (mean of p_k − R_po r_ko).

    That integration is a run's :class:`GraspOdometry` (:meth:`start`); the tasks sharing
    one estimate share one odometry within a run (``RunState.odometry``).
    """

    def __init__(self, grasp: Grasp, track_orientation: bool = False, mode: str = "odometry"):
        if mode not in ("odometry", "fingertips"):
            raise ValueError(f"GraspEstimate mode must be 'odometry' or 'fingertips', got {mode!r}")
        self.grasp = grasp
        self.track_orientation = track_orientation
        self.mode = mode

    def start(self, cfg: Configuration) -> GraspOdometry:
        """A fresh odometry starting at ``cfg`` (p_o from the fingertips, R_po of the grasp)."""
        return GraspOdometry(self, cfg)

    @property
    def R_po(self) -> np.ndarray:
        """R_po of the grasp as given (the start of every run)."""
        return self.grasp.R_po


class GraspOdometry:
    """One run of a :class:`GraspEstimate`: p_o (and R_po) integrated from the start
    configuration over the measured configurations (2.29, trapezoidal rule)."""

    def __init__(self, estimate: GraspEstimate, cfg: Configuration):
        self.estimate = estimate
        self.grasp = estimate.grasp  # this run's grasp (R_po rotates with track_orientation)
        self._cfg = cfg  # last observed configuration
        self._p = self.grasp.object_position(cfg.fingertip_positions)  # p_o estimate at it
        self._J: np.ndarray | None = self.grasp.J_o(cfg)  # J_o at it (checks the grasp against the hand)
        self._Jp = self._J[:3]  # its position rows J_Po (the trapezoid's and the object task's)
        self._G = self.grasp.G_o  # G_o of this run's grasp (J_o = G_o J_h, 2.29)
        # with R_po fixed a step needs only J_Po = G_Po J_h; the whole J_o is made on demand
        self._G_P = None if estimate.track_orientation else np.ascontiguousarray(self._G[:3])

    def _observe(self, cfg: Configuration) -> None:
        if self._cfg is cfg:
            return
        d = cfg.theta_a - self._cfg.theta_a
        if self._G_P is not None:  # R_po fixed (the thesis's R_po ≈ I)
            J1p = self._G_P @ cfg.J_h
            self._p = self._p + 0.5 * (self._Jp + J1p) @ d
            self._cfg, self._Jp, self._J = cfg, J1p, None
            return
        J0 = self._J_full()
        J1 = self._G @ cfg.J_h
        if np.any(d):
            w = 0.5 * (J0[3:] + J1[3:]) @ d
            self.grasp = self.grasp.with_rotation(integrate_rotation(self.grasp.R_po, w, 1.0))
            self._G = self.grasp.G_o
            J1 = self._G @ cfg.J_h
        self._p = self._p + 0.5 * (J0[:3] + J1[:3]) @ d
        self._cfg, self._J, self._Jp = cfg, J1, J1[:3]

    @property
    def G_P(self) -> np.ndarray | None:
        """G_Po, the position rows of G_o, when a step needs only them (R_po fixed and p_o
        integrated: ``p_o += ½(J_Po⁻ + J_Po) Δθ_a``), else None."""
        return self._G_P if self.estimate.mode == "odometry" else None

    @property
    def last(self) -> tuple[Configuration, np.ndarray, np.ndarray]:
        """(the last observed configuration, J_Po and p_o at it)."""
        return self._cfg, self._Jp, self._p

    def advance(self, cfg: Configuration, J_Po: np.ndarray, p_o: np.ndarray) -> None:
        """Take (J_Po, p_o) at ``cfg`` as computed by a compiled step from :attr:`last`
        (R_po fixed: :attr:`G_P`), as ``J_Po(cfg)`` would have computed them."""
        if self._G_P is None:
            raise ValueError("advance: this odometry tracks R_po; it advances itself")
        self._cfg, self._Jp, self._p, self._J = cfg, J_Po, p_o, None

    def _J_full(self) -> np.ndarray:
        """J_o at the last observed configuration (its position rows exactly ``_Jp``)."""
        J = self._J
        if J is None:
            J = self._G @ self._cfg.J_h
            J[:3] = self._Jp  # the rows the step used, to the last bit
            self._J = J
        return J

    def J_o(self, cfg: Configuration) -> np.ndarray:
        """J_o at ``cfg`` (advancing the estimate to it) (2.29)."""
        self._observe(cfg)
        return self._J_full()

    def J_Po(self, cfg: Configuration) -> np.ndarray:
        """The position rows J_Po of J_o (3.30)."""
        self._observe(cfg)
        return self._Jp

    def p_o(self, cfg: Configuration) -> np.ndarray:
        """Estimated object position at ``cfg`` (palm frame, m)."""
        self._observe(cfg)
        if self.estimate.mode == "fingertips":
            return self.grasp.object_position(cfg.fingertip_positions)
        return self._p.copy()

    def position_rows(self, cfg: Configuration, rows: np.ndarray,
                      out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(J_Po[rows], p_o[rows]) at ``cfg`` in one call — an object task's Jacobian and
        state (3.30, 3.31), as ``J_Po(cfg)[rows]`` and ``p_o(cfg)[rows]`` — written into
        ``out`` if given."""
        self._observe(cfg)
        Jo, po = (None, None) if out is None else out
        J = self._Jp.take(rows, axis=0, out=Jo)
        p = self.grasp.object_position(cfg.fingertip_positions) if self.estimate.mode == "fingertips" \
            else self._p
        return J, p.take(rows, out=po)

    @property
    def R_po(self) -> np.ndarray:
        """This run's current R_po."""
        return self.grasp.R_po


class ObjectTask(Task[GraspOdometry]):
    """Object position (3.29–3.33): ξ_o = S_o p_o, J = S_o J_Po (J_Po from G_o J_h)."""

    def __init__(self, name: str, estimate: GraspEstimate, rows: Sequence[int] = (0, 1, 2),
                 gain: Any = 1.0, reference: Reference | None = None):
        self.name = name
        self.estimate = estimate
        self.rows = [int(r) for r in rows]
        if any(not 0 <= r < 3 for r in self.rows):
            raise ValueError(f"object rows must be in 0..2, got {self.rows}")
        self.labels = [f"po.{'xyz'[r]}" for r in self.rows]
        self.reference = reference
        self._set_gain(gain)

    def new_memory(self, cfg: Configuration, meas: Measurement, run: RunState) -> GraspOdometry:
        return run.odometry(self.estimate, cfg)

    def state(self, cfg: Configuration, meas: Measurement, memory: GraspOdometry) -> np.ndarray:
        return memory.p_o(cfg)[self.rows]

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: GraspOdometry) -> np.ndarray:
        return memory.J_Po(cfg)[self.rows]


@dataclass(eq=False)
class VisualMemory:
    """What a visual task remembers over a run: the object odometry (shared with the other
    tasks of its estimate) and the last valid image features (for holding on dropouts)."""

    odometry: GraspOdometry
    image: ImageFeatures


@dataclass(eq=False)
class IBVSMemory(VisualMemory):
    """IBVS's run memory: the calibration of z_c(a_v) = z_c0 (a_v0 / a_v)^{1/2} (3.42) —
    z_c0 as given (``z0_measured`` False) or the depth measured at t = 0, a_v0 the area then."""

    z0: float
    a0: float
    z0_measured: bool


V = TypeVar("V", bound=VisualMemory)


class _VisualTask(Task[V], Generic[V]):
    """Shared machinery of HVS and IBVS: measurement validity, hold-on-dropout and, with
    ``moving_camera``, the camera's per-frame pose and the camera-motion term of (3.35)/(3.43)."""

    kind: ClassVar[str] = ""
    may_hold = True

    def __init__(self, name: str, estimate: GraspEstimate, camera: Camera, rows: Sequence[int],
                 gain: Any, reference: Reference | None, moving_camera: bool = False):
        self.name = name
        self.estimate = estimate
        self.camera = camera
        if not isinstance(moving_camera, (bool, np.bool_)):
            raise ValueError(f"task '{name}': moving_camera must be true or false, got {moving_camera!r}")
        self.moving_camera = bool(moving_camera)
        self.rows = [int(r) for r in rows]
        if any(not 0 <= r < 3 for r in self.rows):
            raise ValueError(f"{self.kind} rows must be in 0..2, got {self.rows}")
        self.reference = reference
        self._set_gain(gain)

    def valid(self, meas: Measurement) -> bool:
        im = meas.image
        return im is not None and bool(im.valid)

    def _start_features(self, meas: Measurement) -> ImageFeatures:
        """The image features at t = 0 (a run needs a valid image at its start)."""
        if not self.valid(meas) or meas.image is None:
            reason = meas.image.reason if meas.image is not None else "no camera in this plant"
            raise ValueError(f"task '{self.name}' needs a valid image at start ({reason})")
        return self._checked(meas.image)

    def _checked(self, im: ImageFeatures) -> ImageFeatures:
        if not (np.all(np.isfinite(im.centroid)) and np.isfinite(im.area)):
            raise ValueError(f"task '{self.name}': image features contain NaN: {im}")
        return im

    def _features(self, meas: Measurement, memory: VisualMemory) -> ImageFeatures:
        """This step's features if valid (remembered), else the last valid ones."""
        if self.valid(meas) and meas.image is not None:
            memory.image = self._checked(meas.image)
        return memory.image

    def camera_pose(self, im: ImageFeatures) -> CameraPose:
        """The camera's pose and rates for these features: the frame's own
        (``moving_camera``), else the fixed R_cp, r_cp of :attr:`camera` at rest (3.37, 3.45)."""
        if not self.moving_camera:
            z = np.zeros(3)
            return CameraPose(self.camera.R_cp, self.camera.r_cp, z, z, source="fixed")
        if im.camera_pose is None:
            raise ValueError(f"task '{self.name}' has moving_camera but its image features carry no camera "
                             "pose (a [camera_motion] table gives the sensor one)")
        return im.camera_pose

    def _R_cp(self, im: ImageFeatures) -> np.ndarray:
        return self.camera_pose(im).R_cp if self.moving_camera else self.camera.R_cp

    def _drift(self, Om: np.ndarray, im: ImageFeatures, cfg: Configuration,
               memory: VisualMemory) -> np.ndarray | None:
        """S·Ω·(Q(ω_cp)·R_cp·p_o + ṙ_cp) (3.35, 3.43), p_o the controller's estimate."""
        if not self.moving_camera:
            return None
        pose = self.camera_pose(im)
        v = camera_motion_term(pose.R_cp, memory.odometry.p_o(cfg), pose.omega_cp, pose.r_cp_dot)
        return (Om @ v)[self.rows]


class HybridVisualTask(_VisualTask[VisualMemory]):
    """HVS (3.34–3.41): ξ_z = S_z [x_v, y_v, ln z_c], J = S_z Ω_z R_cp J_Po.

    The reference is given in [x_v (px), y_v (px), z_c (m)]; the depth row is converted to
    ln z_c here (ξ_d = ln z_d, ξ̇_d = ż_d / z_d)."""

    kind = "HVS"

    def __init__(self, name: str, estimate: GraspEstimate, camera: Camera,
                 rows: Sequence[int] = (0, 1, 2), gain: Any = 1.0,
                 reference: Reference | None = None, moving_camera: bool = False):
        self.labels = [["xv", "yv", "lnz"][r] for r in rows]
        super().__init__(name, estimate, camera, rows, gain, reference, moving_camera)

    def valid(self, meas: Measurement) -> bool:
        """HVS needs a depth too: features without a finite, positive depth are a dropout."""
        if not super().valid(meas) or meas.image is None:
            return False
        z = meas.image.depth
        return bool(np.isfinite(z) and z > 0)

    def new_memory(self, cfg: Configuration, meas: Measurement, run: RunState) -> VisualMemory:
        return VisualMemory(run.odometry(self.estimate, cfg), self._start_features(meas))

    def initial_target(self, cfg: Configuration, meas: Measurement,
                       memory: VisualMemory) -> np.ndarray:
        im = memory.image
        return np.array([im.centroid[0], im.centroid[1], im.depth])[self.rows]

    def _convert(self, v: np.ndarray, rate: np.ndarray | None = None) -> np.ndarray:
        """Reference in [px, px, m] → ξ_d (rate None) or ξ̇_d (ln z row: ż/z)."""
        out = np.array(v if rate is None else rate, dtype=float)
        for i, r in enumerate(self.rows):
            if r == 2:
                if not v[i] > 0:
                    raise ValueError(f"task '{self.name}': depth reference must be > 0, got {v[i]}")
                out[i] = np.log(v[i]) if rate is None else rate[i] / v[i]
        return out

    def target(self, t: float, reference: Reference | None = None) -> np.ndarray:
        return self._convert(self._reference(reference).value(t))

    def feedforward(self, t: float, reference: Reference | None = None) -> np.ndarray:
        ref = self._reference(reference)
        return self._convert(ref.value(t), ref.rate(t))

    def state(self, cfg: Configuration, meas: Measurement, memory: VisualMemory) -> np.ndarray:
        im = self._features(meas, memory)
        if not np.isfinite(im.depth) or im.depth <= 0:
            raise ValueError(f"task '{self.name}': depth must be finite and > 0, got {im.depth}")
        full = np.array([im.centroid[0], im.centroid[1], np.log(im.depth)])
        return full[self.rows]

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: VisualMemory) -> np.ndarray:
        im = self._features(meas, memory)
        Om = self.camera.Omega_z(im.centroid, im.depth)
        return (Om @ self._R_cp(im) @ memory.odometry.J_Po(cfg))[self.rows]

    def drift(self, cfg: Configuration, meas: Measurement, memory: VisualMemory) -> np.ndarray | None:
        """S_z Ω_z (Q(ω_cp) R_cp p_o + ṙ_cp) of (3.35) (moving_camera), else None."""
        if not self.moving_camera:
            return None
        im = self._features(meas, memory)
        return self._drift(self.camera.Omega_z(im.centroid, im.depth), im, cfg, memory)


class ImageVisualTask(_VisualTask[IBVSMemory]):
    """IBVS (3.42–3.49): ξ_v = S_v [x_v, y_v, a_v], J = S_v Ω_v R_cp J_Po with
    z_c(a_v) = z_c0 (a_v0 / a_v)^{1/2} (3.42).  z_c0 is the calibration depth at t = 0
    (``z0``; defaults to each run's first measured depth), a_v0 the area measured then."""

    kind = "IBVS"

    def __init__(self, name: str, estimate: GraspEstimate, camera: Camera,
                 rows: Sequence[int] = (0, 1, 2), gain: Any = 1.0,
                 reference: Reference | None = None, z0: float | None = None,
                 moving_camera: bool = False):
        self.labels = [["xv", "yv", "av"][r] for r in rows]
        super().__init__(name, estimate, camera, rows, gain, reference, moving_camera)
        self.z0 = z0

    def new_memory(self, cfg: Configuration, meas: Measurement, run: RunState) -> IBVSMemory:
        im = self._start_features(meas)
        if self.z0 is not None:
            z0, measured = float(self.z0), False
        else:
            if not np.isfinite(im.depth) or im.depth <= 0:
                raise ValueError(f"task '{self.name}': needs z0 (no depth measured at t=0)")
            z0, measured = float(im.depth), True
        return IBVSMemory(run.odometry(self.estimate, cfg), im, z0, float(im.area), measured)

    def initial_target(self, cfg: Configuration, meas: Measurement,
                       memory: IBVSMemory) -> np.ndarray:
        im = memory.image
        return np.array([im.centroid[0], im.centroid[1], im.area])[self.rows]

    def depth(self, area: float, memory: IBVSMemory) -> float:
        """z_c from the projected area with this run's calibration (3.42)."""
        return depth_from_area(area, memory.z0, memory.a0)

    def state(self, cfg: Configuration, meas: Measurement, memory: IBVSMemory) -> np.ndarray:
        im = self._features(meas, memory)
        return np.array([im.centroid[0], im.centroid[1], im.area])[self.rows]

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: IBVSMemory) -> np.ndarray:
        im = self._features(meas, memory)
        Om = self.camera.Omega_v(im.centroid, im.area, self.depth(im.area, memory))
        return (Om @ self._R_cp(im) @ memory.odometry.J_Po(cfg))[self.rows]

    def drift(self, cfg: Configuration, meas: Measurement, memory: IBVSMemory) -> np.ndarray | None:
        """S_v Ω_v (Q(ω_cp) R_cp p_o + ṙ_cp) of (3.43) (moving_camera), else None."""
        if not self.moving_camera:
            return None
        im = self._features(meas, memory)
        Om = self.camera.Omega_v(im.centroid, im.area, self.depth(im.area, memory))
        return self._drift(Om, im, cfg, memory)
