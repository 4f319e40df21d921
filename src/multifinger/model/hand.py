"""HandModel (immutable description), Configuration (everything computed at one θ_a) and
Configurations (the same for N motor vectors at once, arrays with a leading N axis)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar, overload

import numpy as np

from .._checks import as_batch, as_vector
from ..spatial import T_A, R_to_euler
from .chain import Chain
from .constraints import Constraint
from .kernel import Tape

T = TypeVar("T")


class lazy_property(Generic[T]):
    """A value computed on first access and stored on the instance (functools'
    cached_property without the per-access lock of Python ≤ 3.11, which costs more than
    most of these values: the objects are immutable, a race only computes twice)."""

    def __init__(self, func: Callable[[Any], T]):
        self.func = func
        self.name = func.__name__
        self.__doc__ = func.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, cls: type | None = None) -> lazy_property[T]: ...

    @overload
    def __get__(self, obj: object, cls: type | None = None) -> T: ...

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        v = self.func(obj)
        obj.__dict__[self.name] = v
        return v


def relative_selector(n: int) -> np.ndarray:
    """Ã_p of (2.33): p_r = Ã_p p_h with p_r = [p_1 − p_2; …; p_{n−1} − p_n]."""
    A = np.zeros((3 * (n - 1), 3 * n))
    for i in range(n - 1):
        A[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = np.eye(3)
        A[3 * i : 3 * i + 3, 3 * i + 3 : 3 * i + 6] = -np.eye(3)
    return A


@dataclass(frozen=True)
class HandModel:
    """A hand: fingers (chains), the constraint map θ_k = c_k(θ_a), and motor limits.

    ``range_policy`` says what :meth:`configuration` does with θ_a outside
    [motor_lower, motor_upper]: ``"error"`` (ValueError naming the motor) or ``"clip"``.
    """

    name: str
    fingers: tuple[Chain, ...]
    constraints: tuple[Constraint, ...]
    n_m: int
    motor_lower: np.ndarray
    motor_upper: np.ndarray
    motor_speed_max: np.ndarray
    motor_names: tuple[str, ...]
    range_policy: str = "error"
    params: object = None

    def __post_init__(self):
        if len(self.fingers) != len(self.constraints):
            raise ValueError("HandModel: one constraint per finger")
        for k, (f, c) in enumerate(zip(self.fingers, self.constraints, strict=False)):
            if c.n_k != f.n:
                raise ValueError(f"finger {k + 1}: constraint gives {c.n_k} joints, chain has {f.n}")
            if c.n_m != self.n_m:
                raise ValueError(f"finger {k + 1}: constraint has n_m={c.n_m}, hand has {self.n_m}")
        for name in ("motor_lower", "motor_upper", "motor_speed_max"):
            v = np.array(getattr(self, name), dtype=float)  # own copy, then frozen
            if v.shape != (self.n_m,):
                raise ValueError(f"{name} must have shape ({self.n_m},), got {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if np.any(self.motor_lower > self.motor_upper):
            raise ValueError("motor_lower must be ≤ motor_upper")
        if self.range_policy not in ("error", "clip"):
            raise ValueError(f"range_policy must be 'error' or 'clip', got {self.range_policy!r}")
        if len(self.motor_names) != self.n_m:
            raise ValueError("one motor name per motor")

    @property
    def n(self) -> int:
        """Number of fingers."""
        return len(self.fingers)

    @property
    def n_joints(self) -> list[int]:
        return [f.n for f in self.fingers]

    def with_range_policy(self, policy: str) -> HandModel:
        from dataclasses import replace

        return replace(self, range_policy=policy)

    def check_theta_a(self, theta_a, policy: str | None = None) -> np.ndarray:
        """θ_a validated: shape, finite, and within the motor range (error or clip)."""
        return self._checked(theta_a, policy)[0]

    def _checked(self, theta_a, policy: str | None) -> tuple[np.ndarray, list[float]]:
        """(θ_a checked, as a fresh array and as floats); the common case without NumPy calls."""
        if type(theta_a) is np.ndarray and theta_a.shape == (self.n_m,) and theta_a.dtype == np.float64 \
                and policy in (None, "error", "clip"):
            tl = theta_a.tolist()
            for lo, x, hi in zip(self._lo_tol, tl, self._hi_tol, strict=True):  # (no generator frame)
                if not lo <= x <= hi:  # out of range, or NaN (which fails the comparisons)
                    break
            else:
                return theta_a.copy(), tl  # finite and in range
        ta = self._check_slow(theta_a, policy)
        return ta, ta.tolist()

    @lazy_property
    def _lo_tol(self) -> list[float]:
        return (self.motor_lower - 1e-9).tolist()

    @lazy_property
    def _hi_tol(self) -> list[float]:
        return (self.motor_upper + 1e-9).tolist()

    def _check_slow(self, theta_a, policy: str | None) -> np.ndarray:
        ta = as_vector(theta_a, self.n_m, "theta_a")
        policy = policy or self.range_policy
        if policy not in ("error", "clip"):
            raise ValueError(f"range policy must be 'error' or 'clip', got {policy!r}")
        lo, hi = self.motor_lower, self.motor_upper
        if (ta >= lo - 1e-9).all() and (ta <= hi + 1e-9).all():  # the common case, fast
            return ta
        bad = np.nonzero((ta < lo - 1e-9) | (ta > hi + 1e-9))[0]
        if bad.size:
            if policy == "error":
                i = int(bad[0])
                raise ValueError(
                    f"theta_a[{i}] ({self.motor_names[i]}) = {ta[i]:.6g} rad is outside the "
                    f"motor range [{lo[i]:.6g}, {hi[i]:.6g}]"
                )
            ta = np.clip(ta, lo, hi)
        return ta

    def check_theta_a_batch(self, theta_a, policy: str | None = None) -> np.ndarray:
        """N motor vectors (N, n_m) validated like :meth:`check_theta_a`, row by row."""
        ta = as_batch(theta_a, self.n_m, "theta_a")
        policy = policy or self.range_policy
        if policy not in ("error", "clip"):
            raise ValueError(f"range policy must be 'error' or 'clip', got {policy!r}")
        lo, hi = self.motor_lower, self.motor_upper
        bad = (ta < lo - 1e-9) | (ta > hi + 1e-9)
        if bad.any():
            if policy == "error":
                i, m = (int(x) for x in np.argwhere(bad)[0])
                raise ValueError(
                    f"theta_a[{i}, {m}] ({self.motor_names[m]}, trial {i}) = {ta[i, m]:.6g} rad is "
                    f"outside the motor range [{lo[m]:.6g}, {hi[m]:.6g}]"
                )
            rows = bad.any(axis=1)
            ta[rows] = np.clip(ta[rows], lo, hi)
        return ta

    def configuration(self, theta_a, *, policy: str | None = None) -> Configuration:
        """Everything the controllers need at θ_a, computed once."""
        return Configuration(self, theta_a, policy=policy)

    def configurations(self, theta_a, *, policy: str | None = None,
                       parameters=None) -> Configurations:
        """Configurations at N motor vectors θ_a (N, n_m), arrays with a leading N axis.

        ``parameters`` (N, len(parameter_names())) gives every trial its own hand: trial i
        is ``with_parameters(parameters[i])`` (link lengths, constraint constants)."""
        return Configurations(self, theta_a, policy=policy, parameters=parameters)

    @lazy_property
    def kernel(self) -> HandKernel:
        """The hand's FK, J_f and J_h (2.1, 2.4, 2.18–2.21) compiled to straight-line code."""
        return HandKernel(self)

    @lazy_property
    def parametric_kernel(self) -> HandKernel:
        """The kernel with :meth:`parameters` as inputs (one hand per trial)."""
        return HandKernel(self, parametric=True)

    # ------------------------------------------------------------ per-trial hands
    def parameter_names(self) -> list[str]:
        """What a study may change per trial: per finger, the scale of each link (the fixed
        translation before the first joint, between joints and to the tip, 1 = nominal),
        then its constraint's constants (e.g. α, β, γ of (2.43))."""
        out = []
        for k, (f, c) in enumerate(zip(self.fingers, self.constraints, strict=True)):
            out += [f"finger_{k + 1}.link_{i}" for i in range(f.n + 1)]
            out += [f"finger_{k + 1}.{n}" for n in c.parameter_names()]
        return out

    def parameters(self) -> np.ndarray:
        """The nominal values of :meth:`parameter_names`."""
        out: list[float] = []
        for f, c in zip(self.fingers, self.constraints, strict=True):
            out += [1.0] * (f.n + 1) + c.parameters()
        return np.array(out)

    def with_parameters(self, values) -> HandModel:
        """This hand with :meth:`parameters` replaced by ``values`` (links scaled, constraint
        constants replaced)."""
        from dataclasses import replace

        v = as_vector(values, len(self.parameter_names()), "hand parameters")
        fingers, constraints, o = [], [], 0
        for f, c in zip(self.fingers, self.constraints, strict=True):
            fingers.append(f.with_link_scales(v[o:o + f.n + 1]))
            o += f.n + 1
            k = len(c.parameters())
            constraints.append(c.with_parameters(v[o:o + k].tolist()))
            o += k
        params = self.params
        emp = [c for c in constraints if hasattr(c, "params")]
        if emp:  # the hand's params follow its first empirical constraint
            params = emp[0].params
        return replace(self, fingers=tuple(fingers), constraints=tuple(constraints), params=params)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for k in ("kernel", "parametric_kernel", "_lo_tol", "_hi_tol"):  # rebuilt on first use
            state.pop(k, None)
        return state

    def summary(self) -> str:
        lines = [f"{self.name}: {self.n} fingers, {self.n_m} motors"]
        for k, f in enumerate(self.fingers):
            lines.append(f"  finger {k + 1}: {f.n} joints ({', '.join(f.joint_names)})")
        for i, m in enumerate(self.motor_names):
            lines.append(
                f"  motor {i} {m}: [{self.motor_lower[i]:.4f}, {self.motor_upper[i]:.4f}] rad, "
                f"|speed| ≤ {self.motor_speed_max[i]:.4f} rad/s"
            )
        return "\n".join(lines)


class HandKernel:
    """FK, J_f^k and J_h of a hand traced once (model/kernel.py) from its chains and its
    constraints: J_F^k = J_f^k J_C^k (2.18) keeps only the entries of J_C^k that are not
    structurally zero.

    Inputs: θ_a, and for the fingers whose constraint has no closed form (``traced[k]``
    false) their θ_k (concatenated) and the varying entries of their J_C^k (row-major, in
    finger order), from :meth:`Constraint.evaluate_values`.  Outputs, flat: p_k (3n),
    R_k (9n), J_f^k (6 n_k each), J_h (6n × n_m), p_r (3(n−1)), J_r (3(n−1) × n_m).
    """

    def __init__(self, model: HandModel, parametric: bool = False):
        tape = Tape()
        n, n_m = model.n, model.n_m
        ta = [tape.read("ta", m) for m in range(n_m)]
        self.traced: list[bool] = []
        self.parametric = parametric
        P, R, Jf, Jh = [], [], [], []
        off = jc = nq = 0
        zero = tape.const(0.0)
        for chain, con in zip(model.fingers, model.constraints, strict=True):
            scales = cparams = None
            if parametric:
                scales = [tape.read("q", nq + i) for i in range(chain.n + 1)]
                nq += chain.n + 1
                k = len(con.parameters())
                cparams = [tape.read("q", nq + i) for i in range(k)]
                nq += k
            tr = con.trace(tape, ta, cparams)
            if parametric and tr is None and cparams:
                raise ValueError(f"constraint {type(con).__name__} has parameters but no closed "
                                 "form: it cannot vary per trial")
            self.traced.append(tr is not None)
            if tr is not None:
                th, JC = tr
            else:
                th = [tape.read("th", off + i) for i in range(chain.n)]
                off += chain.n
                pat = np.asarray(con.pattern, dtype=float)
                JC = []
                for i in range(chain.n):
                    row = []
                    for m in range(n_m):
                        if np.isnan(pat[i, m]):
                            row.append(tape.read("jc", jc))
                            jc += 1
                        else:
                            row.append(tape.const(float(pat[i, m])))
                    JC.append(row)
            p, Rk, J = chain.trace(tape, th, scales)
            P += p
            R += [x for row in Rk for x in row]
            Jf += [x for row in J for x in row]
            Jh += [sum((J[r][i] * JC[i][m] for i in range(chain.n)), zero)
                   for r in range(6) for m in range(n_m)]
        # relative positions and Jacobian (2.31, 2.38): rows of finger k minus finger k+1
        pr = [P[3 * k + r] - P[3 * k + 3 + r] for k in range(n - 1) for r in range(3)]
        Jr = [Jh[(6 * k + r) * n_m + m] - Jh[(6 * k + 6 + r) * n_m + m]
              for k in range(n - 1) for r in range(3) for m in range(n_m)]
        out = P + R + Jf + Jh + pr + Jr
        self.n_theta, self.n_jc = off, jc
        self.o_R, self.o_Jf, self.o_Jh = 3 * n, 12 * n, 12 * n + len(Jf)
        self.o_pr = self.o_Jh + len(Jh)
        self.o_Jr = self.o_pr + len(pr)
        self.size = len(out)
        # the kernel returns the outputs that vary; the constant ones sit in a template
        self.template = np.array([0.0 if o.c is None else o.c for o in out])
        self.template.setflags(write=False)
        varying = [o for o in out if o.c is None]
        self.var_index = np.array([i for i, o in enumerate(out) if o.c is None], dtype=int)
        self.n_var = len(varying)
        self.slot = np.full(len(out), -1)
        self.slot[self.var_index] = np.arange(len(varying))
        self.n_q = nq
        args = ["ta", "th", "jc", "q"] if parametric else ["ta", "th", "jc"]
        self.scalar = tape.compile("hand_kernel", args, varying)
        self.batch = tape.compile("hand_kernel", args, varying, batch=True)
        self.source: str = self.scalar.source

    def gather(self, values: tuple, N: int, start: int, stop: int) -> np.ndarray:
        """Outputs start:stop of a batched evaluation ``values`` as an (N, stop − start) array."""
        out = np.empty((stop - start, N))  # filled row by row (contiguous), then transposed
        for j in range(start, stop):
            s = self.slot[j]
            out[j - start] = values[s] if s >= 0 else self.template[j]
        return np.ascontiguousarray(out.T)


class Configuration:
    """State of a hand at one θ_a: θ_k, poses, J_f, J_C, J_F, J_h, J_Ph, p_r, J_r.

    The hand's kernel evaluates everything in one pass of float arithmetic; the arrays are
    made on first use and cached.  A Configuration is never mutated.
    """

    def __init__(self, model: HandModel, theta_a, *, policy: str | None = None):
        self.model = model
        ta, tl = model._checked(theta_a, policy)
        ta.setflags(write=False)
        self.theta_a = ta
        K = model.kernel
        th: list[float] = []
        jc: list[float] = []
        if K.n_theta:  # constraints without a closed form, evaluated here
            for con, traced in zip(model.constraints, K.traced, strict=True):
                if not traced:
                    t, j = con.evaluate_values(tl)
                    th += t
                    jc += j
        self._v = K.scalar(tl, th, jc)

    @lazy_property
    def _buf(self) -> np.ndarray:
        """Every output of the kernel in one read-only array (the attributes are views)."""
        K = self.model.kernel
        b = K.template.copy()
        b[K.var_index] = np.fromiter(self._v, float, K.n_var)  # (no tuple-to-array pass)
        b.setflags(write=False)
        return b

    @lazy_property
    def _constraints(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [con.evaluate(self.theta_a) for con in self.model.constraints]

    @lazy_property
    def theta(self) -> list[np.ndarray]:
        """Finger joint vectors θ_k = c_k(θ_a) (2.10)."""
        return [th for th, _ in self._constraints]

    @lazy_property
    def J_C(self) -> list[np.ndarray]:
        """Constraint Jacobians J_C^k = ∂c_k/∂θ_a (n_k × n_m) (2.17)."""
        return [J for _, J in self._constraints]

    @lazy_property
    def fingertip_positions(self) -> np.ndarray:
        """p_k of every finger (n × 3) (2.1)."""
        return self._buf[:self.model.kernel.o_R].reshape(-1, 3)

    @lazy_property
    def fingertip_rotations(self) -> np.ndarray:
        """R_k of every finger (n × 3 × 3) (2.1)."""
        K = self.model.kernel
        return self._buf[K.o_R:K.o_Jf].reshape(-1, 3, 3)

    @lazy_property
    def J_f(self) -> list[np.ndarray]:
        """Finger Jacobians J_f^k (6 × n_k) (2.4)."""
        out, o = [], self.model.kernel.o_Jf
        for nk in self.model.n_joints:
            out.append(self._buf[o:o + 6 * nk].reshape(6, nk))
            o += 6 * nk
        return out

    @lazy_property
    def J_F(self) -> list[np.ndarray]:
        """Augmented finger Jacobians J_F^k = J_f^k J_C^k (6 × n_m) (2.18)."""
        J = self.J_h
        return [J[6 * k : 6 * k + 6] for k in range(self.model.n)]

    @lazy_property
    def J_h(self) -> np.ndarray:
        """Hand Jacobian (6n × n_m) (2.20–2.21)."""
        K = self.model.kernel
        return self._buf[K.o_Jh:K.o_pr].reshape(-1, self.model.n_m)

    @lazy_property
    def J_Ph(self) -> np.ndarray:
        """Position part of the hand Jacobian (3n × n_m) (2.36–2.37)."""
        n, n_m = self.model.n, self.model.n_m
        return self.J_h.reshape(n, 6, n_m)[:, :3].reshape(3 * n, n_m)

    @lazy_property
    def J_f_block(self) -> np.ndarray:
        """Block-diagonal J_f (6n × N) of (2.19)."""
        N = sum(self.model.n_joints)
        J = np.zeros((6 * self.model.n, N))
        c = 0
        for k, Jf in enumerate(self.J_f):
            J[6 * k : 6 * k + 6, c : c + Jf.shape[1]] = Jf
            c += Jf.shape[1]
        return J

    @lazy_property
    def J_c_stack(self) -> np.ndarray:
        """Stacked J_C (N × n_m) of (2.19)."""
        return np.vstack(self.J_C)

    @property
    def p_h(self) -> np.ndarray:
        """Stacked fingertip positions (3n,) (2.32)."""
        return self.fingertip_positions.reshape(-1)

    @lazy_property
    def A_p(self) -> np.ndarray:
        """Ã_p of (2.33)."""
        return relative_selector(self.model.n)

    @lazy_property
    def p_r(self) -> np.ndarray:
        """Relative positions [p_1 − p_2; …] (3(n−1),) (2.31)."""
        K = self.model.kernel
        return self._buf[K.o_pr:K.o_Jr]

    @lazy_property
    def J_r(self) -> np.ndarray:
        """Relative Jacobian J_r = Ã_p J_Ph (3(n−1) × n_m) (2.38)."""
        return self._buf[self.model.kernel.o_Jr:].reshape(-1, self.model.n_m)

    @lazy_property
    def finger_points(self) -> list[np.ndarray]:
        """Per finger: joint origins in chain order and the fingertip ((n_k+1) × 3, m)."""
        return [f.points(th) for f, th in zip(self.model.fingers, self.theta, strict=False)]

    def h(self, k: int, convention: str = "zyx") -> np.ndarray:
        """Pose vector x_k = [p_k; φ_k] of finger k (0-based) (2.2)."""
        return np.concatenate(
            [self.fingertip_positions[k], R_to_euler(self.fingertip_rotations[k], convention)]
        )

    def J_A(self, k: int, convention: str = "zyx") -> np.ndarray:
        """Analytic Jacobian of finger k w.r.t. θ_a: T_A(φ_k) J_F^k (2.8, 3.18)."""
        phi = R_to_euler(self.fingertip_rotations[k], convention)
        return T_A(phi, convention) @ self.J_F[k]

    def J_A_finger(self, k: int, convention: str = "zyx") -> np.ndarray:
        """Analytic Jacobian of finger k w.r.t. its own joints θ_k: T_A J_f^k (2.8)."""
        phi = R_to_euler(self.fingertip_rotations[k], convention)
        return T_A(phi, convention) @ self.J_f[k]


class Configurations:
    """N configurations of one hand at once: every array of :class:`Configuration` with a
    leading N axis — θ_k (N, n_k), J_C^k (N, n_k, n_m), fingertip_positions (N, n, 3),
    fingertip_rotations (N, n, 3, 3), J_f^k (N, 6, n_k), J_h (N, 6n, n_m), J_Ph, p_r, J_r.

    The hand's kernel runs once on (N,) columns (no loop over N); ``cfgs[i]`` is the single
    configuration of trial i.
    """

    def __init__(self, model: HandModel, theta_a, *, policy: str | None = None, parameters=None):
        self.model = model
        ta = model.check_theta_a_batch(theta_a, policy)
        ta.setflags(write=False)
        self.theta_a = ta
        self.N = ta.shape[0]
        self.parameters = None
        if parameters is not None:
            q = as_batch(parameters, len(model.parameter_names()), "hand parameters")
            if q.shape[0] != self.N:
                raise ValueError(f"hand parameters for {q.shape[0]} trials, theta_a for {self.N}")
            q.setflags(write=False)
            self.parameters = q
        K = model.kernel if parameters is None else model.parametric_kernel
        self._kernel = K
        th: list[np.ndarray] = []
        jc: list[np.ndarray] = []
        for k, (con, traced) in enumerate(zip(model.constraints, K.traced, strict=True)):
            if not traced:  # no closed form: evaluated here, trial by trial if need be
                t, J = self._constraints[k]
                th += list(t.T)
                jc += list(J[:, np.isnan(con.pattern)].T)
        cols = list(np.ascontiguousarray(ta.T))  # contiguous (N,) columns for the kernel
        if self.parameters is None:
            self._v = K.batch(cols, th, jc)
        else:
            self._v = K.batch(cols, th, jc, list(np.ascontiguousarray(self.parameters.T)))

    @lazy_property
    def _constraints(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.parameters is None:
            return [con.evaluate_batch(self.theta_a) for con in self.model.constraints]
        out = []  # one hand per trial: constraint by constraint, trial by trial
        for k in range(self.model.n):
            ths, Js = [], []
            for i in range(self.N):
                th, J = self[i].model.constraints[k].evaluate(self.theta_a[i])
                ths.append(th)
                Js.append(J)
            out.append((np.array(ths), np.array(Js)))
        return out

    @lazy_property
    def theta(self) -> list[np.ndarray]:
        """Finger joint vectors θ_k per trial (N, n_k) (2.10)."""
        return [th for th, _ in self._constraints]

    @lazy_property
    def J_C(self) -> list[np.ndarray]:
        """Constraint Jacobians J_C^k per trial (N, n_k, n_m) (2.17)."""
        return [J for _, J in self._constraints]

    def __len__(self) -> int:
        return self.N

    def __getitem__(self, i: int) -> Configuration:
        """The single configuration of trial ``i`` (of its own hand, with parameters)."""
        hand = self.model if self.parameters is None else self.model.with_parameters(self.parameters[i])
        return hand.configuration(self.theta_a[i])

    def _gather(self, start: int, stop: int) -> np.ndarray:
        return self._kernel.gather(self._v, self.N, start, stop)

    @lazy_property
    def fingertip_positions(self) -> np.ndarray:
        """p_k per trial (N, n, 3) (2.1)."""
        return self._gather(0, self._kernel.o_R).reshape(self.N, -1, 3)

    @lazy_property
    def fingertip_rotations(self) -> np.ndarray:
        """R_k per trial (N, n, 3, 3) (2.1)."""
        K = self._kernel
        return self._gather(K.o_R, K.o_Jf).reshape(self.N, -1, 3, 3)

    @lazy_property
    def J_f(self) -> list[np.ndarray]:
        """Finger Jacobians J_f^k per trial (N, 6, n_k) (2.4)."""
        out, o = [], self._kernel.o_Jf
        for nk in self.model.n_joints:
            out.append(self._gather(o, o + 6 * nk).reshape(self.N, 6, nk))
            o += 6 * nk
        return out

    @lazy_property
    def J_h(self) -> np.ndarray:
        """Hand Jacobian per trial (N, 6n, n_m) (2.20–2.21)."""
        K = self._kernel
        return self._gather(K.o_Jh, K.o_pr).reshape(self.N, -1, self.model.n_m)

    @lazy_property
    def J_F(self) -> list[np.ndarray]:
        """J_F^k = J_f^k J_C^k per trial (N, 6, n_m) (2.18)."""
        J = self.J_h
        return [J[:, 6 * k : 6 * k + 6] for k in range(self.model.n)]

    @lazy_property
    def J_Ph(self) -> np.ndarray:
        """Position part of J_h per trial (N, 3n, n_m) (2.36–2.37)."""
        n, n_m = self.model.n, self.model.n_m
        return self.J_h.reshape(self.N, n, 6, n_m)[:, :, :3].reshape(self.N, 3 * n, n_m)

    @lazy_property
    def J_f_block(self) -> np.ndarray:
        """Block-diagonal J_f per trial (N, 6n, Σn_k) (2.19)."""
        J = np.zeros((self.N, 6 * self.model.n, sum(self.model.n_joints)))
        c = 0
        for k, Jf in enumerate(self.J_f):
            J[:, 6 * k : 6 * k + 6, c : c + Jf.shape[2]] = Jf
            c += Jf.shape[2]
        return J

    @lazy_property
    def J_c_stack(self) -> np.ndarray:
        """Stacked J_C per trial (N, Σn_k, n_m) (2.19)."""
        return np.concatenate(self.J_C, axis=1)

    @property
    def p_h(self) -> np.ndarray:
        """Stacked fingertip positions per trial (N, 3n) (2.32)."""
        return self.fingertip_positions.reshape(self.N, -1)

    @lazy_property
    def p_r(self) -> np.ndarray:
        """Relative positions per trial (N, 3(n−1)) (2.31)."""
        K = self._kernel
        return self._gather(K.o_pr, K.o_Jr)

    @lazy_property
    def J_r(self) -> np.ndarray:
        """Relative Jacobian J_r = Ã_p J_Ph per trial (N, 3(n−1), n_m) (2.38)."""
        K = self._kernel
        return self._gather(K.o_Jr, K.size).reshape(self.N, -1, self.model.n_m)
