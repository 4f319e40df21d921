"""Per-run state of the controller: what one run of the loop changes, kept out of the tasks.

Tasks (``control/tasks.py``) are descriptions — rows, gain Λ, reference, camera, grasp
estimate — and never change while they run.  Everything a run changes lives here:

* :class:`TaskState`, one per task, made by ``Task.start(cfg, meas, run)`` at t = 0: the
  resolved reference ξ_d(t) (the task's own, a ``run(references=…)`` override, or
  ``Constant(ξ(0))``), the effective gain (Λ, or the sample-and-hold-exact Λ_d), the task's
  memory (last valid image features, IBVS calibration z_c0/a_v0, the object odometry) and
  its dropout count;
* :class:`RunState`, owned by :func:`multifinger.control.run`: the task states, and one
  :class:`~multifinger.control.tasks.GraspOdometry` per ``GraspEstimate`` so that the
  object, HVS and IBVS tasks sharing an estimate share its odometry within a run, while
  every run starts a fresh one.

So the same task objects run any number of times, from any start, with the same log as fresh
ones.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

if TYPE_CHECKING:
    from ..measurement import Measurement
    from ..model.hand import Configuration
    from .references import Reference
    from .solver import Stacked
    from .tasks import GraspEstimate, GraspOdometry, Task

M = TypeVar("M")


@dataclass(eq=False)
class TaskState(Generic[M]):
    """One task's part of one run.

    ``reference``: ξ_d(t) of this run; ``gain``: the Λ the solver applies this run (the
    task's Λ, or Λ_d = (I − e^{−Λh})/h with ``zoh``); ``memory``: what the task type
    remembers between steps (``None`` for finger and relative tasks); ``labels``: the
    ``"<task>:<row>"`` names of its stacked rows; ``dropouts``: steps it held (counted by
    the loop)."""

    task: Task[M]
    reference: Reference
    gain: np.ndarray
    memory: M
    labels: list[str]
    dropouts: int = 0


def zoh_gain(gain: np.ndarray, h: float) -> np.ndarray:
    """Sample-and-hold-exact gain Λ_d = (I − e^{−Λh})/h: each hold of h shrinks the error by
    e^{−Λh}, as the continuous law ξ̃̇ = −Λξ̃ would (3.20 under zero-order hold)."""
    from scipy.linalg import expm

    g = np.asarray(gain, dtype=float)
    return (np.eye(g.shape[0]) - expm(-g * h)) / h


def check_reference_names(tasks: Iterable[Task[Any]], references: Mapping[str, Reference] | None) -> None:
    """Refuse a reference override for a task that is not in the run."""
    if not references:
        return
    names = {t.name for t in tasks}
    for k in references:
        if k not in names:
            raise ValueError(f"reference for unknown task {k!r}; tasks: {sorted(names)}")


class RunState:
    """Everything one run changes: a :class:`TaskState` per task (by name) and one odometry
    per shared ``GraspEstimate``.  Made by :meth:`start`; ``RunState()`` is an empty one
    (for starting tasks one by one with ``task.start(cfg, meas, run)``).  ``cache`` holds
    what the solver derives once per run from the started tasks (``solver.build``'s
    stacking plan: rows, labels, gains, references); it is made on first use, so change a
    task state's gain or reference before the run's first step, not during it."""

    def __init__(self) -> None:
        self.tasks: dict[str, TaskState[Any]] = {}
        self._odometry: dict[int, tuple[GraspEstimate, GraspOdometry]] = {}
        self.cache: dict[Any, Any] = {}

    @classmethod
    def start(cls, tasks: Sequence[Task[Any]], cfg: Configuration, meas: Measurement, *,
              references: Mapping[str, Reference] | None = None,
              zoh_h: float | None = None) -> RunState:
        """Start every task at (cfg, meas): ``references`` override the tasks' own (by task
        name); ``zoh_h`` (the hold h, s) makes every gain sample-and-hold exact."""
        check_reference_names(tasks, references)
        run = cls()
        for task in tasks:
            if task.name in run.tasks:
                raise ValueError(f"task names must be unique within a run, {task.name!r} repeats")
            st = task.start(cfg, meas, run, reference=(references or {}).get(task.name))
            if zoh_h is not None:
                st.gain = zoh_gain(st.gain, zoh_h)
            run.tasks[task.name] = st
        return run

    def __getitem__(self, name: str) -> TaskState[Any]:
        return self.tasks[name]

    def __contains__(self, name: object) -> bool:
        return name in self.tasks

    def of(self, task: Task[M]) -> TaskState[M]:
        """The state of ``task`` in this run (refusing a task this run did not start)."""
        st = self.tasks.get(task.name)
        if st is None or st.task is not task:
            raise ValueError(f"task {task.name!r} was not started in this run")
        return st

    def odometry(self, estimate: GraspEstimate, cfg: Configuration) -> GraspOdometry:
        """This run's odometry of ``estimate`` (started at ``cfg`` on first use, then shared)."""
        got = self._odometry.get(id(estimate))
        if got is None:
            got = (estimate, estimate.start(cfg))
            self._odometry[id(estimate)] = got
        return got[1]

    def count_dropouts(self, stacked: Stacked) -> None:
        """Count one dropout for every task that held in this step."""
        for name, held in stacked.held.items():
            if held:
                self.tasks[name].dropouts += 1

    @property
    def dropouts(self) -> dict[str, int]:
        """Held steps per task that may hold (visual tasks)."""
        return {n: s.dropouts for n, s in self.tasks.items() if s.task.may_hold}
