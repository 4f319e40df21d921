"""Hybrid position/force control (thesis future work i): the internal-force task.

The object task of 4.2.3 moves the object through J_Po = (G_o J_h)_P (3.29–3.33).  This
task regulates the squeeze — the *internal* contact forces, those in the null space of the
grasp map — in its place of the prehension task (3.24–3.28).  Derivation (docs/force.md §2):

* Point contacts with friction at r_k = R_po r_ko from the object centre.  The finger
  velocities a rigid object motion (v_o, ω_o) allows are ṗ = A_P [v_o; ω_o] with
  A_P = [I −[r_k]×]_k (3n × 6) (the translational rows of 2.25), and the contact forces f
  (3n, each finger's force on the object) exert the wrench w = A_Pᵀ f.  The internal forces
  are N(A_Pᵀ): they exert no wrench, so changing them does not accelerate the object.
  P_N = I − A_P A_P⁺ projects on them; for n = 3 they are the three edge squeezes.
* Measured state: the internal force in edge coordinates, ξ_f = E⁺ P_N f (N), E (3n × m)
  the unit edge squeezes — for contacts i < j, (p_j − p_i)/|p_j − p_i| at i and the opposite
  at j, so t_ij > 0 presses i and j towards each other; for n = 3 the three edges span
  N(A_Pᵀ) and ξ_f = (t_12, t_13, t_23).  Contact forces come from the plant's force sensing
  (:class:`~multifinger.measurement.ContactForces`): vectors where it resolves them
  (MuJoCo), else the grip magnitudes along the model normals (motor currents).  Where the
  plant also reports the contact points and normals (MuJoCo), P_N and the normal forces are
  taken at the measured contacts and read in the model's edge coordinates
  (:meth:`InternalForceTask.rows`); the fingers roll on the object, so the grasp's points
  describe the squeeze only at the start.
* Compliance model: the fingers and contacts are springs of stiffness K (N/m), and the
  object settles where the wrench balances, so only the internal part of a finger motion
  changes the internal force: ξ̇_f = K E⁺ P_N J_P θ̇_a, J_P the stacked fingertip Jacobians.
  The task Jacobian is J_f = K E⁺ P_N J_P, and the stacked law is (3.21) unchanged:
  u = J_s^† (ξ̇_d + Λ ξ̃) with J_s = [S_o J_Po; J_f].
* Reference: a grip force g(t) (N): the internal force f* whose mean normal component
  (1/n) Σ n_k·f*_k is g and whose tangential part (the friction it uses) is least
  (:func:`least_friction_internal`), so the reference lies in N(A_Pᵀ): ξ_fd = g(t) E⁺ f*(1).
  The grip g of the sensed forces is the mean normal component of P_N f.

``project=False`` drops the projection: ξ_f = D_n f (each finger's normal force,
D_n = blkdiag(n_kᵀ)), J_f = K D_n J_P, and every finger is asked for g — the naive
squeeze, whose reference is not an internal force; the tests compare the two in physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._checks import positive
from ..measurement import ContactForces, Measurement
from ..model.hand import Configuration
from .references import Reference
from .state import RunState
from .tasks import GraspEstimate, GraspOdometry, Task


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def contact_map(r: np.ndarray) -> np.ndarray:
    """A_P (3n × 6): fingertip velocities of a rigid object motion, v_k = v_o − [r_k]× ω_o."""
    R = np.asarray(r, dtype=float).reshape(-1, 3)
    return np.vstack([np.hstack([np.eye(3), -_skew(rk)]) for rk in R])


def internal_projector(r: np.ndarray) -> np.ndarray:
    """P_N = I − A_P A_P⁺ (3n × 3n): the projection of contact forces on the internal forces
    N(A_Pᵀ) (no net force or torque about the object centre) of contacts at offsets r."""
    A = contact_map(r)
    return np.eye(A.shape[0]) - A @ np.linalg.pinv(A)


def internal_basis(r: np.ndarray) -> np.ndarray:
    """An orthonormal basis (3n × (3n − rank A_P)) of the internal forces N(A_Pᵀ)."""
    A = contact_map(r)
    U, s, _ = np.linalg.svd(A, full_matrices=True)
    rank = int(np.sum(s > 1e-10 * max(1.0, s[0])))
    return U[:, rank:]


def normal_rows(normals: np.ndarray) -> np.ndarray:
    """D_n = blkdiag(n_kᵀ) (n × 3n): each finger's normal component of a force vector."""
    N = np.asarray(normals, dtype=float).reshape(-1, 3)
    D = np.zeros((len(N), 3 * len(N)))
    for k, nk in enumerate(N):
        D[k, 3 * k:3 * k + 3] = nk / np.linalg.norm(nk)
    return D


def edge_basis(r: np.ndarray) -> np.ndarray:
    """E (3n × n(n−1)/2): unit squeezes along the edges between contacts i < j (+ at i towards
    j, + at j towards i); for three non-collinear contacts a basis of N(A_Pᵀ)."""
    R = np.asarray(r, dtype=float).reshape(-1, 3)
    n = len(R)
    cols = []
    for i in range(n):
        for j in range(i + 1, n):
            d = R[j] - R[i]
            d = d / np.linalg.norm(d)
            e = np.zeros(3 * n)
            e[3 * i:3 * i + 3] = d
            e[3 * j:3 * j + 3] = -d
            cols.append(e)
    return np.array(cols).T if cols else np.zeros((3 * n, 0))


def edge_labels(n: int) -> list[str]:
    """Row labels of the edge coordinates: t12, t13, t23, … (fingers from 1)."""
    return [f"t{i + 1}{j + 1}" for i in range(n) for j in range(i + 1, n)]


def least_friction_internal(r: np.ndarray, normals: np.ndarray, min_share: float = 0.2) -> np.ndarray:
    """f* (3n,): the internal force with mean normal component 1 and the least tangential
    part: f = N y minimising yᵀ Nᵀ T N y subject to mean(D_n N y) = 1, N a basis of
    N(A_Pᵀ), T = blkdiag(I − n_k n_kᵀ).  Where that leaves a finger with less than
    ``min_share`` of the mean (a box face pair squeezes alone, the third finger idles), a
    term α‖D_n N y − 1‖² pulls the fingers' normal forces towards equal, α growing until
    every finger has its share.  Raises ValueError if no internal force pushes every finger."""
    Nb = internal_basis(r)
    D = normal_rows(normals)
    n = D.shape[0]
    if Nb.shape[1] == 0:
        raise ValueError("these contacts admit no internal force (fewer than two contacts?)")
    T = np.eye(3 * n) - D.T @ D
    M = Nb.T @ T @ Nb
    M = M + 1e-9 * max(1.0, float(np.trace(M))) * np.eye(M.shape[0])
    B = D @ Nb
    c = B.T @ np.full(n, 1.0 / n)
    s = np.zeros(n)
    f = np.zeros(3 * n)
    for alpha in (0.0, 0.01, 0.1, 1.0, 10.0, 100.0):
        # stationary point of yᵀMy + α‖By − 1‖² on cᵀy = 1: Q y = α Bᵀ1 + β c
        Q = M + alpha * (B.T @ B)
        g = np.linalg.solve(Q, alpha * (B.T @ np.ones(n)))
        h = np.linalg.solve(Q, c)
        y = g + (1.0 - float(c @ g)) / float(c @ h) * h
        f = Nb @ y
        s = D @ f
        if np.all(s >= min_share):
            return np.asarray(f, dtype=float)
    if np.all(s > 1e-6):
        return np.asarray(f, dtype=float)
    raise ValueError(f"no squeeze pushes every finger in: internal normal forces {s.round(3)}")


def grip_shares(r: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """ŝ (n,): each finger's normal force in :func:`least_friction_internal` (mean 1)."""
    return normal_rows(normals) @ least_friction_internal(r, normals)


def force_vectors(forces: ContactForces, normals: np.ndarray) -> np.ndarray:
    """Each finger's force on the object (n × 3, palm frame): the sensed vectors, or the
    grip magnitudes along the inward ``normals`` (palm frame) when only those are sensed."""
    if forces.vectors is not None:
        return np.asarray(forces.vectors, dtype=float).reshape(-1, 3)
    fn = np.asarray(forces.normal, dtype=float).reshape(-1)
    N = np.asarray(normals, dtype=float).reshape(-1, 3)
    return fn[:, None] * N / np.linalg.norm(N, axis=1)[:, None]


class GripReference:
    """ξ_fd(t) = g(t) ŝ: a grip-force reference g (1 component, N) spread over the rows."""

    def __init__(self, grip: Reference, shares: np.ndarray):
        if grip.dim != 1:
            raise ValueError(f"grip reference must have 1 component (N), got {grip.dim}")
        self.grip = grip
        self.shares = np.asarray(shares, dtype=float).reshape(-1)
        self.dim = self.shares.shape[0]

    def value(self, t: float) -> np.ndarray:
        return float(self.grip.value(t)[0]) * self.shares

    def rate(self, t: float) -> np.ndarray:
        return float(self.grip.rate(t)[0]) * self.shares


@dataclass(eq=False)
class ForceMemory:
    """The internal-force task's run memory: the object odometry (shared with the object
    task of its estimate; it gives R_po) and the last valid contact forces (held on dropouts)."""

    odometry: GraspOdometry
    forces: ContactForces | None


class InternalForceTask(Task[ForceMemory]):
    """Internal (squeeze) forces in the null space of the grasp map (module docs):
    ξ_f = E⁺ P_N f (N, edge coordinates t_ij), J_f = K E⁺ P_N J_P, ξ_fd = g(t) E⁺ f*.

    ``estimate``: the grasp (contact points r_ko, R_po) shared with the object task;
    ``grip``: the grip-force reference g(t) (1 component, N; None → the grip at t = 0);
    ``normals``: inward unit contact normals in the object frame (n × 3; default −r_ko/|r_ko|,
    a sphere about the object origin); ``stiffness``: K (N/m) of the compliance model;
    ``project``: False for the naive squeeze (no null-space projection, ŝ = 1)."""

    may_hold = True

    def __init__(self, name: str, estimate: GraspEstimate, gain: Any = 1.0,
                 grip: Reference | None = None, normals: ArrayLike | None = None,
                 stiffness: float = 1000.0, project: bool = True):
        self.name = name
        self.estimate = estimate
        grasp = estimate.grasp
        r_ko = np.asarray(grasp.r_ko, dtype=float)
        if normals is None:
            nrm = -r_ko / np.linalg.norm(r_ko, axis=1)[:, None]
        else:
            nrm = np.asarray(normals, dtype=float).reshape(r_ko.shape)
            nrm = nrm / np.linalg.norm(nrm, axis=1)[:, None]
        self.normals_o = nrm
        self.stiffness = positive(stiffness, "contact stiffness K (N/m)")
        self.project = bool(project)
        r = r_ko @ grasp.R_po.T
        if self.project:
            self.labels = edge_labels(grasp.n)
            E = edge_basis(r)
            self.shares = np.linalg.pinv(E) @ least_friction_internal(r, nrm @ grasp.R_po.T)
        else:
            self.labels = [f"fn{k + 1}" for k in range(grasp.n)]
            self.shares = np.ones(grasp.n)
        self.grip = grip
        self.reference = None if grip is None else GripReference(grip, self.shares)
        self._set_gain(gain)

    # ------------------------------------------------------------------ geometry
    def _frame(self, memory: ForceMemory) -> tuple[np.ndarray, np.ndarray]:
        """(contact offsets r_k, inward normals n_k), palm frame, at this run's R_po."""
        R = memory.odometry.R_po
        return self.estimate.grasp.r_ko @ R.T, self.normals_o @ R.T

    def contact_frame(self, cfg: Configuration, memory: ForceMemory) -> tuple[np.ndarray, np.ndarray]:
        """(contact points p_k, inward normals n_k), palm frame: the measured ones where the
        sensing resolves them (``ContactForces.points``/``normals``, physics), per finger
        the model's (fingertip p_k, R_po n_ko) where it does not or the finger has no contact.
        Only differences of the points enter (N(A_Pᵀ) does not depend on the origin)."""
        _, n0 = self._frame(memory)
        P = np.array(cfg.fingertip_positions, dtype=float).reshape(-1, 3)[:len(n0)]
        N = n0.copy()
        f = memory.forces
        if f is not None and f.points is not None and f.normals is not None:
            Pm = np.asarray(f.points, dtype=float).reshape(-1, 3)
            Nm = np.asarray(f.normals, dtype=float).reshape(-1, 3)
            ok = np.all(np.isfinite(Pm), axis=1) & np.all(np.isfinite(Nm), axis=1)
            P[ok], N[ok] = Pm[ok], Nm[ok]
        return P, N / np.linalg.norm(N, axis=1)[:, None]

    def rows(self, memory: ForceMemory, cfg: Configuration | None = None) -> np.ndarray:
        """The state rows L (m × 3n), ξ_f = L f.  At the model's contacts L = E⁺ P_N (D_n
        without the projection).  With ``cfg`` and measured contacts (:meth:`contact_frame`),
        the internal part P_N f is taken at the measured contacts and read in the model's edge
        coordinates through the per-finger normal forces, L = M⁺ D̂_n P̂_N + (I − M⁺M) Ê⁺ P̂_N,
        M = D_n E at the model's contacts (the rows the reference's normal forces D_n E ξ_fd
        are scored in); the part normal forces do not observe (two fingers on one face of a box)
        is the measured edge tension.  Both reduce to E⁺ P_N at the model's contacts."""
        r, nrm = self._frame(memory)
        if not self.project:
            return normal_rows(nrm)
        if cfg is None or memory.forces is None or memory.forces.points is None:
            return np.linalg.pinv(edge_basis(r)) @ internal_projector(r)
        Pm, Nm = self.contact_frame(cfg, memory)
        Pn = internal_projector(Pm - Pm.mean(axis=0))
        M = normal_rows(nrm) @ edge_basis(r)
        Mp = np.linalg.pinv(M, rcond=1e-6)
        free = np.eye(M.shape[1]) - Mp @ M
        return Mp @ normal_rows(Nm) @ Pn + free @ np.linalg.pinv(edge_basis(Pm)) @ Pn

    def _forces(self, meas: Measurement, memory: ForceMemory) -> np.ndarray:
        if self.valid(meas):
            memory.forces = meas.forces
        assert memory.forces is not None
        return force_vectors(memory.forces, self._frame(memory)[1]).reshape(-1)

    def grip_force(self, cfg: Configuration, meas: Measurement, memory: ForceMemory) -> float:
        """The grip force g of the sensed forces: the mean normal component of P_N f (of f
        without the projection), at the measured contacts where they are sensed."""
        f = self._forces(meas, memory)
        r, nrm = self._frame(memory)
        if self.project and memory.forces is not None and memory.forces.points is not None:
            r, nrm = self.contact_frame(cfg, memory)
        if self.project:
            f = internal_projector(r - r.mean(axis=0)) @ f
        return float(np.mean(normal_rows(nrm) @ f))

    def truth_rows(self, reference: ArrayLike, grips: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(reference, true) in per-finger normal force (N, samples × n) for scoring against
        forces measured outside the controller: each finger's grip g_k (e.g. the physics'
        contact normal forces) against the normal force the reference ξ_fd (samples × dim)
        asks of it, D_n E ξ_fd (ξ_fd itself without the projection).  Normal forces observe
        every squeeze, also where magnitudes cannot give the edge tensions back (two fingers
        on one face of a box: their edge lies in the face)."""
        G = np.atleast_2d(np.asarray(grips, dtype=float))
        X = np.atleast_2d(np.asarray(reference, dtype=float))
        if not self.project:
            return X, G
        grasp = self.estimate.grasp
        r, nrm = grasp.r_ko @ grasp.R_po.T, self.normals_o @ grasp.R_po.T
        M = normal_rows(nrm) @ edge_basis(r)
        return np.asarray(X @ M.T, dtype=float), G

    # ------------------------------------------------------------------ Task hooks
    def valid(self, meas: Measurement) -> bool:
        f = meas.forces
        return f is not None and bool(np.all(np.isfinite(f.normal))) and (
            f.vectors is None or bool(np.all(np.isfinite(f.vectors))))

    def new_memory(self, cfg: Configuration, meas: Measurement, run: RunState) -> ForceMemory:
        if not self.valid(meas):
            raise ValueError(f"task '{self.name}' needs the plant's contact forces at start "
                             "(a force-sensing plant: --plant mujoco)")
        return ForceMemory(run.odometry(self.estimate, cfg), meas.forces)

    def initial_target(self, cfg: Configuration, meas: Measurement, memory: ForceMemory) -> np.ndarray:
        return self.grip_force(cfg, meas, memory) * self.shares

    def state(self, cfg: Configuration, meas: Measurement, memory: ForceMemory) -> np.ndarray:
        f = self._forces(meas, memory)
        return self.rows(memory, cfg) @ f

    def jacobian(self, cfg: Configuration, meas: Measurement, memory: ForceMemory) -> np.ndarray:
        memory.odometry.J_o(cfg)  # keep the shared odometry at this configuration
        self._forces(meas, memory)  # this reading's contacts
        JP = np.vstack([cfg.J_F[k][:3] for k in range(cfg.model.n)])
        return self.stiffness * (self.rows(memory, cfg) @ JP)
