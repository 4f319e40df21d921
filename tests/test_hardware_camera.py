"""Cameras with the hardware plants, end to end through the CLI: the Robotiq emulator (Modbus
RTU on a pty, in-process, real time — so every run here is ~1 s of control) with rendered
frames by default, recorded and replayed, a video file through the device path (opencv:FILE),
``--camera ideal`` only when asked; and MuJoCo's rendered frames recorded and replayed.

Oracles: the ball's image position is the pinhole projection (3.9)–(3.10) of the ball the
wrapper logs (truth, from the measured θ_a through the grasp) — not the renderer or the
detector; a replay's features are those the recorded run detected in the same frames."""

from __future__ import annotations

import csv
import json
import threading

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from multifinger.cli import main  # noqa: E402
from multifinger.experiments.config import load_config  # noqa: E402
from multifinger.experiments.factory import make_camera  # noqa: E402
from multifinger.vision.record import Recording  # noqa: E402

#: hvs-planar shortened: 1.2 s of control at h = 0.1 s, checks from 0.5 s
SHORT = ["--set", "duration=1.2", "--set", "tasks.hvs.settle=0.5", "--set", "tasks.relative.settle=0.5"]


def _run(tmp_path, name, *extra):
    out = tmp_path / name
    rc = main(["run", "hvs-planar", "--plant", "emulator", "--out", str(out), "--quiet", "--no-plots",
               *SHORT, *extra])
    rows = list(csv.DictReader(open(out / "log.csv", newline="")))
    return rc, json.loads((out / "metrics.json").read_text()), rows


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One emulator run with the default camera, its frames recorded."""
    tmp = tmp_path_factory.mktemp("hwcam")
    frames = tmp / "frames"
    rc, metrics, rows = _run(tmp, "rec", "--record-frames", str(frames))
    return tmp, frames, rc, metrics, rows


def test_emulator_sees_rendered_frames_by_default(recorded, capsys):
    """No --camera with the emulator: rendered frames of the measured state, said on the
    console and in metrics.json; the features are where the logged ball projects."""
    _, frames, rc, m, rows = recorded
    assert rc in (0, 1) and m["completed"] and m["plant"] == "emulator"
    assert m["camera"] == "rendered" and m["sensing"]["camera"] == "rendered"
    assert m["camera_frames"] >= len(rows) - 2 and m["camera_dropouts"] == 0
    cam = make_camera(load_config("hvs-planar")["camera"])
    err = []
    for r in rows:
        assert r["img_valid"] == "1"
        uv, _ = cam.project(np.array([float(r[f"truth_ball_{a}"]) for a in "xyz"]))
        err.append(np.hypot(float(r["img_x"]) - uv[0], float(r["img_y"]) - uv[1]))
    # a frame is up to 33 ms older than the read and the ball moves < 1 px in that time;
    # noise, pixel quantisation and the fingers' occlusion stay well inside 1 px (measured 0.16)
    assert max(err) < 1.0, err
    # the fingers moved the ball: the frames show the measured state, not a still image
    xs = [float(r["img_x"]) for r in rows]
    assert max(xs) - min(xs) > 1.0


def test_recorded_frames_are_on_the_runs_clock(recorded):
    _, frames, _, m, rows = recorded
    rec = Recording(frames)
    assert len(rec) == m["camera_frames"]
    t_log = [float(r["t"]) for r in rows]
    assert t_log[0] == 0.0
    # every frame was captured at most one 30 Hz period before a read of the log's clock
    assert rec.times[0] <= t_log[0] + 1e-9 and rec.times[0] > -1 / 30 - 1e-9
    assert rec.times[-1] <= t_log[-1] + 1e-9 and rec.times[-1] > t_log[-1] - 1 / 30 - 1e-9


def test_emulator_replays_the_recorded_frames(recorded, capsys):
    """--camera replay:DIR with the emulator: each feature the replayed run used is one the
    recorded run detected (the same detector, the same frames) — the emulator runs in real
    time, so which frame a read picks may differ, but not what a frame shows."""
    tmp, frames, _, m0, rows0 = recorded
    rc, m, rows = _run(tmp, "replay", "--camera", f"replay:{frames}")
    out = capsys.readouterr().out
    assert f"camera: replay:{frames}" in out
    assert m["completed"] and m["camera"] == f"replay:{frames}"
    assert m["sensing"]["source"] == "replay" and m["sensing"]["frames_used"] == m["camera_frames"] > 3
    seen = {(r["img_x"], r["img_y"], r["img_area"]) for r in rows0}
    got = [(r["img_x"], r["img_y"], r["img_area"]) for r in rows]
    assert all(g in seen for g in got), set(got) - seen
    assert len(set(got)) > 3


def test_emulator_ideal_camera_only_when_asked(tmp_path, capsys):
    rc, m, rows = _run(tmp_path, "ideal", "--camera", "ideal")
    out = capsys.readouterr().out
    assert m["camera"] == "ideal" and m["sensing"]["camera"] == "ideal"
    assert "camera: ideal — no image: features synthesised" in out
    assert "camera_frames" not in m


def test_emulator_with_a_video_device_source(tmp_path, capsys):
    """opencv:FILE — the device path (a reader thread, LiveSource; RGB only) — drives an
    emulator run of ibvs-planar (z0 given: no depth needed).  The video shows a red disc where
    the pinhole model (3.10) puts the ball at rest; the features are there; the reader thread
    is gone once the run is over."""
    cfg = load_config("ibvs-planar")
    cam = make_camera(cfg["camera"])
    centre = np.array(cfg["object"]["center"]) * 1e-3
    uv, z = cam.project(centre)
    rad = cam.fx * cfg["object"]["radius"] * 1e-3 / z
    img = np.full((480, 640, 3), 30, np.uint8)
    cv2.circle(img, (int(round(uv[0] * 16)), int(round(uv[1] * 16))), int(round(rad * 16)), (0, 0, 220), -1,
               cv2.LINE_AA, shift=4)
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV")
    for _ in range(300):  # 10 s at 30 frames/s, played at that rate: the run takes ≈ 1 s of it
        w.write(img)
    w.release()
    out = tmp_path / "video"
    main(["run", "ibvs-planar", "--plant", "emulator", "--out", str(out), "--quiet", "--no-plots",
          "--set", "duration=1.0", "--camera", f"opencv:{path}"])
    m = json.loads((out / "metrics.json").read_text())
    rows = list(csv.DictReader(open(out / "log.csv", newline="")))
    assert m["completed"], m.get("error")
    assert m["sensing"]["source"] == f"opencv:{path}" and m["camera_frames"] > 0
    assert f"camera: opencv:{path}" in capsys.readouterr().out
    assert rows and all(r["img_valid"] == "1" for r in rows)
    assert all(abs(float(r["img_x"]) - uv[0]) < 0.5 and abs(float(r["img_y"]) - uv[1]) < 0.5 for r in rows)
    assert not [t for t in threading.enumerate() if t.name.startswith("camera-")]


def test_hardware_plant_refuses_rgb_only_for_depth_before_opening(tmp_path, capsys, monkeypatch):
    """--plant robotiq --camera opencv:0 on a depth task: refused before the camera or the
    gripper is touched (exit 2)."""
    def boom(*a, **k):
        raise AssertionError("a device was opened")

    monkeypatch.setattr(cv2, "VideoCapture", boom)
    monkeypatch.setattr("multifinger.plants.robotiq.open_plant", boom)
    rc = main(["run", "hvs-depth", "--plant", "robotiq", "--port", "/dev/null", "--camera", "opencv:0",
               "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and "gives no depth" in err


def test_mujoco_rendered_frames_record_and_replay_bit_identical(tmp_path):
    """--plant mujoco --camera rendered --record-frames: MuJoCo's own frames, replayed on the
    same plant, give the same log.csv byte for byte."""
    pytest.importorskip("mujoco")
    frames = tmp_path / "f"
    base = ["run", "hvs-planar", "--plant", "mujoco", "--quiet", "--no-plots", "--set", "duration=0.5"]
    main([*base, "--camera", "rendered", "--record-frames", str(frames), "--out", str(tmp_path / "a")])
    rec = Recording(frames)
    assert len(rec) >= 5 and rec.times[0] == 0.0
    main([*base, "--camera", f"replay:{frames}", "--out", str(tmp_path / "b")])
    a, b = (tmp_path / "a" / "log.csv").read_bytes(), (tmp_path / "b" / "log.csv").read_bytes()
    assert a == b
    rows = list(csv.DictReader(open(tmp_path / "a" / "log.csv", newline="")))
    assert all(r["img_valid"] == "1" for r in rows)
