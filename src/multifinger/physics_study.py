"""Physics studies on the MuJoCo plant: ``multifinger study grasp-margin`` sweeps friction μ,
ball mass, prehension gain λ_r and the object's frequency ω over the object-tracking
experiment (thesis 4.2.3: (3.33) with S_o = [0 1 0], S_r of (4.1)).

Every run is ``multifinger run object-tracking --plant mujoco`` with ``--set`` overrides
(``object.friction``, ``object.mass``, ``tasks.relative.gain``,
``tasks.object.reference.omega``, ``duration``): the same config, tasks, solver (ZOH gains,
motor saturation) and loop as the experiments, through
:func:`multifinger.experiments.runner.run_experiment`.  Results are read from the run's
metrics (the plant's grasp metrics: held, lost_at, forces, the ball's true tracking error).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .errors import ConfigError, PlantError
from .experiments.grasping import close_on_ball
from .model.hand import HandModel

#: the experiment every study run starts from
STUDY_CONFIG = "object-tracking"
#: λ_r = 0 is run with this gain: a task gain must be positive definite (Λ_d ≈ Λ here)
LAMBDA_R_ZERO = 1e-12


def default_grasp(hand: HandModel, radius: float = 0.0362, center=(0.0, 0.0, 0.10),
                  theta_scissor: float = -0.2) -> tuple[np.ndarray, np.ndarray]:
    """(θ_a0, centre) of a Robotiq pinch grasp of a ball at ``center`` (m): every fingertip
    touching the sphere (the experiments' grasp search, ``grasping.close_on_ball``)."""
    c = np.asarray(center, dtype=float)
    theta, _ = close_on_ball(hand, c, radius, theta_scissor)
    return theta, c


def study_overrides(config: dict, *, mu: float | None = None, mass: float | None = None,
                    lambda_r: float | None = None, omega: float | None = None,
                    T: float | None = None) -> dict:
    """The ``--set`` overrides of one study run on ``config``: object.friction (μ),
    object.mass (kg), the gain λ_r of every relative task (0 → ``LAMBDA_R_ZERO``), the
    angular frequency ω of every object task's reference, duration (s)."""
    ov: dict = {}
    if T is not None:
        ov["duration"] = float(T)
    if mu is not None:
        ov["object.friction"] = float(mu)
    if mass is not None:
        ov["object.mass"] = float(mass)
    tasks = config.get("tasks", [])
    if lambda_r is not None:
        rel = [t["name"] for t in tasks if t.get("type") == "relative"]
        if not rel:
            raise ConfigError(f"config {config.get('name')!r} has no relative task for λ_r")
        for name in rel:
            ov[f"tasks.{name}.gain"] = float(lambda_r) if lambda_r > 0 else LAMBDA_R_ZERO
    if omega is not None:
        obj = [t["name"] for t in tasks if t.get("type") == "object" and "omega" in t.get("reference", {})]
        if not obj:
            raise ConfigError(f"config {config.get('name')!r} has no object task with a periodic "
                              "reference for ω")
        for name in obj:
            ov[f"tasks.{name}.reference.omega"] = float(omega)
    return ov


def tracking_run(*, mu: float = 1.0, mass: float = 0.05, lambda_r: float = 10.0,
                 T: float = 60.0, omega: float | None = None, out: str | Path | None = None,
                 plant_options: dict | None = None, config: str | dict = STUDY_CONFIG,
                 overrides: list[str] | dict | None = None) -> dict:
    """One study run: ``config`` (default object-tracking) on the MuJoCo plant through the
    experiments' run machinery, with μ, mass, λ_r, ω and T set as ``--set`` overrides
    (``overrides``: more of them, applied after).  Returns the run's metrics (``grasp``: the
    plant's grasp metrics).  ``out``: the run's folder (default: a temporary one, removed)."""
    from .experiments.runner import apply_overrides, load_config, run_experiment

    cfg = load_config(config) if isinstance(config, str) else config
    ov = study_overrides(cfg, mu=mu, mass=mass, lambda_r=lambda_r, omega=omega, T=T)
    # the study measures how the acquired grasp holds under motion: it starts on that grasp,
    # not from 4.2.3's rig (``--set plant.physics.start=grasped``; overrides may say "open")
    ov = {"plant.physics.start": "grasped", **ov}
    cfg = apply_overrides(apply_overrides(cfg, ov), overrides)
    with contextlib.ExitStack() as stack:
        folder = out if out is not None else stack.enter_context(
            tempfile.TemporaryDirectory(prefix="multifinger-study-"))
        res = run_experiment(cfg, out=folder, plant="mujoco", plant_options=plant_options,
                             plots=False, progress=False)
    return res.metrics


#: the name this function had while the study also had a loop of its own
runner_tracking_run = tracking_run


def margin_row(base: dict, combo: tuple[float, float, float, float], duration: float,
               out: str | Path) -> dict:
    """One grasp-margin run, (ω, λ_r, mass, μ) = ``combo`` on ``base`` for ``duration`` s, as a
    row: held, lost_at, the smallest pad normal force, the friction used, the true tracking
    error and drift; a failed grasp is a data point (held False), a crashed run has held None
    and its ``error``."""
    om, lam, mass, mu = combo
    keys = dict(omega=om, mu=mu, mass=mass, lambda_r=lam)
    try:
        sub = os.path.join(str(out), "runs", f"w{om:.3g}_mu{mu:g}_m{mass:g}_lr{lam:g}")
        g = tracking_run(mu=mu, mass=mass, lambda_r=lam, T=duration, omega=om, out=sub,
                         config=base)["grasp"]
        fnmin = min(v["min"] for v in g["normal_force"].values())
        return dict(**keys, held=g["held"], lost_at=g["lost_at"], fn_min=fnmin,
                    friction_ratio_max=g["friction_ratio_max"],
                    tracking_error_max_after_10s_mm=g.get("tracking_error_max_after_10s_mm"),
                    tracking_error_rms_mm=g.get("tracking_error_rms_mm"),
                    drift_max_mm=g["drift_max_mm"], error=None, grasp_failure=None)
    except PlantError as exc:  # the grasp failed (acquisition/physics): a data point
        return dict(**keys, held=False, lost_at=0.0, fn_min=None, friction_ratio_max=None,
                    tracking_error_max_after_10s_mm=None, tracking_error_rms_mm=None,
                    drift_max_mm=None, error=None, grasp_failure=str(exc))
    except Exception as exc:  # noqa: BLE001 - a crashed run is no data: held unknown
        return dict(**keys, held=None, lost_at=None, fn_min=None, friction_ratio_max=None,
                    tracking_error_max_after_10s_mm=None, tracking_error_rms_mm=None,
                    drift_max_mm=None, error=f"{type(exc).__name__}: {exc}")


def margin_chunk(base: dict, combos: list, duration: float, out: str, start: int,
                 stop: int) -> dict:
    """Runs start..stop−1 of the study's (ω, λ_r, mass, μ) list (one Dask task)."""
    return {"start": start, "stop": stop,
            "rows": [margin_row(base, tuple(combos[i]), duration, out) for i in range(start, stop)]}


def study_combos(a) -> list[tuple[float, float, float, float]]:  # a: the parsed arguments
    """The runs of a grasp-margin study, (ω, λ_r, mass, μ), μ varying fastest."""
    return [(om, lam, mass, mu) for om in a.omega for lam in a.lambda_r for mass in a.mass
            for mu in a.mu]


def cli_study(argv: list[str] | None = None) -> int:
    """``multifinger study grasp-margin [--mu ...] [--mass ...] [--lambda-r ...] [--omega ...]
    [-T s] [--config NAME] [--set KEY=VALUE ...] [-o DIR] [--workers K | --scheduler ADDRESS]
    [--chunk C] [--resume] [--json]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="multifinger study",
                                 description="Physics studies on the MuJoCo plant, through the "
                                             "experiments' loop (multifinger run --plant mujoco).")
    ap.add_argument("study", choices=["grasp-margin"])
    ap.add_argument("--mu", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.4, 1.0],
                    help="ball friction coefficients (object.friction)")
    ap.add_argument("--mass", type=float, nargs="+", default=[0.05, 0.2],
                    help="ball masses in kg (object.mass)")
    ap.add_argument("--lambda-r", type=float, nargs="+", default=[0.0, 10.0],
                    help=f"prehension gains in 1/s (relative task gain; 0 runs as {LAMBDA_R_ZERO:g})")
    ap.add_argument("-T", "--duration", type=float, default=20.0, help="seconds per run")
    ap.add_argument("--omega", type=float, nargs="+", default=[np.pi / 5, 2 * np.pi],
                    help="object sinusoid angular frequencies (rad/s); default: the thesis's "
                         "π/5 and a 10× faster 2π")
    ap.add_argument("--config", default=STUDY_CONFIG,
                    help="experiment name or .toml every run starts from (default object-tracking)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a further config override for every run, as in 'multifinger run'")
    ap.add_argument("-o", "--out", default="study-grasp-margin", help="output directory")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="run the runs on a local Dask cluster of K processes")
    where.add_argument("--scheduler", help="run the runs on an existing Dask cluster, tcp://HOST:8786")
    ap.add_argument("--chunk", type=int, default=1, help="runs per chunk (one Dask task; default 1)")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in DIR/chunks")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON line, last")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    for name, vals in (("mu", a.mu), ("mass", a.mass), ("lambda-r", a.lambda_r)):
        if any((not np.isfinite(v)) or v < 0 for v in vals) or (name == "mass" and min(vals) <= 0):
            print(f"multifinger: error: study: --{name} values must be finite and "
                  f"{'> 0' if name == 'mass' else '≥ 0'}", file=sys.stderr)
            return 2
    if a.duration <= 0:
        print("multifinger: error: study: --duration must be > 0", file=sys.stderr)
        return 2
    if (a.workers is not None and a.workers < 1) or a.chunk < 1:
        print("multifinger: error: study: --workers and --chunk must be ≥ 1", file=sys.stderr)
        return 2
    from .experiments.runner import apply_overrides, load_config
    from .study.chunks import fingerprint_of, run_chunks

    try:  # a bad config or override is an error before any run
        base = apply_overrides(load_config(a.config), a.set)
        study_overrides(base, mu=a.mu[0], mass=a.mass[0], lambda_r=a.lambda_r[0], omega=a.omega[0])
    except (ValueError, FileNotFoundError) as exc:
        print(f"multifinger study: error: {exc}", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    t0 = time.perf_counter()
    hdr = f"{'omega':>6} {'mu':>6} {'mass kg':>8} {'lambda_r':>8} {'held':>5} {'lost_at s':>9} " \
          f"{'fn_min N':>8} {'ft/fn max':>9} {'trk rms mm':>10} {'drift mm':>8}"
    print(f"loop: multifinger run {base.get('name', a.config)} --plant mujoco"
          f"{''.join(' --set ' + s for s in a.set)}, {a.duration:g} s per run")
    print(hdr, flush=True)
    combos = study_combos(a)
    out = Path(a.out)
    fp = fingerprint_of({"study": "grasp-margin", "config": base, "combos": combos,
                         "duration": a.duration, "chunk": a.chunk})
    manifest = {"study": "grasp-margin", "config": base.get("name", a.config), "runs": len(combos),
                "duration": a.duration, "chunk": a.chunk, "fingerprint": fp}

    def show(start: int, stop: int) -> None:  # a chunk was written: its rows, as they complete
        for row in json.loads((out / "chunks" / f"chunk_{start:09d}.json").read_text())["rows"]:
            _print_row(row)

    try:
        run_dir = os.path.abspath(a.out)  # the run folders, written by whichever worker runs them
        chunks = run_chunks(margin_chunk, lambda s, e: (base, combos, a.duration, run_dir, s, e),
                            len(combos), a.chunk, out, manifest, workers=a.workers,
                            scheduler=a.scheduler, resume=a.resume, label="grasp-margin",
                            progress=False if a.quiet else None, on_chunk=show,
                            mismatch="--resume needs the same config, overrides, sweep, duration "
                                     "and chunk as the study there (study.json)")
    except ValueError as exc:
        print(f"multifinger study: error: {exc}", file=sys.stderr)
        return 2
    rows = [r for c in chunks for r in c["rows"]]
    with open(os.path.join(a.out, "grasp_margin.json"), "w") as fh:
        json.dump({"duration": a.duration, "omega": list(a.omega), "loop": "runner",
                   "config": base.get("name", a.config), "overrides": list(a.set), "rows": rows},
                  fh, indent=2)
    # smallest μ that holds, per (mass, λ_r); crashed runs (held None) are not data
    errors = [r for r in rows if r["held"] is None]
    summary = margin_summary(rows, study_combos(a))
    print("smallest μ that held:", json.dumps(summary))
    try:
        _plot(rows, a, os.path.join(a.out, "grasp_margin.png"))
        print(f"wrote {a.out}/grasp_margin.json, {a.out}/grasp_margin.png "
              f"({time.perf_counter() - t0:.0f} s)")
    except ImportError:
        print(f"wrote {a.out}/grasp_margin.json (matplotlib missing: no plot)")
    if errors:
        print(f"multifinger: error: study: {len(errors)} of {len(rows)} runs crashed (ERR rows, "
              f"excluded from the summary; see 'error' in grasp_margin.json)", file=sys.stderr)
    if a.json:
        print(json.dumps({"study": "grasp-margin", "config": base.get("name", a.config),
                          "runs": len(rows), "duration": a.duration, "errors": len(errors),
                          "smallest_mu_held": summary}))
    return 1 if errors else 0


def margin_summary(rows: list[dict], combos: list) -> dict[str, float | None]:
    """The smallest μ that held, per (ω, mass, λ_r) (crashed runs are not data)."""
    summary: dict[str, float | None] = {}
    for om, lam, mass, _ in combos:
        held = [r["mu"] for r in rows if (r["omega"], r["lambda_r"], r["mass"]) == (om, lam, mass)
                and r["held"] is True]
        summary[f"omega={om:.3g},mass={mass:g},lambda_r={lam:g}"] = min(held) if held else None
    return summary


def _print_row(row: dict) -> None:
    """One line of the grasp-margin table (a crashed run also on stderr)."""
    def fmt(v, f="{:.3g}"):
        return "-" if v is None else f.format(v)

    om, mu, mass, lam = row["omega"], row["mu"], row["mass"], row["lambda_r"]
    if row["held"] is None:
        print(f"multifinger study: run omega={om:.3g} mu={mu:g} mass={mass:g} "
              f"lambda_r={lam:g} failed: {row['error']}", file=sys.stderr)
    held_s = "ERR" if row["held"] is None else ("yes" if row["held"] else "NO")
    print(f"{om:6.3g} {mu:6.3g} {mass:8.3g} {lam:8.3g} {held_s:>5} "
          f"{fmt(row['lost_at']):>9} {fmt(row['fn_min']):>8} "
          f"{fmt(row['friction_ratio_max']):>9} "
          f"{fmt(row['tracking_error_rms_mm']):>10} {fmt(row['drift_max_mm']):>8}",
          flush=True)


def _plot(rows: list[dict], a, path: str) -> None:  # a: the parsed study arguments
    """grasp_margin.png: time held and friction used against μ (a Figure: no pyplot state)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.5))
    ax = fig.subplots(1, 2)
    for om in a.omega:
        for lam in a.lambda_r:
            for mass in a.mass:
                rr = [r for r in rows if (r["omega"], r["lambda_r"], r["mass"]) == (om, lam, mass)
                      and r["held"] is not None]  # crashed runs are not data
                mus = [r["mu"] for r in rr]
                T = a.duration
                hold = [T if r["held"] else (r["lost_at"] or 0.0) for r in rr]
                lab = f"ω={om:.3g}, m={mass:g} kg, λr={lam:g}"
                ax[0].plot(mus, hold, "o-", label=lab)
                ax[1].plot(mus, [np.nan if r["friction_ratio_max"] is None else r["friction_ratio_max"]
                                 for r in rr], "o-", label=lab)
    ax[0].set_xscale("log")
    ax[0].set_xlabel("friction coefficient μ")
    ax[0].set_ylabel("time held (s)")
    ax[0].set_title(f"grasp held (run of {a.duration:g} s)")
    ax[1].set_xscale("log")
    mus = sorted({r["mu"] for r in rows})
    ax[1].plot(mus, mus, "k--", label="cone limit ft/fn = μ")
    ax[1].set_xlabel("friction coefficient μ")
    ax[1].set_ylabel("max tangential / normal force")
    ax[1].set_title("friction used")
    for x in ax:
        x.grid(True, alpha=0.3)
        x.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
