"""What a plant reports each step: :class:`Measurement`, with the camera's
:class:`ImageFeatures` and the fingers' :class:`ContactForces`.  A bottom layer: plants, sensors, vision and control all read these
types, and this module imports none of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraPose:
    """The camera's pose relative to the palm in one frame and its rates (3.9, 3.12):
    p_c = R_cp·p + r_cp, Ṙ_cp = Q(ω_cp)·R_cp (ω_cp in the camera frame, rad/s), ṙ_cp (m/s).

    ``t`` is the frame's capture time (s); ``source`` says where it came from (``"marker"``:
    the palm marker's pose estimated in the frame, rates by finite differences of successive
    estimates; ``"true"``: the known camera motion, as an ideal camera reports it).
    ``valid`` is False when this frame gave no estimate (the last valid one is repeated
    with ``reason`` saying why)."""

    R_cp: np.ndarray
    r_cp: np.ndarray
    omega_cp: np.ndarray
    r_cp_dot: np.ndarray
    t: float = 0.0
    source: str = "true"
    valid: bool = True
    reason: str = ""


@dataclass(frozen=True)
class ImageFeatures:
    """What a camera reports about the tracked ball.

    ``centroid`` in pixels (x_v, y_v), ``area`` in px², ``depth`` in m (z_c of the ball
    centre, NaN when the sensor gives none).  ``valid`` is False when the detector did not
    find the ball; ``reason`` then says why (e.g. ``"no blob"``, ``"several blobs"``).
    ``occlusion`` is the share of the ball's outline hidden (by fingers, ∈ [0, 1]) when the
    detector measured it, NaN when not (e.g. an ideal camera).  ``camera_pose`` is the
    camera's pose relative to the palm in the same frame (:class:`CameraPose`) when the
    camera moves (``[camera_motion]``), else None (the fixed R_cp, r_cp of the config).
    """

    centroid: np.ndarray
    area: float
    depth: float = float("nan")
    valid: bool = True
    reason: str = ""
    occlusion: float = float("nan")
    camera_pose: CameraPose | None = None

    @staticmethod
    def invalid(reason: str) -> ImageFeatures:
        return ImageFeatures(np.full(2, np.nan), float("nan"), float("nan"), False, reason)


@dataclass(frozen=True)
class ContactForces:
    """What the hand's force sensing reports, per finger (docs/force.md).

    ``normal``: grip force of each finger (N, (n,)); ``vectors``: the force each finger
    exerts on the object (N, palm frame, (n, 3)) when the sensing resolves it (contact
    forces in physics), else None (motor currents give only the magnitude); ``source``:
    ``"contact"`` or ``"current"``; ``limit``: the force limits set by the force bytes (N)
    or None; ``status``: the gDT* object status per finger (0 moving, 1/2 stopped by a
    contact while opening/closing, 3 at request) or None; ``points`` and ``normals``: where
    each finger touches the object (m, palm frame, (n, 3)) and the inward unit contact
    normal there (into the object), normal-force-weighted over the finger's contacts, rows
    NaN for a finger without contact, when the sensing resolves them (physics), else None."""

    normal: np.ndarray
    vectors: np.ndarray | None = None
    source: str = "contact"
    limit: np.ndarray | None = None
    status: np.ndarray | None = None
    points: np.ndarray | None = None
    normals: np.ndarray | None = None


@dataclass(frozen=True)
class Measurement:
    """One reading of a plant: time ``t`` (s), motor angles ``theta_a`` (rad, (n_m,)),
    optional image features, optional finger forces (a force-sensing plant), and ground
    truth for the log (never read by the controller)."""

    t: float
    theta_a: np.ndarray
    image: ImageFeatures | None = None
    truth: dict[str, Any] = field(default_factory=dict)
    forces: ContactForces | None = None
