"""Contact models for the emulated gripper: which fingers touch the object at θ_a."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ...model.robotiq3f import robotiq3f
from ..bytemap import POS_GAIN, POS_OFFSET

ContactFn = Callable[[np.ndarray], np.ndarray]  #: θ_a (4,) -> bool (3,) fingers A, B, C
FingertipFn = Callable[[np.ndarray], np.ndarray]  #: θ_a (4,) -> fingertips (3, 3), m


def contact_at_bytes(limits: Sequence[float | None]) -> ContactFn:
    """Contact model: finger k touches the object once its position byte reaches
    ``limits[k]`` (None = never).  Handy for tests and when no hand model is wanted."""
    lim = [None if v is None else float(v) for v in limits]
    if len(lim) != 3:
        raise ValueError(f"contact limits must have 3 entries (A, B, C), got {len(lim)}")

    def fn(theta_a: np.ndarray) -> np.ndarray:
        a = (np.asarray(theta_a, float)[:3] - POS_OFFSET[:3]) / POS_GAIN[:3]
        return np.array([v is not None and a[k] >= v - 1e-9 for k, v in enumerate(lim)])

    return fn


def sphere_contact(center: ArrayLike, radius: float,
                   fingertips: FingertipFn | None = None) -> ContactFn:
    """Contact model: finger k stops when its fingertip p_k satisfies |p_k - c| <= r.

    ``fingertips(theta_a) -> (3, 3)`` gives the fingertip positions (m, palm frame); by
    default the hand model ``multifinger.robotiq3f().configuration(theta_a).fingertip_positions``.
    """
    c = np.asarray(center, float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"object centre must be 3 finite numbers (m), got {center!r}")
    r = float(radius)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"object radius must be > 0 m, got {radius!r}")
    tips = fingertips if fingertips is not None else hand_model_fingertips()

    def fn(theta_a: np.ndarray) -> np.ndarray:
        p = np.asarray(tips(np.asarray(theta_a, float)), float).reshape(3, 3)
        return np.linalg.norm(p - c, axis=1) <= r

    return fn


def hand_model_fingertips() -> FingertipFn:
    """Fingertip positions of the Robotiq 3F hand model (thesis §2.6 forward kinematics)."""
    hand = robotiq3f()
    return lambda th: hand.configuration(th).fingertip_positions


class HeldSphere:
    """Contact model of thesis 4.2.3's rig: a ball held fixed at ``center`` until the hand has
    regrasped it.  While :attr:`holding`, finger k stops where its fingertip reaches the
    surface (:func:`sphere_contact`); after :meth:`release` the ball moves with the fingers
    (the rigid grasp of the model) and stops none of them.  The rig's operator — the plant
    side, which sees the fingers' contact status — calls :meth:`release`."""

    def __init__(self, center: ArrayLike, radius: float, fingertips: FingertipFn | None = None):
        self._touch = sphere_contact(center, radius, fingertips)
        self.center = np.asarray(center, float)
        self.radius = float(radius)
        self.holding = True

    def __call__(self, theta_a: np.ndarray) -> np.ndarray:
        if not self.holding:
            return np.zeros(3, dtype=bool)
        return self._touch(theta_a)

    def release(self) -> None:
        """The rig lets go: from now the hand alone holds the ball."""
        self.holding = False
