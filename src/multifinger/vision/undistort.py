"""Lens distortion removed from a source's frames before detection (``[camera] dist``).

The image features of (3.10)–(3.13) are those of a pinhole camera.  A real lens bends the
rays: OpenCV's Brown–Conrady model maps a pinhole (normalised) point (x, y) to
x_d = x(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²) (and y alike), r² = x² + y²,
with the coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, τx, τy]]]]) that
``multifinger calibrate intrinsics`` writes as ``dist``.

Choice: the whole frame is undistorted (a remap precomputed once, cv2.initUndistortRectifyMap
with the same camera matrix, so the output is the pinhole image of the [camera] intrinsics),
not the detected points.  Everything the detector measures — the blob's centroid, its area
(3.13), the depth window at the centroid, the contour of the sphere fit, the occlusion
test — is then measured in the pinhole image the tasks' interaction matrices assume;
undistorting only the centroid would leave the area and the contour in the distorted image.
Colour is interpolated bilinearly; depth (registered to the colour, so distorted by the same
lens) by the nearest pixel, so that no depth mixes the ball with the background at its edge
and holes stay NaN.  Pixels whose source falls outside the frame are black / NaN.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..camera import Camera
from ..errors import ConfigError

#: the numbers of coefficients OpenCV's distortion models take
DIST_LENGTHS = (4, 5, 8, 12, 14)


def check_dist(dist: Sequence[float], where: str = "camera.dist") -> np.ndarray:
    """The distortion coefficients as a float array; a ConfigError unless 4, 5, 8, 12 or 14
    finite numbers."""
    d = np.asarray(dist, dtype=float).reshape(-1)
    if d.size not in DIST_LENGTHS or not np.all(np.isfinite(d)):
        raise ConfigError(f"{where}: OpenCV distortion coefficients are 4, 5, 8, 12 or 14 finite "
                          f"numbers (k1, k2, p1, p2[, k3, ...]), got {list(np.atleast_1d(dist))}")
    return d


class Undistorter:
    """``undistort(rgb, depth) -> (rgb, depth)``: a frame of ``camera``'s size taken through
    a lens with coefficients ``dist`` → the pinhole frame of the same intrinsics."""

    def __init__(self, camera: Camera, dist: Sequence[float]):
        import cv2

        self.dist = check_dist(dist)
        self.camera = camera
        self.K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]],
                          dtype=float)
        self.size = (int(camera.width), int(camera.height))
        self.map1, self.map2 = cv2.initUndistortRectifyMap(self.K, self.dist, None, self.K,
                                                           self.size, cv2.CV_32FC1)

    @property
    def active(self) -> bool:
        """False when every coefficient is zero (the frame is passed through untouched)."""
        return bool(np.any(self.dist != 0.0))

    def __call__(self, rgb: np.ndarray, depth: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The undistorted (rgb, depth); a ConfigError if the frame is not the camera's size."""
        import cv2

        if not self.active:
            return rgb, depth
        H, W = rgb.shape[:2]
        if (W, H) != self.size:
            raise ConfigError(f"camera.dist: the frame is {W}×{H} px but the [camera] intrinsics "
                              f"are for {self.size[0]}×{self.size[1]}: cannot undistort")
        out = cv2.remap(rgb, self.map1, self.map2, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        d = None
        if depth is not None:
            d = cv2.remap(np.ascontiguousarray(depth, dtype=np.float32), self.map1, self.map2,
                          cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=float("nan")).astype(depth.dtype, copy=False)
        return out, d

    def describe(self) -> dict:
        """The coefficients applied."""
        return {"dist": self.dist.tolist(), "method": "frame remap (cv2.initUndistortRectifyMap)"}
