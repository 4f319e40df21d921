"""Grasp selection for the Robotiq 3F (thesis future work ii): enumerate feasible fingertip
grasps of an object, score each by manipulability and stability, rank them (docs/force.md §4).

A candidate is a scissor setting (the gripper's modes, thesis §2.6.3: basic, pinch, wide)
and an object pose in the palm frame.  Closing each finger from open along its motor until
its fingertip p_k touches the surface (as the thesis's grasping routine of 4.2.3 does for the
ball) gives θ_a and the contact points.  Feasible: the object clears the palm and the open
hand, every finger touches with its fingertip (its pad no more than ``penetration`` inside
the object, its other phalanges clear of it), each pad faces the surface (the fingertip
closes within 60° of the inward normal), and the grasp is force closure.

Scores:

* manipulability: the object Jacobian J_o = G_o J_h (2.29) of the grasp, point contacts with
  friction; its position rows J_Po (3 × 4) give the manipulability ellipsoid (Yoshikawa),
  reported as its mean semi-axis w = det(J_Po J_Poᵀ)^{1/6} = (σ_1 σ_2 σ_3)^{1/3} (m/rad: the
  volume as a length, so that it weighs like the one-dimensional ε), and its least
  semi-axis σ_min(J_Po);
* stability: the Ferrari–Canny ε of the contacts (:mod:`.epsilon`) with friction μ, torques
  over the object's bounding radius;
* score = √(ε/ε_max · w/w_max) over the candidates (both normalised to the best one), 0
  without force closure.  Ranked by score, best first;
* robustness: the best grasps are scored again by their worst case over positioning errors
  (the object ±3 mm off along each palm axis, the fingers closed again): ε and w their least
  values, 0 if the grasp fails at one of those poses.  A grasp that holds only where it was
  planned ranks below one that survives the error the arm makes bringing the hand there.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from ..errors import GraspError
from ..grasp import Grasp
from ..model.hand import HandModel
from ..spatial import R_x, R_y, R_z
from .epsilon import grasp_epsilon
from .shapes import ObjectShape

#: scissor angle (rad) of each grasping mode: the positions the emulated gripper settles to
#: (bytes 137, 220, 30; the manual's status examples show 0x89 in basic mode) through the
#: thesis's §4.1 map θ_S = −0.0023 a + 0.3110
MODES: dict[str, float] = {"basic": -0.0041, "pinch": -0.195, "wide": 0.242}
#: scissor angles tried per mode (the mode's own and two either side, individual control of
#: the scissor, rICS), rad
MODE_SCISSORS: dict[str, tuple[float, ...]] = {
    "basic": (-0.06, -0.0041, 0.06),
    "pinch": (-0.25, -0.195, -0.152),
    "wide": (0.18, 0.242, 0.30),
}
#: z of the palm's upper face (m), as in the MuJoCo scene
PALM_TOP = -0.008


@dataclass
class Candidate:
    """One feasible grasp: motor angles, mode, object pose, contacts (palm frame) and scores."""

    theta_a: np.ndarray
    mode: str
    center: np.ndarray
    R: np.ndarray
    contacts: np.ndarray  # (n, 3) palm frame, m
    normals: np.ndarray  # (n, 3) inward unit normals, palm frame
    manipulability: float
    sigma_min: float
    epsilon: float
    score: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def grasp(self, contacts: str = "point") -> Grasp:
        """The :class:`~multifinger.grasp.Grasp` of these contacts (object frame F_o)."""
        return Grasp.from_contacts(self.contacts, self.center, self.R, contacts=contacts)

    def as_dict(self) -> dict[str, Any]:
        """The JSON record (``grasp plan --json``)."""
        return {"theta_a": [float(v) for v in self.theta_a], "mode": self.mode,
                "contacts": [[float(v) for v in p] for p in self.contacts],
                "score": float(self.score), "manipulability": float(self.manipulability),
                "epsilon": float(self.epsilon), "sigma_min": float(self.sigma_min),
                "center": [float(v) for v in self.center],
                "rpy": [float(v) for v in _rpy(self.R)]}


def _rpy(R: np.ndarray) -> np.ndarray:
    from ..spatial import R_to_rpy

    return R_to_rpy(R)


def pose_matrix(rpy: ArrayLike) -> np.ndarray:
    """R = R_z(yaw) R_y(pitch) R_x(roll) of roll, pitch, yaw (rad)."""
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=float).reshape(3))
    return R_z(y) @ R_y(p) @ R_x(r)


def _gap(shape: ObjectShape, c: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    return shape.sdf((np.asarray(p) - c) @ R)


def _finger_min_gap(shape: ObjectShape, c: np.ndarray, R: np.ndarray, pts: np.ndarray,
                    distal: bool = True) -> float:
    """Least signed distance of the finger's kinematic line (sampled) to the object; with
    ``distal`` False, of every segment but the distal phalanx (the pad)."""
    out = np.inf
    segs = list(zip(pts[:-1], pts[1:], strict=False))
    if not distal:
        segs = segs[:-1]
    s = np.linspace(0.0, 1.0, 16)
    for a, b in segs:
        q = a[None, :] + s[:, None] * (b - a)[None, :]
        out = min(out, float(np.min(_gap(shape, c, R, q))))
    return out


class FingerPaths:
    """Each finger's fingertip path as its motor closes from open, the scissor fixed: a grid
    of motor angles and the tips there (independent of the object, so computed once per
    scissor setting and shared by every pose tried)."""

    def __init__(self, hand: HandModel, scissor: float, samples: int = 240):
        lo, hi = hand.motor_lower, hand.motor_upper
        if hand.n_m != 4 or hand.n != 3:
            raise GraspError("grasp planning drives a Robotiq 3F (three fingers, a scissor motor)")
        if not lo[3] <= scissor <= hi[3]:
            raise GraspError(f"scissor angle {scissor} outside [{lo[3]:.4f}, {hi[3]:.4f}]")
        self.hand, self.scissor = hand, float(scissor)
        self.grid = np.linspace(lo[0], hi[0], samples)
        tips = np.empty((3, samples, 3))
        for i, g in enumerate(self.grid):
            P = hand.configuration(np.array([g, g, g, scissor])).fingertip_positions
            tips[:, i] = P
        self.tips = tips
        open_cfg = hand.configuration(np.array([lo[0]] * 3 + [scissor]), policy="clip")
        self.open_points = [np.asarray(pts) for pts in open_cfg.finger_points]

    def theta(self, k: int, tk: float) -> np.ndarray:
        """θ_a with finger k's motor at tk and the others open."""
        th = np.array([self.grid[0]] * 3 + [self.scissor])
        th[k] = tk
        return th


def close_on_shape(hand: HandModel, shape: ObjectShape, center: ArrayLike, R: ArrayLike | None,
                   scissor: float, *, samples: int = 240, penetration: float = 0.003,
                   clearance: float = 0.0005, min_facing: float = 0.5,
                   paths: FingerPaths | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Close every Robotiq finger from open until its fingertip touches the object (the
    4.2.3 routine for any shape): (θ_a, contact points (n × 3), inward normals (n × 3)),
    palm frame.  GraspError if a finger misses or starts inside, if its distal phalanx (the
    pad) would be more than ``penetration`` m inside the object, or another phalanx less
    than ``clearance`` m from it (a fingertip grasp, not an encompassing one), or if a
    fingertip's closing motion ∂p_k/∂θ_k makes a cosine below ``min_facing`` with the inward
    normal (the pad must face the surface, not slide along it).
    ``paths``: the fingertip paths of this scissor setting (:class:`FingerPaths`), if known."""
    c = np.asarray(center, dtype=float).reshape(3)
    Rm = np.eye(3) if R is None else np.asarray(R, dtype=float)
    fp = paths if paths is not None else FingerPaths(hand, scissor, samples)
    if abs(fp.scissor - scissor) > 1e-12:
        raise ValueError(f"finger paths of scissor {fp.scissor} given for scissor {scissor}")
    theta = np.array([fp.grid[0]] * 3 + [scissor], dtype=float)

    def gap(k: int, tk: float) -> float:
        th = fp.theta(k, tk)
        return float(_gap(shape, c, Rm, hand.configuration(th).fingertip_positions[k]))

    for k in range(3):
        vals = _gap(shape, c, Rm, fp.tips[k])
        if vals[0] <= 0:
            raise GraspError(f"finger {k + 1} starts inside the object (it does not fit the open hand)")
        inside = np.nonzero(vals <= 0)[0]
        if inside.size == 0:
            raise GraspError(f"finger {k + 1} never touches the object (closest {vals.min() * 1e3:.1f} mm)")
        idx = int(inside[0])
        theta[k] = brentq(lambda x, k=k: gap(k, x), fp.grid[idx - 1], fp.grid[idx], xtol=1e-12)
    cfg = hand.configuration(theta)
    P = cfg.fingertip_positions.copy()
    for k, pts in enumerate(cfg.finger_points):
        g = _finger_min_gap(shape, c, Rm, np.asarray(pts), distal=True)
        if g < -penetration:
            raise GraspError(f"finger {k + 1}: its pad would be {-g * 1e3:.1f} mm inside the "
                             "object before its fingertip touches")
        g = _finger_min_gap(shape, c, Rm, np.asarray(pts), distal=False)
        if g < clearance:
            raise GraspError(f"finger {k + 1}: a proximal phalanx comes {g * 1e3:.1f} mm from the "
                             "object (not a fingertip grasp)")
    normals = np.array([-(Rm @ shape.normal(Rm.T @ (p - c))) for p in P])
    for k in range(3):  # the pad faces the object: it closes into the surface, not along it
        v = cfg.J_F[k][:3, k]
        cos = float(v @ normals[k]) / max(float(np.linalg.norm(v)), 1e-12)
        if cos < min_facing:
            raise GraspError(f"finger {k + 1} closes at {np.degrees(np.arccos(np.clip(cos, -1, 1))):.0f}° "
                             "to the surface normal: its pad does not face the object")
    return theta, P, normals


def _fits(shape: ObjectShape, c: np.ndarray, R: np.ndarray, paths: FingerPaths) -> bool:
    """The object clears the palm and the open hand (at the scissor setting of ``paths``)."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * shape.half
    if shape.kind == "sphere":
        low = c[2] - shape.radius
    elif shape.kind == "cylinder":
        ax = R[:, 2]
        low = c[2] - abs(ax[2]) * 0.5 * shape.height - shape.radius * np.sqrt(max(0.0, 1 - ax[2] ** 2))
    else:
        low = float((corners @ R.T + c)[:, 2].min())
    if low < PALM_TOP + 1e-3:
        return False
    return all(_finger_min_gap(shape, c, R, pts) > 0 for pts in paths.open_points)


def score_grasp(hand: HandModel, shape: ObjectShape, theta_a: np.ndarray, center: np.ndarray,
                R: np.ndarray, contacts: np.ndarray, normals: np.ndarray, mu: float,
                edges: int = 8) -> tuple[float, float, float]:
    """(manipulability det(J_Po J_Poᵀ)^{1/6}, σ_min(J_Po), Ferrari–Canny ε) of one grasp."""
    grasp = Grasp.from_contacts(contacts, center, R, contacts="point")
    J = grasp.J_Po(hand.configuration(theta_a))
    s = np.linalg.svd(J, compute_uv=False)
    w = float(np.prod(s) ** (1.0 / len(s)))
    eps = grasp_epsilon(contacts, normals, mu, center, m=edges, torque_scale=shape.bounding_radius)
    return w, float(s[-1]), eps


def default_poses(shape: ObjectShape) -> list[tuple[np.ndarray, np.ndarray]]:
    """Object poses to try when none is given: centres at heights above the palm and a few
    lateral offsets (y, towards finger A), orientations per shape (cylinder axis along x, y
    or z; box edges along the palm axes, each face down, yawed 0 or 45°)."""
    if shape.kind == "sphere":
        rots = [np.eye(3)]
    elif shape.kind == "cylinder":
        rots = [np.eye(3), R_x(np.pi / 2), R_y(np.pi / 2)]
    else:
        rots = [Rz @ Rb for Rb in (np.eye(3), R_x(np.pi / 2), R_y(np.pi / 2))
                for Rz in (np.eye(3), R_z(np.pi / 4))]
    out = []
    for R in rots:
        # lowest height at which the object clears the palm face by 2 mm
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * shape.half
        if shape.kind == "sphere":
            depth = shape.radius
        elif shape.kind == "cylinder":
            ax = R[:, 2]
            depth = abs(ax[2]) * 0.5 * shape.height + shape.radius * np.sqrt(max(0.0, 1 - ax[2] ** 2))
        else:
            depth = float(-(corners @ R.T)[:, 2].min())
        z0 = PALM_TOP + depth + 0.002
        for z in z0 + np.arange(0.0, 0.16, 0.01):
            for y in (-0.02, -0.01, 0.0, 0.01):
                out.append((np.array([0.0, y, z]), R))
    return out


def plan_grasps(hand: HandModel, shape: ObjectShape, *,
                poses: Iterable[tuple[ArrayLike, ArrayLike]] | None = None, mu: float = 0.5,
                modes: Sequence[str] = ("basic", "pinch", "wide"), edges: int = 8,
                scissors: dict[str, Sequence[float]] | None = None, robust: float = 0.003,
                robust_top: int = 40, travel: Sequence[ArrayLike] = ()) -> list[Candidate]:
    """Every feasible grasp of ``shape`` (module docs), ranked by score, best first.
    ``poses``: (centre, R) pairs in the palm frame (default :func:`default_poses`).
    ``robust`` (m, 0: off): the best ``robust_top`` grasps are scored by their worst case
    over positioning errors of ±``robust`` along each axis (:func:`_robustify`), and rank
    before the others.  ``travel``: displacements of the object (m, palm frame) the task
    will move it through, e.g. the 4.2.3 sinusoid's ±25 mm in y; the same worst case
    covers the object there too (the fingers closed again at each)."""
    if hand.name != "robotiq3f":
        raise GraspError(f"grasp planning enumerates Robotiq 3F grasps; this hand is {hand.name}")
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise ValueError(f"unknown grasping mode(s) {bad}; valid: {sorted(MODES)}")
    table = dict(MODE_SCISSORS) if scissors is None else {m: tuple(scissors[m]) for m in modes}
    pose_list = default_poses(shape) if poses is None else [
        (np.asarray(c, dtype=float).reshape(3), np.asarray(R, dtype=float).reshape(3, 3))
        for c, R in poses]
    out: list[Candidate] = []
    paths = {sc: FingerPaths(hand, sc) for mode in modes for sc in table[mode]}
    for c, R in pose_list:
        for mode in modes:
            for sc in table[mode]:
                if not _fits(shape, c, R, paths[sc]):
                    continue
                try:
                    th, P, N = close_on_shape(hand, shape, c, R, sc, paths=paths[sc])
                except GraspError:
                    continue
                if any(np.allclose(th, o.theta_a, atol=1e-9) and np.allclose(c, o.center, atol=1e-9)
                       for o in out):
                    continue  # the same grasp (a symmetry of the shape)
                w, smin, eps = score_grasp(hand, shape, th, c, R, P, N, mu, edges)
                if eps <= 0:
                    continue
                out.append(Candidate(th, mode, c.copy(), R.copy(), P, N, w, smin, eps,
                                     extra={"scissor": float(sc)}))
    _rank(out)
    moves = [np.asarray(v, dtype=float).reshape(3) for v in travel]
    if (robust > 0 or moves) and out:
        for cd in out[:robust_top]:
            _robustify(hand, shape, cd, paths[cd.extra["scissor"]], mu, edges, robust, moves)
        for cd in out[robust_top:]:  # not examined: ranked after every examined grasp
            cd.extra["robust"] = None
            cd.epsilon, cd.manipulability = 0.0, 0.0
        _rank(out)
    return out


def _rank(out: list[Candidate]) -> None:
    """score = √(ε/ε_max · w/w_max) over the candidates; sort best first."""
    if out:
        e_max = max(cd.epsilon for cd in out) or 1.0
        w_max = max(cd.manipulability for cd in out) or 1.0
        for cd in out:
            cd.score = float(np.sqrt((cd.epsilon / e_max) * (cd.manipulability / w_max)))
    out.sort(key=lambda cd: -cd.score)


def _robustify(hand: HandModel, shape: ObjectShape, cd: Candidate, paths: FingerPaths, mu: float,
               edges: int, d: float, travel: Sequence[np.ndarray] = ()) -> None:
    """Worst case of a grasp over positioning errors: the object displaced by ±d along each
    palm axis (d > 0), and by each ``travel`` displacement, the fingers closed again at the
    same scissor; ε and w become their least values over these poses and the nominal one,
    0 if any of them is infeasible (``extra["nominal"]`` keeps the nominal ones)."""
    cd.extra["nominal"] = {"epsilon": cd.epsilon, "manipulability": cd.manipulability,
                           "sigma_min": cd.sigma_min}
    eps, w = cd.epsilon, cd.manipulability
    groups = ([[sgn * d * np.eye(3)[ax] for sgn in (-1.0, 1.0)] for ax in range(3)]
              if d > 0 else [])
    groups += [[np.asarray(v, dtype=float)] for v in travel]
    for group in groups:
        for delta in group:
            c = cd.center + delta
            if not _fits(shape, c, cd.R, paths):
                eps = w = 0.0
                break
            try:
                th, P, N = close_on_shape(hand, shape, c, cd.R, paths.scissor, paths=paths)
            except GraspError:
                eps = w = 0.0
                break
            wi, _, ei = score_grasp(hand, shape, th, c, cd.R, P, N, mu, edges)
            eps, w = min(eps, ei), min(w, wi)
        if eps == 0.0:
            break
    cd.epsilon, cd.manipulability = float(eps), float(w)
    cd.extra["robust"] = d
    if len(travel):
        cd.extra["travel"] = [np.asarray(v, dtype=float).tolist() for v in travel]
