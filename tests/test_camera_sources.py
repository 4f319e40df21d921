"""Camera sources: record → replay round trip, the recording format, RGB-only refusal, device
sources (skipped where their library is not installed)."""

from __future__ import annotations

import csv
import importlib.util

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from multifinger.camera import Camera  # noqa: E402
from multifinger.cli import main  # noqa: E402
from multifinger.errors import ConfigError, PlantError  # noqa: E402
from multifinger.experiments.run import run_experiment  # noqa: E402
from multifinger.sensors import Scene  # noqa: E402
from multifinger.vision import sources  # noqa: E402
from multifinger.vision.detect import BallDetector  # noqa: E402
from multifinger.vision.record import Frame, FrameRecorder, Recording, depth_to_mm, mm_to_depth  # noqa: E402

WALL_CLOCK = ("wall", "wall_time", "elapsed")  # none in log.csv today; excluded if they appear


def _log_rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    keep = [i for i, c in enumerate(rows[0]) if c not in WALL_CLOCK]
    return [[r[i] for i in keep] for r in rows]


def test_rendered_run_replays_bit_identical(tmp_path):
    over = ["duration=1.5"]
    frames = tmp_path / "frames"
    a = run_experiment("hvs-planar", tmp_path / "a", overrides=over, camera="rendered",
                       plant_options={"record_frames": str(frames)}, progress=False, plots=False, report=False)
    rec = Recording(frames)
    assert len(rec) > 5 and a is not None
    b = run_experiment("hvs-planar", tmp_path / "b", overrides=over, camera=f"replay:{frames}",
                       progress=False, plots=False, report=False)
    assert b is not None
    la, lb = (tmp_path / "a" / "log.csv").read_bytes(), (tmp_path / "b" / "log.csv").read_bytes()
    if WALL_CLOCK_IN := [c for c in _log_rows(tmp_path / "a" / "log.csv")[0] if c in WALL_CLOCK]:
        assert _log_rows(tmp_path / "a" / "log.csv") == _log_rows(tmp_path / "b" / "log.csv"), WALL_CLOCK_IN
    else:
        assert la == lb
    # the features changed over the run (the replay is not trivially constant)
    rows = _log_rows(tmp_path / "a" / "log.csv")
    assert len({tuple(r[1:]) for r in rows[1:]}) > 5


def test_replay_of_a_corrupted_recording_differs(tmp_path):
    """The round trip above can fail: blank a recorded frame and the replayed log moves."""
    over = ["duration=1.0"]
    frames = tmp_path / "frames"
    run_experiment("hvs-planar", tmp_path / "a", overrides=over, camera="rendered",
                   plant_options={"record_frames": str(frames)}, progress=False, plots=False, report=False)
    for f in sorted((frames / "rgb").glob("*.png"))[3:]:
        img = cv2.imread(str(f))
        cv2.imwrite(str(f), np.roll(img, 3, axis=1))  # the ball 3 px to the right
    run_experiment("hvs-planar", tmp_path / "b", overrides=over, camera=f"replay:{frames}",
                   progress=False, plots=False, report=False)
    assert (tmp_path / "a" / "log.csv").read_bytes() != (tmp_path / "b" / "log.csv").read_bytes()


def test_recording_format(tmp_path):
    """RGB lossless PNG, depth 16-bit mm PNG (0 = no return), exact depth only when mm lose bits."""
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    mm_depth = mm_to_depth(rng.integers(0, 4000, (48, 64)).astype(np.uint16))
    fine = mm_depth + np.float32(0.0003)
    rec = FrameRecorder(tmp_path)
    intr = (500.0, 501.0, 31.5, 23.5, 64, 48)
    rec.write(Frame(rgb, mm_depth, 0.1, intr, 0))
    rec.write(Frame(rgb, fine, 0.1 + 1 / 30, intr, 1))
    rec.write(Frame(rgb, None, 0.2, intr, 2))
    rec.close()
    png = cv2.imread(str(tmp_path / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    np.testing.assert_array_equal(png, np.where(np.isnan(mm_depth), 0, np.rint(mm_depth * 1000)).astype(np.uint16))
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "rgb" / "000000.png")), rgb)
    back = Recording(tmp_path)
    assert back.times.tolist() == [0.1, 0.1 + 1 / 30, 0.2]
    assert back.rows[0]["depth_exact"] == "" and back.rows[1]["depth_exact"] != ""
    f0, f1, f2 = back.frame(0), back.frame(1), back.frame(2)
    assert np.array_equal(f0.depth, mm_depth, equal_nan=True)
    assert np.array_equal(f1.depth, fine, equal_nan=True)
    assert f2.depth is None and f0.intrinsics == intr


def test_depth_mm_conversion():
    d = np.array([[np.nan, 0.0, 0.8005, 1.2344]], np.float32)
    mm = depth_to_mm(d)
    assert mm.tolist() == [[0, 0, round(0.8005 * 1000), 1234]]
    back = mm_to_depth(mm)
    assert np.isnan(back[0, 0]) and np.isnan(back[0, 1]) and abs(back[0, 3] - 1.234) < 1e-6


def test_replay_holds_the_last_frame_before_t(tmp_path):
    rec = FrameRecorder(tmp_path)
    img = np.zeros((8, 8, 3), np.uint8)
    for k, t in enumerate((0.0, 0.1, 0.2)):
        rec.write(Frame(img + k, None, t, (5.0, 5.0, 3.5, 3.5, 8, 8), k))
    src = sources.ReplaySource(tmp_path)
    assert src.grab(-0.01) is None
    assert src.grab(0.05).rgb[0, 0, 0] == 0 and src.grab(0.1).rgb[0, 0, 0] == 1
    assert src.grab(9.0).rgb[0, 0, 0] == 2 and not src.has_depth


def test_source_camera_detects_in_replayed_frames(tmp_path):
    """A red disc drawn at a known pixel is found there by the SourceCamera over a replay."""
    cam = Camera()
    img = np.full((480, 640, 3), 40, np.uint8)
    cv2.circle(img, (400, 200), 30, (0, 0, 230), -1)
    rec = FrameRecorder(tmp_path)
    rec.write(Frame(img, None, 0.0, (cam.fx, cam.fy, cam.cx, cam.cy, 640, 480), 0))
    rec.close()
    sc = sources.SourceCamera(sources.ReplaySource(tmp_path), BallDetector("red"), cam)
    f = sc.measure(Scene(np.zeros(3), 0.03, np.eye(3), [], 0.5))
    assert f.valid and np.allclose(f.centroid, [400, 200], atol=0.5)
    assert sc.measure(Scene(np.zeros(3), 0.03, np.eye(3), [], 0.6)) is f  # held
    assert sc.frames == 1


def test_parse_camera():
    assert sources.parse_camera("replay:/x/y") == ("replay", "/x/y")
    assert sources.parse_camera("opencv:0") == ("opencv", "0")
    assert sources.parse_camera("kinect") == ("kinect", None)
    for bad in ("webcam", "opencv", "replay:", "kinect:1"):
        with pytest.raises(ConfigError):
            sources.parse_camera(bad)


def test_opencv_refused_for_depth_tasks_before_opening(monkeypatch, capsys, tmp_path):
    def boom(*a, **k):
        raise AssertionError("a device was opened")

    monkeypatch.setattr(cv2, "VideoCapture", boom)
    rc = main(["run", "hvs-depth", "--camera", "opencv:0", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "gives no depth" in err and "task(s) hvs need it" in err
    assert len(err.strip().splitlines()) == 1


def test_depth_tasks_named():
    tasks = [{"type": "hvs", "name": "h", "rows": [0, 1, 2]}, {"type": "hvs", "name": "p", "rows": [0, 1]},
             {"type": "ibvs", "name": "i", "rows": [0]}, {"type": "ibvs", "name": "z", "rows": [0], "z0": 500.0}]
    # every HVS task: HybridVisualTask holds on a frame without depth, whatever its rows
    assert sources.depth_tasks(tasks) == ["h", "p", "i"]
    with pytest.raises(ConfigError, match="h, p, i"):
        sources.check_source_tasks("opencv:0", tasks)
    sources.check_source_tasks("realsense", tasks)  # has depth: no refusal


def test_opencv_missing_device_is_plant_error():
    with pytest.raises(PlantError, match="opencv"):
        sources.open_opencv("/nonexistent/video.avi", Camera())


def test_missing_device_exits_3(tmp_path, capsys):
    """ibvs-planar runs on RGB alone (z0 given): accepted, then the device is missing → exit 3."""
    rc = main(["run", "ibvs-planar", "--camera", f"opencv:{tmp_path / 'none.avi'}", "--out", str(tmp_path / "o"),
               "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 3 and "cannot open" in err and len(err.strip().splitlines()) == 1


def test_opencv_video_file_source(tmp_path):
    """opencv:FILE reads a video's frames through the same Frame interface."""
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV")
    for k in range(3):
        w.write(np.full((48, 64, 3), 60 * k, np.uint8))
    w.release()
    src = sources.open_opencv(str(path), Camera(width=64, height=48, cx=32, cy=24))
    try:
        f = None
        for _ in range(200):
            f = src.grab(0.0)
            if f is not None:
                break
            import time

            time.sleep(0.01)
        assert f is not None and f.rgb.shape == (48, 64, 3) and f.depth is None
    finally:
        src.close()


def test_record_frames_needs_a_frame_camera(tmp_path):
    with pytest.raises(ConfigError, match="record-frames"):
        run_experiment("hvs-planar", tmp_path / "o", overrides=["duration=0.2"], camera="ideal",
                       plant_options={"record_frames": str(tmp_path / "f")}, progress=False, plots=False)


@pytest.mark.parametrize("kind, module", [("realsense", "pyrealsense2"), ("kinect", "freenect")])
def test_device_library_missing_is_a_clear_error(kind, module):
    if importlib.util.find_spec(module) is not None:
        pytest.skip(f"{module} is installed")
    with pytest.raises(ConfigError, match="install"):
        sources.open_source(kind, Camera())


@pytest.mark.parametrize("kind, module", [("realsense", "pyrealsense2"), ("kinect", "freenect")])
def test_device_source_delivers_frames(kind, module):
    pytest.importorskip(module)
    try:
        src = sources.open_source(kind, Camera())
    except PlantError as exc:
        pytest.skip(f"no {kind} device: {exc}")
    try:
        import time

        f = None
        for _ in range(300):
            f = src.grab(0.0)
            if f is not None:
                break
            time.sleep(0.01)
        assert f is not None and f.rgb.dtype == np.uint8 and f.rgb.ndim == 3
        assert f.depth is not None and f.depth.shape == f.rgb.shape[:2]
    finally:
        src.close()


# --- lens distortion (camera.dist): the oracle is a frame distorted by cv2.projectPoints -----

DIST = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])  # k1, k2, p1, p2, k3: a wide-ish lens
DISC_BG, DISC_RED = np.array([40.0, 40.0, 40.0]), np.array([0.0, 0.0, 230.0])


def _disc_through_lens(cam, u0, v0, rad, dist, sub=6):
    """A red disc of the *pinhole* image (centre (u0, v0), radius rad px) seen through a lens
    with coefficients ``dist``: a dense grid of pinhole pixel positions around the disc is sent
    forward through cv2.projectPoints (the Brown–Conrady model) and each distorted pixel gets
    the fraction of the grid points landing in it that lie inside the disc.  No inverse of the
    distortion is used, so this is independent of the undistortion under test."""
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    m = rad + 25.0
    s = (np.arange(int(2 * m * sub)) + 0.5) / sub - m
    uu, vv = np.meshgrid(u0 + s, v0 + s)
    inside = ((uu - u0) ** 2 + (vv - v0) ** 2 <= rad ** 2).ravel()
    pts = np.stack([(uu.ravel() - cam.cx) / cam.fx, (vv.ravel() - cam.cy) / cam.fy, np.ones(uu.size)], 1)
    q, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.asarray(dist, float))
    q = q.reshape(-1, 2)
    W, H = int(cam.width), int(cam.height)
    iu, iv = np.rint(q[:, 0]).astype(int), np.rint(q[:, 1]).astype(int)
    ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
    idx = iv[ok] * W + iu[ok]
    tot = np.bincount(idx, minlength=H * W).astype(float)
    hit = np.bincount(idx, weights=inside[ok].astype(float), minlength=H * W)
    frac = np.divide(hit, tot, out=np.zeros_like(hit), where=tot > 0).reshape(H, W)
    img = DISC_BG[None, None, :] + frac[:, :, None] * (DISC_RED - DISC_BG)[None, None, :]
    return np.rint(img).astype(np.uint8)


def test_undistortion_recovers_the_pinhole_centroid(tmp_path):
    """A replayed frame taken through a known lens: with [camera] dist the detected centroid is
    the pinhole one (the disc's centre) to 0.05 px and the area within 3 %; without, it is
    several px off (the test can fail)."""
    from multifinger.vision.undistort import Undistorter

    cam = Camera()
    u0, v0, rad = 520.0, 390.0, 30.0  # far from the principal point: the lens moves it ≈ 10 px
    img = _disc_through_lens(cam, u0, v0, rad, DIST)
    pinhole = _disc_through_lens(cam, u0, v0, rad, np.zeros(5))
    depth = np.full(img.shape[:2], 0.9, np.float32)
    rec = FrameRecorder(tmp_path)
    rec.write(Frame(img, depth, 0.0, (cam.fx, cam.fy, cam.cx, cam.cy, 640, 480), 0))
    rec.close()
    area0 = BallDetector("red").detect_full(pinhole).features.area
    scene = Scene(np.zeros(3), 0.03, np.eye(3), [], 0.5)
    raw = sources.SourceCamera(sources.ReplaySource(tmp_path), BallDetector("red"), cam).measure(scene)
    und = sources.SourceCamera(sources.ReplaySource(tmp_path), BallDetector("red"), cam,
                               undistort=Undistorter(cam, DIST))
    f = und.measure(scene)
    assert raw.valid and f.valid
    assert np.linalg.norm(raw.centroid - [u0, v0]) > 5.0
    assert np.allclose(f.centroid, [u0, v0], atol=0.05), f.centroid
    assert abs(f.area - area0) < 0.03 * area0
    assert und.last is not None and und.last[1] is not None  # depth remapped alongside
    assert np.nanmax(np.abs(und.last[1][int(v0), int(u0)] - 0.9)) == 0  # nearest: no mixed depth
    assert und.describe()["undistort"]["dist"] == DIST.tolist()


def test_undistorter_zero_coefficients_pass_through_and_bad_ones_refused():
    from multifinger.vision.undistort import Undistorter

    cam = Camera()
    img = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    out, d = Undistorter(cam, [0, 0, 0, 0])(img, None)
    assert out is img and d is None
    with pytest.raises(ConfigError, match="4, 5, 8, 12 or 14"):
        Undistorter(cam, [0.1, 0.2, 0.3])
    with pytest.raises(ConfigError, match="640×480"):
        Undistorter(cam, DIST)(img[:100], None)


def test_camera_dist_reaches_a_replay_sensor(tmp_path):
    """[camera] dist (in the config or its camera file) is applied to a replay's frames; the
    rendered camera, a pinhole renderer, is not undistorted."""
    from multifinger.experiments import tomlio
    from multifinger.experiments.config import apply_overrides, load_config
    from multifinger.experiments.factory import build_experiment, make_plant

    cam = Camera()
    rec = FrameRecorder(tmp_path / "f")
    rec.write(Frame(np.zeros((480, 640, 3), np.uint8), None, 0.0, (cam.fx, cam.fy, cam.cx, cam.cy, 640, 480), 0))
    rec.close()
    (tmp_path / "cam.toml").write_text(tomlio.dumps({"camera": {"dist": DIST.tolist()}}))
    for over in (["camera.dist=[-0.2, 0.05, 0.001, -0.001, 0.0]"], [f"camera.file={tmp_path / 'cam.toml'}"]):
        built = build_experiment(apply_overrides(load_config("ibvs-planar"), over))
        p = make_plant(built, "kinematic", f"replay:{tmp_path / 'f'}")
        assert np.array_equal(p.sensor.undistort.dist, DIST)
        assert p.sensor.describe()["undistort"]["dist"] == DIST.tolist()
    with pytest.raises(ConfigError, match="camera.dist"):  # not a distortion model's length
        build_experiment(apply_overrides(load_config("ibvs-planar"), ["camera.dist=[0.1, 0.2]"]))
    built = build_experiment(apply_overrides(load_config("ibvs-planar"), [f"camera.dist={[0.01] * 7}"]))
    with pytest.raises(ConfigError, match="4, 5, 8, 12 or 14"):
        make_plant(built, "kinematic", f"replay:{tmp_path / 'f'}")


def test_kinematic_run_releases_a_device_camera(tmp_path):
    """opencv:FILE on the kinematic plant: the reader thread is stopped when the run ends."""
    import threading

    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    if not w.isOpened():
        pytest.skip("no MJPG writer in this OpenCV")
    img = np.full((480, 640, 3), 30, np.uint8)
    cv2.circle(img, (325, 270), 60, (0, 0, 220), -1)
    for _ in range(60):
        w.write(img)
    w.release()
    res = run_experiment("ibvs-planar", tmp_path / "o", overrides=["duration=0.5"], camera=f"opencv:{path}",
                         progress=False, plots=False, report=False)
    assert res.completed and res.metrics["sensing"]["frames_used"] >= 1
    assert not [t for t in threading.enumerate() if t.name.startswith("camera-opencv")]


def test_replay_without_depth_refused_for_depth_tasks(tmp_path):
    """A recording without depth is as RGB-only as opencv:N: refused for HVS before the run."""
    cam = Camera()
    rec = FrameRecorder(tmp_path / "f")
    rec.write(Frame(np.zeros((480, 640, 3), np.uint8), None, 0.0, (cam.fx, cam.fy, cam.cx, cam.cy, 640, 480), 0))
    rec.close()
    with pytest.raises(ConfigError, match="task\\(s\\) hvs need it"):
        run_experiment("hvs-planar", tmp_path / "o", overrides=["duration=0.2"], camera=f"replay:{tmp_path / 'f'}",
                       progress=False, plots=False, report=False)
    sources.check_source_tasks(f"replay:{tmp_path / 'f'}", [{"type": "ibvs", "name": "i", "rows": [0], "z0": 500.0}])
