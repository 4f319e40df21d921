"""MuJoCo studies on Dask: ``study robustness --plant mujoco`` on a 2-worker local cluster
gives bitwise the trials of a serial run; a chunk whose worker is killed is retried and
nothing is lost; ``--resume`` after an interruption finishes with the same result; the
grasp-margin study's runs on the cluster equal the serial ones.  The wrappers the MuJoCo
trials add (θ_a delay, noise, the gripper's bytes) against the kinematic plant's own."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import multifinger as mf
from multifinger.measurement import Measurement
from multifinger.plants.kinematic import KinematicPlant
from multifinger.study.mujoco_trials import SensedPlant, quantized_rate
from multifinger.study.robustness import run_study

#: object-tracking for 4 simulated seconds (past the 3.2 s settle): a trial is ≈ 2 s of CPU
SHORT = ["duration=4.0"]
TRIALS = 4


def _rows(out: Path) -> list[dict]:
    rows = []
    for f in sorted((out / "chunks").glob("chunk_*.json")):
        rows += json.loads(f.read_text())["trials"]
    return sorted(rows, key=lambda r: r["trial"])


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    pytest.importorskip("mujoco")
    out = tmp_path_factory.mktemp("serial")
    s = run_study("object-tracking", TRIALS, seed=3, out=out, chunk=2, overrides=SHORT,
                  progress=False, plots=False, plant="mujoco")
    return s, _rows(out)


@pytest.mark.timeout(240)
def test_serial_trials_are_physics_runs_judged_on_the_truth(serial):
    s, rows = serial
    assert s["plant"] == "mujoco" and s["trials"] == TRIALS
    assert [r["trial"] for r in rows] == list(range(TRIALS))
    names = list(s["checks"])
    assert names[0] == "grasp.held"
    assert "object.truth.convergence_time" in names  # on_truth: the real ball's figure
    assert all(r["completed"] and r["error"] is None for r in rows), [r["error"] for r in rows]
    # the trials differ (their worlds do): not one run repeated
    vals = {r["checks"]["u.max_abs_all_after_first"]["value"] for r in rows}
    assert len(vals) == TRIALS
    for c in s["checks"].values():
        assert 0 <= c["ci95"][0] <= c["pass_rate"] <= c["ci95"][1] <= 1


@pytest.mark.timeout(300)
def test_two_worker_cluster_equals_serial_bitwise(serial, tmp_path):
    pytest.importorskip("distributed")
    s, rows = serial
    d = run_study("object-tracking", TRIALS, seed=3, out=tmp_path / "dask", chunk=1, workers=2,
                  overrides=SHORT, progress=False, plots=False, plant="mujoco")
    assert _rows(tmp_path / "dask") == rows  # every value, as JSON floats: bitwise
    assert d["checks"] == s["checks"]


@pytest.mark.timeout(300)
def test_a_killed_workers_chunk_is_retried_and_nothing_lost(serial, tmp_path):
    pytest.importorskip("distributed")
    psutil = pytest.importorskip("psutil")
    s, rows = serial
    killed: list[int] = []

    def kill_a_worker(start: int, stop: int) -> None:
        if killed:
            return
        from distributed import default_client

        client = default_client()  # the study's client (this callback runs in its thread)
        busy = [w for w, keys in client.processing().items() if keys]
        assert busy  # 3 one-trial chunks remain for 2 workers when the first completes
        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        psutil.Process(pid).kill()  # SIGKILL a worker that holds a chunk
        killed.append(pid)

    d = run_study("object-tracking", TRIALS, seed=3, out=tmp_path / "kill", chunk=1, workers=2,
                  overrides=SHORT, progress=False, plots=False, plant="mujoco",
                  on_chunk=kill_a_worker)
    assert killed  # a worker died mid-study ...
    assert not psutil.pid_exists(killed[0]) or psutil.Process(killed[0]).status() == psutil.STATUS_ZOMBIE
    # ... and its chunk ran again on a live one: every trial there, bitwise the serial ones
    assert _rows(tmp_path / "kill") == rows
    assert d["checks"] == s["checks"]


@pytest.mark.timeout(300)
def test_an_existing_cluster_through_its_scheduler_address(serial, tmp_path):
    """--scheduler tcp://HOST:PORT: a cluster started elsewhere (here: in this test)."""
    distributed = pytest.importorskip("distributed")
    s, rows = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None, silence_logs=40,
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        d = run_study("object-tracking", TRIALS, seed=3, out=tmp_path / "remote", chunk=2,
                      scheduler=address, overrides=SHORT, progress=False, plots=False,
                      plant="mujoco")
        assert len(cluster.workers) == 2  # the study left the cluster running
    assert _rows(tmp_path / "remote") == rows
    assert d["checks"] == s["checks"]


@pytest.mark.timeout(120)
def test_cli_json_line_names_the_plant(tmp_path):
    pytest.importorskip("mujoco")
    import subprocess
    import sys

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "multifinger.cli", "study", "robustness",
                        "object-tracking", "--plant", "mujoco", "--trials", "1", "--seed", "2",
                        "-o", str(out), "--json", "--quiet", "--no-plots", "--set", "duration=0.5"],
                       capture_output=True, text=True, timeout=110,
                       env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")})
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(last) == {"experiment", "trials", "seed", "checks", "plant"}
    assert last["plant"] == "mujoco" and last["trials"] == 1 and last["seed"] == 2
    assert list(last["checks"])[0] == "grasp.held"
    assert json.loads((out / "study.json").read_text())["plant"] == "mujoco"


@pytest.mark.timeout(300)
def test_resume_after_an_interruption_finishes_with_the_same_result(serial, tmp_path):
    s, rows = serial
    out = tmp_path / "cut"

    def stop(start: int, stop_: int) -> None:
        raise KeyboardInterrupt  # ^C right after the first chunk was written

    with pytest.raises(KeyboardInterrupt):
        run_study("object-tracking", TRIALS, seed=3, out=out, chunk=2, overrides=SHORT,
                  progress=False, plots=False, plant="mujoco", on_chunk=stop)
    written = sorted((out / "chunks").glob("chunk_*.json"))
    assert len(written) == 1 and not (out / "summary.json").exists()
    ran: list[tuple[int, int]] = []
    r = run_study("object-tracking", TRIALS, seed=3, out=out, chunk=2, overrides=SHORT,
                  progress=False, plots=False, plant="mujoco", resume=True,
                  on_chunk=lambda a, b: ran.append((a, b)))
    assert ran == [(2, 4)]  # the written chunk was not run again
    assert _rows(out) == rows
    assert r["checks"] == s["checks"]
    with pytest.raises(ValueError, match="--resume"):  # a kinematic study is another study
        run_study("object-tracking", TRIALS, seed=3, out=out, chunk=2, overrides=SHORT,
                  progress=False, plots=False, resume=True)


# ------------------------------------------------------------------ the reading/command wrapper
class _Stub:
    """θ̇_a = u exactly, clipped at the hand's limits (what the MuJoCo plant integrates)."""

    def __init__(self, hand, theta, h):
        self.hand, self.theta_a, self.h, self.t = hand, np.array(theta, float), h, 0.0

    def read(self):
        return Measurement(self.t, self.theta_a.copy())

    def command(self, u):
        self.theta_a = np.clip(self.theta_a + np.asarray(u) * self.h, self.hand.motor_lower,
                               self.hand.motor_upper)
        self.t += self.h


def test_sensed_plant_delay_noise_and_bytes_match_the_kinematic_plant():
    """Oracle: the kinematic plant's own delay (θ_a(t − d)) and byte quantisation, run on the
    same commands; the noise has σ and its own seed."""
    hand = mf.robotiq3f()
    th0 = np.array([0.3, 0.4, 0.5, -0.1])
    h, d = 0.1, 0.04
    rng = np.random.default_rng(1)
    us = [rng.uniform(-0.8, 0.8, 4) for _ in range(12)]
    for quantize in (False, True):
        kin = KinematicPlant(hand, th0, h, delay=d, quantize=quantize)
        sensed = SensedPlant(_Stub(hand, th0, h), hand, delay=d, quantize=quantize)
        for u in us:
            np.testing.assert_allclose(sensed.read().theta_a, kin.read().theta_a, atol=1e-12)
            kin.command(u)
            sensed.command(u)
        np.testing.assert_allclose(sensed.plant.theta_a, kin.theta, atol=1e-12)
    th = np.clip(th0, hand.motor_lower, hand.motor_upper)
    lower, upper = hand.motor_lower, hand.motor_upper
    rate, ref = quantized_rate(th, None, np.zeros(4), h, lower, upper)
    assert ref is not None and np.all(np.abs(rate) < 0.05)  # a still command stays (within a byte)
    noisy = SensedPlant(_Stub(hand, th0, h), hand, noise=0.01, seed=7)
    e = np.array([noisy.read().theta_a - th0 for _ in range(2000)])
    assert abs(e.std() - 0.01) < 0.001 and abs(e.mean()) < 0.001


# ------------------------------------------------------------------ the grasp-margin study
@pytest.mark.timeout(300)
def test_grasp_margin_on_two_workers_equals_serial_and_resumes(tmp_path, capsys):
    pytest.importorskip("mujoco")
    pytest.importorskip("distributed")
    from multifinger.physics_study import cli_study

    sweep = ["grasp-margin", "--mu", "0.05", "1", "--mass", "0.05", "--lambda-r", "10",
             "--omega", "0.628", "-T", "1", "--quiet", "--json"]
    assert cli_study([*sweep, "-o", str(tmp_path / "serial")]) == 0
    serial = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert cli_study([*sweep, "-o", str(tmp_path / "dask"), "--workers", "2"]) == 0
    dask = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = [json.loads((tmp_path / d / "grasp_margin.json").read_text())["rows"]
            for d in ("serial", "dask")]
    assert rows[0] == rows[1]  # every figure of every run, bitwise
    assert [r["held"] for r in rows[0]] == [False, True] and [r["error"] for r in rows[0]] == [None, None]
    assert dask == serial and serial["smallest_mu_held"] == {"omega=0.628,mass=0.05,lambda_r=10": 1.0}
    # an interrupted study: one run's chunk is gone; --resume runs that one alone, same result
    cut = tmp_path / "dask" / "chunks"
    (cut / "chunk_000000001.json").unlink()
    kept = (cut / "chunk_000000000.json").read_text()
    assert cli_study([*sweep, "-o", str(tmp_path / "dask"), "--resume"]) == 0
    table = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.split()[:1] == ["0.628"]]
    assert [r[1] for r in table] == ["1"]  # only the μ = 1 run ran again
    assert (cut / "chunk_000000000.json").read_text() == kept
    assert json.loads((tmp_path / "dask" / "grasp_margin.json").read_text())["rows"] == rows[0]
    assert cli_study([*sweep[:-2], "-T", "2", "-o", str(tmp_path / "dask"), "--resume"]) == 2
