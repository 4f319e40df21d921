"""The camera's pose relative to the palm in every frame, from an ArUco marker fixed on the
palm (thesis future work iv: "visual pose estimation methods for estimating the extrinsic
parameters of the camera ... in the general case of relative motion between the palm and
camera frames").

:class:`PalmMarker` is the marker (dictionary, id, side, quiet zone, its pose in the palm
frame p = R_pm·m + r_pm); the renderer draws it (``RenderOptions.marker``).
:class:`MarkerPoseTracker` estimates (R_cp, r_cp) of (3.9) in each frame with the
calibration code's :func:`~multifinger.vision.calibrate.marker_extrinsics` (cv2.aruco
corners, edge-refined, IPPE_SQUARE then solvePnPRefineLM) on that one frame, and the rates
of (3.12) by finite differences of successive estimates: over the last ``window`` frames,
the least-squares slope of r_cp(t_k) gives ṙ_cp and that of the rotation vectors
log(R_cp(t_k)·R_cp(t_n)ᵀ) gives ω_cp (camera frame, Ṙ_cp = Q(ω_cp)·R_cp).  ``window = 2``
is the plain backward difference; a window of n frames averages the estimate's jitter
(its variance falls as ~12/n³ of the difference's) at the price of (n − 1)/2 frames of lag.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from ..camera import Camera
from ..errors import ConfigError
from ..measurement import CameraPose
from .calibrate import aruco_dictionary, marker_extrinsics

MM = 1e-3


@lru_cache(maxsize=8)
def _texture(dictionary: str, marker_id: int, px: int, quiet_px: int) -> np.ndarray:
    m = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), int(marker_id), int(px))
    return cv2.copyMakeBorder(m, quiet_px, quiet_px, quiet_px, quiet_px, cv2.BORDER_CONSTANT, value=255)


@dataclass(frozen=True, eq=False)
class PalmMarker:
    """An ArUco marker fixed on the palm: ``length`` is the black square's side (m),
    ``quiet`` the white border around it (a fraction of the side), (R_pm, r_pm) its pose in
    the palm frame (OpenCV's marker frame: origin at the centre, x to its right edge, y to
    its top edge, z out of its face; p = R_pm·m + r_pm, m)."""

    dictionary: str = "DICT_4X4_50"
    id: int = 0
    length: float = 0.08
    quiet: float = 0.25
    R_pm: np.ndarray = field(default_factory=lambda: np.eye(3))
    r_pm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        aruco_dictionary(self.dictionary)  # refuses an unknown name
        if not self.length > 0 or not self.quiet >= 0:
            raise ValueError(f"marker length must be > 0 m and quiet ≥ 0, got {self.length}, {self.quiet}")
        R = np.asarray(self.R_pm, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise ValueError("marker R_pm must be a rotation matrix")
        r = np.asarray(self.r_pm, dtype=float)
        if r.shape != (3,):
            raise ValueError(f"marker r_pm must be (x, y, z), got {self.r_pm!r}")
        object.__setattr__(self, "R_pm", R)
        object.__setattr__(self, "r_pm", r)

    @classmethod
    def from_config(cls, c: dict[str, Any]) -> PalmMarker:
        """From a [camera_motion.marker] table (length and r_pm in mm)."""
        kw: dict[str, Any] = {}
        for k in ("dictionary", "id", "quiet", "R_pm"):
            if k in c:
                kw[k] = c[k]
        if "length" in c:
            kw["length"] = float(c["length"]) * MM
        if "r_pm" in c:
            kw["r_pm"] = np.asarray(c["r_pm"], float) * MM
        try:
            return cls(**kw)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None

    @property
    def side(self) -> float:
        """The side of the whole printed square, quiet zone included (m)."""
        return self.length * (1.0 + 2.0 * self.quiet)

    def texture(self, px: int = 480) -> np.ndarray:
        """The printed square (uint8 grey, the marker ``px`` pixels wide plus its quiet zone);
        row 0 at the top edge (+y), column 0 at the left edge (−x)."""
        return _texture(self.dictionary, int(self.id), int(px), int(round(px * self.quiet)))


def rotation_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector φ of R = exp(Q(φ)) (|φ| < π)."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=float))
    return rvec.ravel()


class MarkerPoseTracker:
    """Per-frame camera pose from the palm marker, rates by finite differences (module doc).

    :meth:`update` takes a frame (BGR or grey) and its capture time and returns the
    :class:`~multifinger.measurement.CameraPose` (``source="marker"``); a frame without the
    marker repeats the last estimate with ``valid=False`` (None before the first one)."""

    def __init__(self, marker: PalmMarker, camera: Camera, window: int = 3, dist=None):
        if int(window) < 2:
            raise ValueError(f"rate window must be ≥ 2 frames, got {window}")
        self.marker = marker
        self.intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy, int(camera.width), int(camera.height))
        self.dist = dist
        self.window = int(window)
        self._hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=self.window)
        self.last: CameraPose | None = None
        self.misses = 0

    def reset(self) -> None:
        """Forget the history (a new run)."""
        self._hist.clear()
        self.last = None

    def estimate(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_cp, r_cp) of (3.9) from one frame (ConfigError when the marker is not found)."""
        m = self.marker
        ext = marker_extrinsics([image], self.intrinsics, self.dist, dictionary=m.dictionary,
                                marker_id=m.id, marker_length=m.length, R_pm=m.R_pm, r_pm=m.r_pm)
        return ext.R_cp, ext.r_cp

    def update(self, image: np.ndarray, t: float) -> CameraPose | None:
        """The pose in this frame (captured at t, s) and the rates over the window."""
        t = float(t)
        if self._hist and t <= self._hist[-1][0]:
            self.reset()  # time went back: a new run
        try:
            R, r = self.estimate(image)
        except ConfigError as exc:
            self.misses += 1
            if self.last is None:
                return None
            from dataclasses import replace

            self.last = replace(self.last, valid=False, reason=str(exc))
            return self.last
        self._hist.append((t, R, r))
        w, rd = self.rates()
        self.last = CameraPose(R, r, w, rd, t, "marker")
        return self.last

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(ω_cp, ṙ_cp): least-squares slopes over the window (zero with one frame)."""
        if len(self._hist) < 2:
            return np.zeros(3), np.zeros(3)
        ts = np.array([h[0] for h in self._hist])
        R_n = self._hist[-1][1]
        phi = np.array([rotation_log(h[1] @ R_n.T) for h in self._hist])
        rr = np.array([h[2] for h in self._hist])
        dt = ts - ts.mean()
        den = float(dt @ dt)
        return dt @ (phi - phi.mean(axis=0)) / den, dt @ (rr - rr.mean(axis=0)) / den
