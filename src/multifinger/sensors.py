"""Camera sensors: turn what a plant knows of the scene into :class:`ImageFeatures`.

A sensor has one method, ``measure(scene) -> ImageFeatures``.  :class:`IdealCamera` projects
the ball exactly through a :class:`~multifinger.camera.Camera` (optionally with pixel/area/
depth noise); the rendered camera of :mod:`multifinger.vision` renders RGB-D frames, applies
the Kinect v1 model (:mod:`multifinger.vision.noise`) and runs the detector instead.  Tasks only ever see the resulting ``Measurement.image``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .camera import Camera, CameraMotion
from .measurement import CameraPose, ImageFeatures


@dataclass
class Scene:
    """What a plant knows of the world at one instant (palm frame, SI units)."""

    ball_center: np.ndarray
    ball_radius: float
    R_po: np.ndarray = field(default_factory=lambda: np.eye(3))
    finger_points: list = field(default_factory=list)  # per finger: (m, 3) joint origins + tip
    t: float = 0.0


class IdealCamera:
    """Exact projection of the ball: centroid of its elliptical image, its area and the
    depth of its centre, with optional Gaussian noise (σ in px, px², m).

    ``motion`` (a :class:`~multifinger.camera.CameraMotion`): the camera moves relative to
    the palm; the ball is projected through the camera at the scene's time and the features
    carry its *true* pose and rates (``CameraPose(source="true")``): an ideal camera knows
    its own motion exactly (the rendered camera estimates it from the palm marker)."""

    def __init__(self, camera: Camera, *, sigma_px: float = 0.0, sigma_area: float = 0.0,
                 sigma_depth: float = 0.0, seed: int | None = 0, motion: CameraMotion | None = None):
        self.camera = camera
        self.motion = motion
        self.sigma_px, self.sigma_area, self.sigma_depth = sigma_px, sigma_area, sigma_depth
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def describe(self) -> dict:
        """The sensing set-up for a run's record (same keys as ``RenderedCamera.describe``)."""
        noisy = bool(self.sigma_px or self.sigma_area or self.sigma_depth)
        return {"camera": "ideal", "noise": "gaussian" if noisy else "none", "seed": self.seed,
                "noise_params": {"sigma_px": self.sigma_px, "sigma_area": self.sigma_area,
                                 "sigma_depth": self.sigma_depth} if noisy else None,
                **({} if self.motion is None else {"camera_pose": "true"})}

    def measure(self, scene: Scene) -> ImageFeatures:
        """Exact sphere image (3.1, 3.7) of the ball, plus the configured Gaussian noise."""
        if self.motion is None:
            return self._measure(self.camera, scene)
        t = float(scene.t)
        cam = self.motion.camera_at(t)
        w, rd = self.motion.rates(t)
        pose = CameraPose(cam.R_cp, cam.r_cp, w, rd, t, "true")
        return replace(self._measure(cam, scene), camera_pose=pose)

    def _measure(self, cam: Camera, scene: Scene) -> ImageFeatures:
        try:
            c, a, z = cam.sphere_image(scene.ball_center, scene.ball_radius)
        except ValueError as exc:
            return ImageFeatures.invalid(f"ball not in front of the camera: {exc}")
        if not cam.in_view(c):
            return ImageFeatures.invalid("ball outside the image")
        if self.sigma_px:
            c = c + self.rng.normal(0, self.sigma_px, 2)
        if self.sigma_area:
            a = a + self.rng.normal(0, self.sigma_area)
        if self.sigma_depth:
            z = z + self.rng.normal(0, self.sigma_depth)
        # depth reported for the ball centre (a depth sensor gives the surface; +r)
        return ImageFeatures(centroid=c, area=float(a), depth=float(z))
