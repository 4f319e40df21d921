"""Pinhole camera (3.1–3.2), depth recovery (3.5, 3.7), interaction matrices Ω_z (3.36),
Ω_v (3.44), the camera-motion terms of (3.13)–(3.14) and a camera moving relative to the
palm (:class:`CameraMotion`, thesis future work iv).

Frames: p_c = R_cp p_o + r_cp maps palm-frame points to the camera frame (3.9); image
coordinates (x_v, y_v) are in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._checks import as_matrix, as_vector, positive
from .spatial import axis_angle, skew

#: The author's Kinect RGB calibration (fα_x, fα_y, x_v0, y_v0) in px, 640×480.
KINECT_RGB = (515.0882, 516.8755, 316.0346, 269.9951)


def _depth(z: float) -> float:
    z = float(z)
    if not np.isfinite(z) or z <= 0:
        raise ValueError(f"depth z_c must be finite and > 0 (object in front of the camera), got {z!r}")
    return z


@dataclass
class Camera:
    """Intrinsics Ω (fα_x, fα_y, x_v0, y_v0) and extrinsics (R_cp, r_cp)."""

    fx: float = KINECT_RGB[0]
    fy: float = KINECT_RGB[1]
    cx: float = KINECT_RGB[2]
    cy: float = KINECT_RGB[3]
    width: int = 640
    height: int = 480
    R_cp: np.ndarray = field(default_factory=lambda: np.eye(3))
    r_cp: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        self.fx, self.fy = positive(self.fx, "fx"), positive(self.fy, "fy")
        self.cx, self.cy = (float(v) for v in as_vector([self.cx, self.cy], 2, "principal point (cx, cy)"))
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        self.R_cp = as_matrix(self.R_cp, (3, 3), "R_cp")
        if not np.allclose(self.R_cp.T @ self.R_cp, np.eye(3), atol=1e-8) or np.linalg.det(self.R_cp) < 0:
            raise ValueError("R_cp must be a rotation matrix")
        self.r_cp = as_vector(self.r_cp, 3, "r_cp")

    @property
    def Omega(self) -> np.ndarray:
        """Intrinsic matrix Ω (3.2)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_camera(self, p_o) -> np.ndarray:
        """p_c = R_cp p_o + r_cp (3.9)."""
        return self.R_cp @ as_vector(p_o, 3, "p_o") + self.r_cp

    def project_camera(self, p_c) -> tuple[np.ndarray, float]:
        """((x_v, y_v), z_c) of a camera-frame point (3.1)."""
        p = as_vector(p_c, 3, "p_c")
        z = _depth(p[2])
        return np.array([self.fx * p[0] / z + self.cx, self.fy * p[1] / z + self.cy]), z

    def project(self, p_o) -> tuple[np.ndarray, float]:
        """((x_v, y_v), z_c) of a palm-frame point."""
        return self.project_camera(self.to_camera(p_o))

    def back_project(self, p_v, z_c) -> np.ndarray:
        """Camera-frame point at pixel p_v and depth z_c."""
        pv = as_vector(p_v, 2, "p_v")
        z = _depth(z_c)
        return np.array([(pv[0] - self.cx) * z / self.fx, (pv[1] - self.cy) * z / self.fy, z])

    def log_depth_state(self, p_o) -> np.ndarray:
        """p̃_vH = [x_v, y_v, ln z_c] (3.5)."""
        pv, z = self.project(p_o)
        return np.array([pv[0], pv[1], np.log(z)])

    def Omega_z(self, p_v, z_c) -> np.ndarray:
        """HVS interaction matrix Ω_z (3.36): d[x_v, y_v, ln z_c]/dt = Ω_z ṗ_c."""
        pv = as_vector(p_v, 2, "p_v")
        z = _depth(z_c)
        return np.array(
            [[self.fx, 0.0, self.cx - pv[0]], [0.0, self.fy, self.cy - pv[1]], [0.0, 0.0, 1.0]]
        ) / z

    def Omega_v(self, p_v, a_v, z_c) -> np.ndarray:
        """IBVS interaction matrix Ω_v (3.44): d[x_v, y_v, a_v]/dt = Ω_v ṗ_c."""
        pv = as_vector(p_v, 2, "p_v")
        a = positive(a_v, "projected area a_v")
        z = _depth(z_c)
        return np.array(
            [[self.fx, 0.0, self.cx - pv[0]], [0.0, self.fy, self.cy - pv[1]], [0.0, 0.0, -2.0 * a]]
        ) / z

    def sphere_image(self, p_o, radius: float) -> tuple[np.ndarray, float, float]:
        """Exact image of a sphere (centre p_o in the palm frame): the centroid of its
        elliptical outline (px), its area (px²) and the centre depth z_c (m)."""
        c = self.to_camera(p_o)
        r = positive(radius, "ball radius")
        z = _depth(c[2])
        if z <= r:
            raise ValueError(f"ball (radius {r} m) is not entirely in front of the camera (z_c = {z} m)")
        k = c @ c - r * r
        # cone q·Qq ≥ 0 with Q = c cᵀ − k I, intersected with the normalised plane z = 1
        P = k * np.eye(2) - np.outer(c[:2], c[:2])  # −A, positive definite
        b = c[2] * c[:2]
        e = c[2] ** 2 - k
        w0 = np.linalg.solve(P, b)
        rhs = w0 @ P @ w0 + e
        area_n = np.pi * rhs / np.sqrt(np.linalg.det(P))
        centroid = np.array([self.fx * w0[0] + self.cx, self.fy * w0[1] + self.cy])
        return centroid, float(area_n * self.fx * self.fy), z

    def in_view(self, p_v) -> bool:
        pv = np.asarray(p_v, dtype=float)
        return bool(0 <= pv[0] < self.width and 0 <= pv[1] < self.height)


def depth_from_area(a_v: float, z0: float, a0: float) -> float:
    """z_c = z_0 (a_0 / a_v)^{1/2} (3.7, 3.42)."""
    return _depth(z0) * np.sqrt(positive(a0, "reference area a_0") / positive(a_v, "projected area a_v"))


def area_from_depth(z_c: float, z0: float, a0: float) -> float:
    """a_v = a_0 (z_0 / z_c)² — the inverse of (3.7)."""
    return positive(a0, "reference area a_0") * (_depth(z0) / _depth(z_c)) ** 2


def camera_point_velocity(R_cp, p_o, p_o_dot, omega_cp=None, r_cp_dot=None) -> np.ndarray:
    """ṗ_c = R_cp ṗ_o + S(ω_cp) R_cp p_o + ṙ_cp (3.10, 3.12, 3.13)."""
    R = as_matrix(R_cp, (3, 3), "R_cp")
    v = R @ as_vector(p_o_dot, 3, "p_o_dot")
    if omega_cp is not None:
        v = v + skew(omega_cp) @ R @ as_vector(p_o, 3, "p_o")
    if r_cp_dot is not None:
        v = v + as_vector(r_cp_dot, 3, "r_cp_dot")
    return v


def camera_motion_term(R_cp, p_o, omega_cp, r_cp_dot) -> np.ndarray:
    """Q(ω_cp)·R_cp·p_o + ṙ_cp: the camera-frame velocity of the palm point p_o that the
    camera's own motion causes — the bracket of (3.35) and (3.43) without R_cp J_Po θ̇_a."""
    R = as_matrix(R_cp, (3, 3), "R_cp")
    w = as_vector(omega_cp, 3, "omega_cp")
    return np.cross(w, R @ as_vector(p_o, 3, "p_o")) + as_vector(r_cp_dot, 3, "r_cp_dot")


def camera_angular_velocity(R_cp, omega_o, omega_cp=None) -> np.ndarray:
    """ω_c = R_cp ω_o + ω_cp (3.11, 3.14)."""
    w = as_matrix(R_cp, (3, 3), "R_cp") @ as_vector(omega_o, 3, "omega_o")
    return w if omega_cp is None else w + as_vector(omega_cp, 3, "omega_cp")


@dataclass(frozen=True)
class CameraMotion:
    """A camera moving relative to the palm (a swaying tripod; future work iv), closed form.

    The optical centre, in the palm frame, swings c(t) = c_0 + a·sin(ω t + φ) (``amplitude``
    a in m, palm axes); the camera turns about its own centre by θ(t) = θ_a·sin(ω_r t + φ_r)
    about ``rot_axis`` k (camera axes): R_cp(t) = exp(θ(t)·Q(k))·R_cp0, r_cp(t) = −R_cp(t)·c(t)
    (3.9), with (R_cp0, c_0 = −R_cp0ᵀ r_cp0) the ``base`` camera's pose (the pose at t = 0
    when both phases are 0).  Rates (3.12): ω_cp = θ̇·k (camera frame), ṙ_cp = −Q(ω_cp)·R_cp·c
    − R_cp·ċ."""

    base: Camera
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega: float = 0.0
    phase: float = 0.0
    rot_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    rot_amplitude: float = 0.0
    rot_omega: float = 0.0
    rot_phase: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "amplitude", as_vector(self.amplitude, 3, "camera motion amplitude"))
        k = as_vector(self.rot_axis, 3, "camera motion rot_axis")
        if not np.linalg.norm(k) > 0:
            raise ValueError("camera motion rot_axis must be non-zero")
        object.__setattr__(self, "rot_axis", k / np.linalg.norm(k))
        for name in ("omega", "phase", "rot_amplitude", "rot_omega", "rot_phase"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise ValueError(f"camera motion {name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)

    @property
    def center0(self) -> np.ndarray:
        """c_0: the base camera's optical centre in the palm frame (m)."""
        return -self.base.R_cp.T @ self.base.r_cp

    def _theta(self, t: float) -> tuple[float, float]:
        a = self.rot_omega * float(t) + self.rot_phase
        return self.rot_amplitude * np.sin(a), self.rot_amplitude * self.rot_omega * np.cos(a)

    def _centre(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        a = self.omega * float(t) + self.phase
        return self.center0 + self.amplitude * np.sin(a), self.amplitude * self.omega * np.cos(a)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_cp(t), r_cp(t)) (3.9)."""
        th, _ = self._theta(t)
        R = axis_angle(self.rot_axis, th) @ self.base.R_cp
        c, _ = self._centre(t)
        return R, -R @ c

    def rates(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(ω_cp(t), ṙ_cp(t)): Ṙ_cp = Q(ω_cp) R_cp (3.12) and the derivative of r_cp."""
        _, thd = self._theta(t)
        w = thd * self.rot_axis
        R, _ = self.pose(t)
        c, cd = self._centre(t)
        return w, -np.cross(w, R @ c) - R @ cd

    def camera_at(self, t: float) -> Camera:
        """The base camera (its intrinsics) at the pose of time t."""
        R, r = self.pose(t)
        b = self.base
        return Camera(b.fx, b.fy, b.cx, b.cy, b.width, b.height, R, r)


# ------------------------------------------------------------------ N cameras at once
def _depths(z) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    bad = ~(np.isfinite(z) & (z > 0))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"depth z_c must be finite and > 0 (object in front of the camera), "
                         f"got {z[i]!r} in trial {i}")
    return z


class CameraBatch:
    """N pinhole cameras (3.1–3.2): intrinsics fx, fy, cx, cy (N,) and extrinsics
    R_cp (N, 3, 3), r_cp (N, 3); every method of :class:`Camera` on (N, …) arrays."""

    def __init__(self, fx, fy, cx, cy, R_cp, r_cp, width: int = 640, height: int = 480):
        self.fx, self.fy, self.cx, self.cy = (np.array(v, dtype=float) for v in (fx, fy, cx, cy))
        N = self.fx.shape[0] if self.fx.ndim == 1 else -1
        for name, v in (("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)):
            if v.shape != (N,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be a finite (N,) array, got shape {v.shape}")
        if np.any(self.fx <= 0) or np.any(self.fy <= 0):
            raise ValueError("fx and fy must be > 0")
        self.R_cp = np.array(R_cp, dtype=float)
        self.r_cp = np.array(r_cp, dtype=float)
        if self.R_cp.shape != (N, 3, 3) or self.r_cp.shape != (N, 3):
            raise ValueError(f"R_cp must be ({N}, 3, 3) and r_cp ({N}, 3), got {self.R_cp.shape}, {self.r_cp.shape}")
        ortho = np.abs(self.R_cp.transpose(0, 2, 1) @ self.R_cp - np.eye(3)).max(axis=(1, 2)) <= 1e-8
        if not (np.all(np.isfinite(self.R_cp)) and ortho.all() and np.all(np.linalg.det(self.R_cp) > 0)):
            raise ValueError("R_cp must be rotation matrices")
        if not np.all(np.isfinite(self.r_cp)):
            raise ValueError("r_cp contains NaN or inf")
        self.width, self.height = int(width), int(height)

    @classmethod
    def from_cameras(cls, cams) -> CameraBatch:
        """The batch of single cameras (one image size)."""
        cams = list(cams)
        if len({(c.width, c.height) for c in cams}) > 1:
            raise ValueError("CameraBatch.from_cameras: the cameras must share one image size")
        return cls([c.fx for c in cams], [c.fy for c in cams], [c.cx for c in cams],
                   [c.cy for c in cams], np.stack([c.R_cp for c in cams]),
                   np.stack([c.r_cp for c in cams]), cams[0].width, cams[0].height)

    @classmethod
    def repeat(cls, cam: Camera, N: int) -> CameraBatch:
        """N copies of one camera."""
        return cls(np.full(N, cam.fx), np.full(N, cam.fy), np.full(N, cam.cx), np.full(N, cam.cy),
                   np.broadcast_to(cam.R_cp, (N, 3, 3)), np.broadcast_to(cam.r_cp, (N, 3)),
                   cam.width, cam.height)

    @property
    def N(self) -> int:
        return self.fx.shape[0]

    def __len__(self) -> int:
        return self.N

    def __getitem__(self, i: int) -> Camera:
        """The single camera of trial ``i``."""
        return Camera(self.fx[i], self.fy[i], self.cx[i], self.cy[i], self.width, self.height,
                      self.R_cp[i], self.r_cp[i])

    @property
    def Omega(self) -> np.ndarray:
        """Intrinsic matrices Ω per trial (N, 3, 3) (3.2)."""
        O = np.zeros((self.N, 3, 3))
        O[:, 0, 0], O[:, 0, 2], O[:, 1, 1], O[:, 1, 2], O[:, 2, 2] = self.fx, self.cx, self.fy, self.cy, 1.0
        return O

    def to_camera(self, p_o) -> np.ndarray:
        """p_c = R_cp p_o + r_cp per trial (N, 3) (3.9)."""
        p = np.asarray(p_o, dtype=float)
        return (self.R_cp @ p[..., None])[..., 0] + self.r_cp

    def project_camera(self, p_c) -> tuple[np.ndarray, np.ndarray]:
        """((x_v, y_v) (N, 2), z_c (N,)) of camera-frame points (3.1)."""
        p = np.asarray(p_c, dtype=float)
        z = _depths(p[:, 2])
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1), z

    def project(self, p_o) -> tuple[np.ndarray, np.ndarray]:
        """((x_v, y_v), z_c) of palm-frame points per trial."""
        return self.project_camera(self.to_camera(p_o))

    def back_project(self, p_v, z_c) -> np.ndarray:
        """Camera-frame points at pixels p_v (N, 2) and depths z_c (N,)."""
        pv = np.asarray(p_v, dtype=float)
        z = _depths(z_c)
        return np.stack([(pv[:, 0] - self.cx) * z / self.fx, (pv[:, 1] - self.cy) * z / self.fy, z], axis=1)

    def log_depth_state(self, p_o) -> np.ndarray:
        """p̃_vH = [x_v, y_v, ln z_c] per trial (N, 3) (3.5)."""
        pv, z = self.project(p_o)
        return np.column_stack([pv, np.log(z)])

    def _interaction(self, p_v, z_c, last) -> np.ndarray:
        pv = np.asarray(p_v, dtype=float)
        z = _depths(z_c)
        O = np.zeros((self.N, 3, 3))
        O[:, 0, 0], O[:, 0, 2] = self.fx / z, (self.cx - pv[:, 0]) / z
        O[:, 1, 1], O[:, 1, 2] = self.fy / z, (self.cy - pv[:, 1]) / z
        O[:, 2, 2] = last / z
        return O

    def Omega_z(self, p_v, z_c) -> np.ndarray:
        """HVS interaction matrices Ω_z per trial (N, 3, 3) (3.36)."""
        return self._interaction(p_v, z_c, 1.0)

    def Omega_v(self, p_v, a_v, z_c) -> np.ndarray:
        """IBVS interaction matrices Ω_v per trial (N, 3, 3) (3.44)."""
        a = np.asarray(a_v, dtype=float)
        if not np.all(np.isfinite(a) & (a > 0)):
            raise ValueError("projected area a_v must be finite and > 0")
        return self._interaction(p_v, z_c, -2.0 * a)

    def sphere_image(self, p_o, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact images of spheres (centres p_o (N, 3), radii (N,) or one): centroids (N, 2)
        px, areas (N,) px² and centre depths (N,) m, as :meth:`Camera.sphere_image`."""
        c = self.to_camera(p_o)
        r = np.broadcast_to(np.asarray(radius, dtype=float), (self.N,))
        if not np.all(np.isfinite(r) & (r > 0)):
            raise ValueError("ball radius must be finite and > 0")
        z = _depths(c[:, 2])
        if np.any(z <= r):
            i = int(np.argmax(z <= r))
            raise ValueError(f"ball (radius {r[i]} m) is not entirely in front of the camera "
                             f"(z_c = {z[i]} m) in trial {i}")
        k = np.einsum("ni,ni->n", c, c) - r * r
        P = k[:, None, None] * np.eye(2) - c[:, :2, None] * c[:, None, :2]
        b = c[:, 2:3] * c[:, :2]
        e = c[:, 2] ** 2 - k
        w0 = np.linalg.solve(P, b[..., None])[..., 0]
        rhs = np.einsum("ni,nij,nj->n", w0, P, w0) + e
        area_n = np.pi * rhs / np.sqrt(np.linalg.det(P))
        centroid = np.stack([self.fx * w0[:, 0] + self.cx, self.fy * w0[:, 1] + self.cy], axis=1)
        return centroid, area_n * self.fx * self.fy, z

    def in_view(self, p_v) -> np.ndarray:
        """Per trial: the pixel lies inside the image."""
        pv = np.asarray(p_v, dtype=float)
        return (0 <= pv[:, 0]) & (pv[:, 0] < self.width) & (0 <= pv[:, 1]) & (pv[:, 1] < self.height)
