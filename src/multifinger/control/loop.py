"""The control loop: one loop, one controller, any plant.

Every h seconds: read a Measurement, build a Configuration, stack the tasks, solve for u,
command the plant, append a row to the log (written and flushed as it goes, so Ctrl-C or an
exception leaves a readable CSV).  The tasks are not changed: the run's state (references,
gains, memories, dropouts) is a :class:`~multifinger.control.state.RunState` the loop owns
and returns in :class:`RunResult`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RankDeficientError
from ..measurement import Measurement
from .breakpoints import hold_exact, motor_breakpoints
from .deadband import RANK_LOSS_POLICIES, Crossing, handle_rank_loss
from .log import CsvLog, Log, read_log
from .references import Reference
from .solver import Damping, check_rank, step, warm_up
from .state import RunState, check_reference_names
from .tasks import Task

__all__ = ["MAX_STEPS", "CsvLog", "Log", "Progress", "RunResult", "read_log", "run", "run_columns"]

#: the most steps one run may take (``run(max_steps=…)`` raises it): every step is a log row
#: kept in memory (≈ 4 kB for finger-tracking), so 10⁶ steps is ≈ 4 GB — 2.8 h at h = 10 ms
MAX_STEPS = 1_000_000


class Progress:
    """A run's progress bar on stderr, drawn by tqdm and labelled (e.g. with the
    experiment's name): on a terminal, or when forced with ``enabled=True``; silent
    otherwise (``enabled=None`` and stderr not a terminal, or ``enabled=False``)."""

    def __init__(self, total: int, label: str = "", enabled: bool | None = None):
        self.total, self.label = max(int(total), 1), label
        self.enabled = sys.stderr.isatty() if enabled is None else bool(enabled)
        self._done = 0
        self._bar: Any = None
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label or "run", unit="step", file=sys.stderr,
                             leave=False, dynamic_ncols=True, mininterval=0.25)

    def update(self, k: int) -> None:
        """Step ``k`` of ``total`` is done."""
        k = min(int(k), self.total)
        if self._bar is not None and k > self._done:
            self._bar.update(k - self._done)
        self._done = max(self._done, k)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@dataclass
class RunResult:
    """What :func:`run` returns: the log (None if none was asked), the last step index,
    whether it completed, and the run's state (per-task references, gains, dropouts).
    ``extra["dead_band"]``: the steps at which a motor was stepped through a dead band
    (:class:`~multifinger.control.deadband.Crossing`)."""

    log: CsvLog | None
    steps: int
    completed: bool
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    state: RunState | None = None


def run_columns(tasks: Sequence[Task[Any]], n_m: int, meas: Measurement) -> list[str]:
    """The log columns of a run of ``tasks`` on an ``n_m``-motor hand whose first
    measurement is ``meas`` (image columns if it has an image, its scalar truth keys)."""
    cols = ["t", *(f"theta_a_{i}" for i in range(len(meas.theta_a))), *(f"u_{i}" for i in range(n_m))]
    for task in tasks:
        for i in range(task.dim):
            cols += [f"{task.name}_xi_{i}", f"{task.name}_xid_{i}", f"{task.name}_err_{i}"]
        if task.may_hold:
            cols.append(f"{task.name}_valid")
    rows = sum(task.dim for task in tasks)
    cols += [f"v_{i}" for i in range(rows)]
    cols += ["rank", "cond", "sigma_min", "saturated", "damping"]
    cols += [f"sv_{i}" for i in range(min(rows, n_m))]
    if meas.image is not None:
        cols += ["img_valid", "img_x", "img_y", "img_area", "img_depth"]
    cols += [f"truth_{k}" for k, v in meas.truth.items() if np.isscalar(v)]
    return cols


def run(plant: Any, tasks: Sequence[Task[Any]], references: Mapping[str, Reference] | None = None,
        duration: float = 10.0, h: float | None = None, *, log: CsvLog | str | Path | None = None,
        damping: Damping = 0.0, limits: np.ndarray | None = None, zoh: bool = False,
        check: bool = True, progress: bool | None = None,
        on_step: Callable[[int, dict[str, Any]], None] | None = None,
        method: str = "pinv", label: str = "run", rank_loss: str = "cross",
        max_steps: int = MAX_STEPS, breakpoints: bool = False) -> RunResult:
    """Drive ``plant`` with the stacked ``tasks`` for ``duration`` seconds.

    ``references`` optionally maps task names to references for this run (overriding the
    tasks' own; the tasks are not changed).  ``h`` defaults to ``plant.h``.  ``zoh=True``
    uses the sample-and-hold-exact gain Λ_d = (I − e^{−Λh})/h in place of Λ, so that each
    hold shrinks the error by e^{−Λh} as the continuous law would (stable for any Λ > 0;
    Λ_d → Λ as h → 0).  ``limits`` (|u| per motor) defaults to the hand's motor speed limits.
    The log's columns (:func:`run_columns`) are declared before its first row.
    ``method`` is the solver's inverse of J_s (``solver.solve_stacked``: "pinv" or "basic").
    ``progress`` (None: on a terminal) shows a :class:`Progress` bar labelled ``label``.
    ``rank_loss`` says what a step whose J_s lost rank does (``"cross"``: step a motor
    through a dead band of the coupling model, stop on any other loss; ``"stop"``;
    ``"ignore"``: see :mod:`multifinger.control.deadband`).  At most ``max_steps`` steps.
    ``breakpoints=True``: a command that carries a motor across a breakpoint of the coupling
    model within the hold is solved with the hold-averaged Jacobian
    (:func:`multifinger.control.breakpoints.hold_exact`).
    """
    h = float(plant.h if h is None else h)
    duration = float(duration)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"h must be a finite number of seconds > 0, got {h!r}")
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be a finite number of seconds ≥ 0, got {duration!r}")
    n_steps = int(round(duration / h))
    if n_steps > max_steps:
        raise ValueError(f"duration / h = {duration:g} / {h:g} s is {n_steps:,} steps, more than "
                         f"max_steps = {max_steps:,} (every step is a log row kept in memory)")
    if rank_loss not in RANK_LOSS_POLICIES:
        raise ValueError(f"rank_loss must be one of {', '.join(RANK_LOSS_POLICIES)}, got {rank_loss!r}")
    tasks = list(tasks)
    check_reference_names(tasks, references)
    if not isinstance(log, CsvLog):
        log = CsvLog(log) if log is not None else None
    hand = getattr(plant, "hand", None) or getattr(plant, "model", None)
    if hand is not None:  # the compiled step made ready before the first measurement
        warm_up(tasks, hand.n_m, hand.n)
    meas = plant.read()
    bar = Progress(n_steps, label, progress)
    steps = 0
    try:
        hand = getattr(plant, "hand", None) or getattr(plant, "model", None)
        if hand is None:
            raise ValueError("plant must expose its HandModel as .hand")
        cfg = hand.configuration(meas.theta_a, policy="clip")
        state = RunState.start(tasks, cfg, meas, references=references, zoh_h=h if zoh else None)
        if check:
            check_rank(tasks, cfg, meas, meas.t, state=state)
        if log is not None:
            log.declare(run_columns(tasks, hand.n_m, meas))
        lim = hand.motor_speed_max if limits is None else np.asarray(limits, dtype=float)
        crossings: list[Crossing] = []
        bps = motor_breakpoints(hand) if breakpoints else {}
        t0 = meas.t
        for k in range(n_steps + 1):
            t = meas.t - t0
            if not np.all(np.isfinite(meas.theta_a)):
                raise ValueError(f"measurement theta_a contains NaN/inf at t={t:.3f}: {meas.theta_a}")
            st, sol = step(tasks, cfg, meas, t, state, damping=damping, limits=lim, method=method)
            state.count_dropouts(st)
            u = sol.u
            stop: RankDeficientError | None = None
            if sol.rank < st.J_s.shape[0]:  # rank lost during the run: never a silent stall
                try:
                    u, crossed = handle_rank_loss(rank_loss, tasks, hand, cfg, meas, t, st, sol,
                                                  damping=damping, limits=lim, method=method)
                    crossings += crossed
                except RankDeficientError as exc:  # log this step (u = 0), then stop
                    u, stop = np.zeros_like(sol.u), exc
            elif breakpoints:  # full rank (a dead-band step keeps its own command)
                u = hold_exact(tasks, hand, cfg, meas, t, st, u, h, damping=damping, limits=lim,
                               method=method, bps=bps)
            row: dict[str, Any] = {"t": t}
            row.update({f"theta_a_{i}": v for i, v in enumerate(meas.theta_a)})
            row.update({f"u_{i}": v for i, v in enumerate(u)})
            for task in tasks:
                sl = st.slices[task.name]
                xi, xd, e = st.states[task.name], st.targets[task.name], st.error[sl]
                for i in range(task.dim):
                    row[f"{task.name}_xi_{i}"] = xi[i]
                    row[f"{task.name}_xid_{i}"] = xd[i]
                    row[f"{task.name}_err_{i}"] = e[i]
                if task.may_hold:
                    row[f"{task.name}_valid"] = not st.held[task.name]
            v = st.J_s @ u  # task-space velocity actually commanded
            row.update({f"v_{i}": x for i, x in enumerate(v)})
            row.update(rank=sol.rank, cond=sol.condition,
                       sigma_min=float(sol.singular_values[-1]) if sol.singular_values.size else 0.0,
                       saturated=sol.saturated, damping=sol.damping)
            row.update({f"sv_{i}": s for i, s in enumerate(sol.singular_values)})
            if meas.image is not None:
                row.update(img_valid=meas.image.valid, img_x=meas.image.centroid[0],
                           img_y=meas.image.centroid[1], img_area=meas.image.area,
                           img_depth=meas.image.depth)
            for key, val in meas.truth.items():
                if np.isscalar(val):
                    row[f"truth_{key}"] = val
            if log is not None:
                log.append(row)
            if on_step is not None:
                on_step(k, row)
            steps = k
            bar.update(k)
            if stop is not None:
                raise stop
            if k == n_steps:
                break
            plant.command(u)
            meas = plant.read()
            cfg = hand.configuration(meas.theta_a, policy="clip")
        return RunResult(log, steps, True, state=state, extra={"dead_band": crossings})
    finally:
        bar.close()
        if log is not None:
            log.close()
