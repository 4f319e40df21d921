"""Cost of the model and of one solver step, side by side with the peer, Robotics Toolbox for
Python (RTB), measured in the same run on the same three Robotiq fingers.

Install the peer first, so that the ratios are never null::

    pip install roboticstoolbox-python              # or: pip install -r benchmarks/requirements.txt

Figures (µs per call, the best mean over interleaved rounds, so that a load spike on a
shared machine hits neither side alone; by default on the thread's CPU clock, which does
not charge a call for the time the process waited for a core — ``--clock wall`` for the
elapsed time; the objects of the set-up — every experiment built — are frozen out of the
garbage collector's scans, ``gc.freeze()``, so that a step is not charged for scanning
the other nine experiments' objects; ``--no-freeze`` leaves them in):

* ``fk_us``  — ``hand.configuration(θ_a)`` with the fingertip poses and the three finger
  Jacobians J_f^k made (FK + J_f + J_h, constraints included), against ``rtb_us``, RTB's
  ``ETS.jacob0`` on the three fingers.  Target (issue 12): ``fk_ratio`` = fk / rtb ≤ 1.
* ``<experiment>_us`` — one whole control step of each closed-loop experiment, as the
  loop takes it: Configuration, tasks, stacking and the solve (``solver.step``: the
  compiled step of ``control/compiled_step.py`` for a plan of relative and object rows —
  object-tracking — when numba is installed, else ``build`` + ``solve_stacked``).
  ``ratio`` = object-tracking step / rtb (target ≤ 2).  ``object-tracking-numpy_us`` is
  the same step on the NumPy path alone (``numpy_ratio`` its ratio to RTB), the baseline
  the compiled step is measured against.  The ratios are always those of this run: every
  side is timed in the same rounds.

Last printed line: one JSON object of the figures (and the 1-minute load average).

    python benchmarks/bench_step.py [--repeat 300] [--rounds 30] [--clock cpu|wall]
                                    [--no-freeze] [--only EXPERIMENT ...]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from collections.abc import Callable

import numpy as np

from multifinger.control.solver import build, solve_stacked
from multifinger.control.solver import step as control_step
from multifinger.control.state import RunState
from multifinger.experiments.runner import EXPERIMENTS, build_experiment, load_config, make_plant

CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}


def best_of(fns: dict[str, Callable[[], object]], repeat: int, rounds: int,
            clock: str = "cpu") -> dict[str, float]:
    """Per function, the best mean time per call (µs) over ``rounds`` rounds of ``repeat``
    calls, the functions taking turns within each round; ``clock`` "cpu" counts the time the
    thread ran (a process descheduled by the load of a shared machine is not charged for
    the wait), "wall" the elapsed time."""
    now = CLOCKS[clock]
    for fn in fns.values():
        for _ in range(min(100, repeat)):
            fn()
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = now()
            for _ in range(repeat):
                fn()
            best[name] = min(best[name], (now() - t0) / repeat * 1e6)
    return best


def step_fn(name: str):
    b = build_experiment(load_config(name))
    plant = make_plant(b)
    meas = plant.read()
    hand = b.hand
    cfg = hand.configuration(meas.theta_a)
    state = RunState.start(b.tasks, cfg, meas)  # the run's state, as the loop makes it
    lim = hand.motor_speed_max

    def step():
        c = hand.configuration(meas.theta_a, policy="clip")
        return control_step(b.tasks, c, meas, 0.0, state, limits=lim)[1].u

    return step, meas.theta_a


def numpy_step_fn(name: str):
    """The same step on the NumPy path alone (``build`` + ``solve_stacked``), what
    ``solver.step`` does without numba or for a plan the compiled step does not take."""
    b = build_experiment(load_config(name))
    plant = make_plant(b)
    meas = plant.read()
    hand = b.hand
    state = RunState.start(b.tasks, hand.configuration(meas.theta_a), meas)
    lim = hand.motor_speed_max

    def step():
        c = hand.configuration(meas.theta_a, policy="clip")
        return solve_stacked(build(b.tasks, c, meas, 0.0, state), limits=lim).u

    return step


def fk_fn(theta_a):
    """Our side of the comparison: FK and the three finger Jacobians as arrays."""
    import multifinger as mf

    hand = mf.robotiq3f()

    def fk():
        cfg = hand.configuration(theta_a)
        return cfg.fingertip_positions, cfg.fingertip_rotations, cfg.J_f

    return fk


def rtb_fn(theta_a):
    """The Robotiq's three fingers as ETS chains (same geometry), jacob0 on each."""
    from roboticstoolbox import ET

    import multifinger as mf
    from multifinger.model.robotiq3f import L0, L1, L2, L3, P_OFFSETS

    def offset(p):
        return ET.tx(p[0]) * ET.ty(p[1]) * ET.tz(p[2])

    f1 = offset(P_OFFSETS[0]) * ET.Rx(flip=True) * ET.tz(L1) * ET.Rx(flip=True) * ET.tz(L2) * ET.Rx(flip=True) * ET.tz(L3)
    f23 = [offset(P_OFFSETS[k]) * ET.Ry() * ET.tz(L0) * ET.Rx() * ET.tz(L1) * ET.Rx() * ET.tz(L2) * ET.Rx() * ET.tz(L3)
           for k in (1, 2)]
    cfg = mf.robotiq3f().configuration(theta_a)
    q1 = cfg.theta[0]
    q2 = np.r_[cfg.theta[1][3], cfg.theta[1][:3]]
    q3 = np.r_[cfg.theta[2][3], cfg.theta[2][:3]]
    # the same Jacobians and poses as ours (column order aside): we time the same thing
    assert np.allclose(f1.jacob0(q1), cfg.J_f[0], atol=1e-12)
    assert np.allclose(f23[0].jacob0(q2)[:, [1, 2, 3, 0]], cfg.J_f[1], atol=1e-12)
    assert np.allclose(f23[1].jacob0(q3)[:, [1, 2, 3, 0]], cfg.J_f[2], atol=1e-12)
    assert np.allclose(f23[1].eval(q3)[:3, 3], cfg.fingertip_positions[2], atol=1e-12)

    def three():
        f1.jacob0(q1)
        f23[0].jacob0(q2)
        f23[1].jacob0(q3)

    return three


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=300, help="calls per round")
    ap.add_argument("--rounds", type=int, default=30, help="interleaved rounds (best kept)")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                    help="cpu: the thread's CPU time (default; robust to a loaded machine), wall")
    ap.add_argument("--no-freeze", dest="freeze", action="store_false",
                    help="leave the set-up's objects to the garbage collector's scans")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="time only these experiments' steps")
    args = ap.parse_args()
    fns = {}
    theta_obj = None
    names = [n for n in EXPERIMENTS if "duration" in load_config(n)]  # the closed-loop ones
    if args.only:
        names = [n for n in names if n in args.only or n == "object-tracking"]
    for name in names:
        fn, th = step_fn(name)
        fns[f"{name}_us"] = fn
        if name == "object-tracking":
            theta_obj = th
    fns["object-tracking-numpy_us"] = numpy_step_fn("object-tracking")
    fns["fk_us"] = fk_fn(theta_obj)
    try:
        fns["rtb_us"] = rtb_fn(theta_obj)
    except ImportError:
        print("roboticstoolbox-python is not installed, so there is no peer and no ratio: "
              "pip install roboticstoolbox-python")
    if args.freeze:
        gc.collect()
        gc.freeze()  # what the set-up made is not rescanned by every collection of the timing
    best = best_of(fns, args.repeat, args.rounds, args.clock)
    figures: dict[str, float | None] = {k: round(v, 2) for k, v in best.items()}
    for name in names:
        print(f"{name:<16} step {best[f'{name}_us']:8.1f} µs")
    ours = best["object-tracking_us"]
    figures["ours_us"] = round(ours, 2)
    print(f"object-tracking  step {best['object-tracking-numpy_us']:8.1f} µs on the NumPy path alone "
          f"({best['object-tracking-numpy_us'] / ours:.2f}× the compiled step)")
    print(f"FK + three finger Jacobians (ours) {best['fk_us']:8.1f} µs")
    if "rtb_us" in best:
        rtb = best["rtb_us"]
        figures["fk_ratio"] = round(best["fk_us"] / rtb, 3)
        figures["ratio"] = round(ours / rtb, 3)
        figures["numpy_ratio"] = round(best["object-tracking-numpy_us"] / rtb, 3)
        print(f"RTB three jacob0 calls             {rtb:8.1f} µs")
        print(f"FK / RTB = {best['fk_us'] / rtb:.2f} (target ≤ 1); object step / RTB = {ours / rtb:.2f} (target ≤ 2)")
    else:
        figures.update(rtb_us=None, fk_ratio=None, ratio=None)
    figures["clock"] = args.clock
    figures["gc_frozen"] = args.freeze
    figures["load_average_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
