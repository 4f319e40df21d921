"""What the runner needs for grip-force experiments (docs/force.md): objects other than a ball
(``[object] shape``), the internal-force task (``type = "internal-force"``) and the MuJoCo
force-model keys of ``[plant]``.  Config units as everywhere: mm, rad, s; forces in N.

``[object]``: ``shape = "sphere" | "cylinder" | "box"`` (default sphere, the 4.2.3 ball),
``radius`` (sphere, cylinder), ``height`` (cylinder), ``size`` (box, three edge lengths),
``rpy`` (orientation in the palm frame, rad; default 0).  A cylinder or box is grasped by
closing each finger until its fingertip touches the surface (the ball's routine, 4.2.3).

``[[tasks]] type = "internal-force"``: ``gain`` (1/s), ``stiffness`` (N/m, the compliance
model), ``reference`` (the grip force g(t), N, one component; default: the grip at t = 0),
``project`` (default true; false: the naive squeeze without the null-space projection).

``[plant]`` (MuJoCo plant): ``force`` (force bytes rFRA..C: one or three),
``grasp_force`` (bytes of the grasp acquisition), ``physics`` (a table of MuJoCo plant
options, e.g. ``{kp = 300, kv = 2}``).  On the emulator and the gripper an experiment with
an internal-force task runs in the plant's grip-force mode: each command writes rFRA..C =
``force_byte`` of the normal force the task's reference asks of each finger and closes the
fingers' position requests a few bytes past the contact, so each finger stalls at its limit
(:func:`hardware_options`, docs/force.md §1); ``force`` (one byte) is the driver's default,
and the emulator stops the fingers on the grasped object (:func:`grasped_contact`);
``grasp_force`` and ``physics`` are MuJoCo's only.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..control import references as refs
from ..control.force import InternalForceTask
from ..control.tasks import GraspEstimate
from ..errors import ConfigError, GraspError
from ..grasp import Grasp
from ..planning.plan import close_on_shape, pose_matrix
from ..planning.shapes import ObjectShape

MM = 1e-3


def object_shape(obj: dict[str, Any]) -> ObjectShape | None:
    """The [object] table's shape (lengths mm → m), None for the ball (shape "sphere")."""
    kind = obj.get("shape", "sphere")
    if kind == "sphere":
        return None
    try:
        if kind == "cylinder":
            return ObjectShape("cylinder", radius=float(obj["radius"]) * MM,
                               height=float(obj["height"]) * MM)
        if kind == "box":
            size = np.asarray(obj["size"], dtype=float) * MM
            return ObjectShape("box", size=(float(size[0]), float(size[1]), float(size[2])))
    except KeyError as exc:
        raise ConfigError(f"object: a {kind} needs key {exc.args[0]!r}") from None
    except (TypeError, ValueError, IndexError) as exc:
        raise ConfigError(f"object: {exc}") from None
    raise ConfigError(f"object.shape must be 'sphere', 'cylinder' or 'box', got {kind!r}")


def object_rotation(obj: dict[str, Any]) -> np.ndarray:
    """R_po of the [object] table's ``rpy`` (rad; identity by default)."""
    rpy = obj.get("rpy", [0.0, 0.0, 0.0])
    try:
        return pose_matrix(rpy)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"object.rpy must be three angles (rad), got {rpy!r}") from exc


def grasp_shaped(hand: Any, obj: dict[str, Any], shape: ObjectShape, center: np.ndarray,
                 contacts: Any = "point") -> tuple[np.ndarray, Grasp, dict[str, Any], np.ndarray]:
    """(θ_a0, Grasp, plant object dict, inward contact normals in F_o) of a cylinder or box:
    every finger closed until its fingertip touches (:func:`~multifinger.planning.plan.close_on_shape`)."""
    R = object_rotation(obj)
    try:
        theta, P, N = close_on_shape(hand, shape, center, R, float(obj["scissor"]))
    except KeyError:
        raise ConfigError("object: missing key 'scissor'") from None
    except GraspError as exc:
        raise GraspError(f"object ({shape.text()}): {exc}") from None
    grasp = Grasp.from_contacts(P, center, R, contacts=contacts)
    ball = {"radius": shape.bounding_radius, "center": center, "mass": obj.get("mass", 0.05),
            "friction": obj.get("friction", 1.0), "shape": shape, "R": R}
    return theta, grasp, ball, N @ R


def sphere_normals(grasp: Grasp) -> np.ndarray:
    """Inward contact normals in F_o of a ball grasp: −r_ko/|r_ko|."""
    r = np.asarray(grasp.r_ko, dtype=float)
    return -r / np.linalg.norm(r, axis=1)[:, None]


def force_task(t: dict[str, Any], where: str, estimate: GraspEstimate | None,
               normals: np.ndarray | None) -> InternalForceTask:
    """The internal-force task of a [[tasks]] item (docs/force.md §2)."""
    if estimate is None:
        raise ConfigError(f"{where}: an 'internal-force' task needs an [object] table")
    spec = t.get("reference")
    grip = refs.from_spec(spec, 1) if spec else None
    project = t.get("project", True)
    if not isinstance(project, bool):
        raise ConfigError(f"{where}.project must be true or false, got {project!r}")
    try:
        return InternalForceTask(t["name"], estimate, gain=t.get("gain", 1.0), grip=grip,
                                 normals=normals, stiffness=t.get("stiffness", 1000.0),
                                 project=project)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def plant_options(pc: dict[str, Any]) -> dict[str, Any]:
    """MuJoCo plant options of the [plant] table's force-model keys."""
    out: dict[str, Any] = {}
    phys = pc.get("physics", {})
    if not isinstance(phys, dict):
        raise ConfigError(f"plant.physics must be a table of MuJoCo plant options, got {phys!r}")
    out.update(phys)
    for k in ("force", "grasp_force"):
        if k in pc:
            out[k] = pc[k]
    return out


def grasped_contact(hand: Any, grasp: Grasp, shape: ObjectShape) -> Callable[[np.ndarray], np.ndarray]:
    """The emulator's contact model of a grasped object (θ_a (4,) → touching (3,) of A, B, C):
    the object follows the rigid part of the fingertip motion — its centre is the grasp's
    estimate from the fingertips, ``grasp.object_position`` (mean of p_k − R_po r_ko) — and
    finger k touches it when its fingertip is inside (signed distance ≤ 0).  Squeezing the
    object stops a finger at its surface; moving it with the object task does not."""
    Rt = np.asarray(grasp.R_po, dtype=float).T

    def touching(theta_a: np.ndarray) -> np.ndarray:
        P = hand.configuration(np.asarray(theta_a, dtype=float), policy="clip").fingertip_positions
        c = grasp.object_position(P)
        return np.asarray(shape.sdf((P - c) @ Rt.T) <= 0.0)[:3]

    return touching


def grip_reference(task: InternalForceTask) -> Callable[[float], np.ndarray] | None:
    """t → the normal force (N, fingers A, B, C) the internal-force task's reference asks of
    each finger, D_n E ξ_fd(t) (:meth:`InternalForceTask.truth_rows`); None without a
    reference (the task then holds the grip at t = 0, which the force bytes cannot know)."""
    ref = task.reference
    if ref is None:
        return None
    zero = np.zeros((1, task.dim))

    def grip(t: float) -> np.ndarray:
        want, _ = task.truth_rows(ref.value(t)[None, :], zero)
        return np.asarray(want[0], dtype=float)

    return grip


def hardware_options(config: dict[str, Any], hand: Any, grasp: Grasp | None,
                     ball: dict[str, Any] | None, kind: str,
                     tasks: Sequence[Any] = ()) -> dict[str, Any]:
    """Options of the emulator or gripper plant for an experiment with an internal-force
    task: ``force`` (the [plant] force byte, the driver's default), on the emulator ``object``
    (:func:`grasped_contact`), so that the fingers stall on the object and report gCU* and
    gDT* = 2, and, given the built ``tasks``, the grip-force mode (docs/force.md §1):
    ``grip`` (:func:`grip_reference`, the plant writes rFRA..C = force_byte(grip(t))) and
    ``press`` (``[plant] press``, position bytes past the contact; default the plant's).
    Empty for every other experiment."""
    if not any(t.get("type") == "internal-force" for t in config.get("tasks", [])):
        return {}
    out: dict[str, Any] = {}
    pc = config.get("plant", {})
    if "force" in pc:
        b = np.atleast_1d(np.asarray(pc["force"]))
        if b.size not in (1, 3) or np.any(b != b[0]):
            raise ConfigError(f"plant.force: the {kind} plant sends one force byte to the "
                              f"three fingers, got {pc['force']!r}")
        out["force"] = int(b[0])
    if kind == "emulator" and grasp is not None and ball is not None:
        shape = ball.get("shape") or ObjectShape("sphere", radius=float(ball["radius"]))
        out["object"] = grasped_contact(hand, grasp, shape)
    for task in tasks:
        if isinstance(task, InternalForceTask):
            grip = grip_reference(task)
            if grip is not None:
                out["grip"] = grip
            break
    return out
