"""Camera sources behind one interface, and the sensor that closes the loop through them.

A source delivers :class:`~multifinger.vision.record.Frame` s (colour, registered depth or
None, time, intrinsics) through ``grab(t) -> Frame | None`` (the newest frame at run time t;
None before the first).  Sources, by ``--camera`` value:

``replay:DIR``   a recording (:mod:`multifinger.vision.record`): the last frame with time ≤ t;
``opencv:N``     ``cv2.VideoCapture`` device N, or ``opencv:URL`` a stream/file — RGB only;
``realsense``    Intel RealSense through ``pyrealsense2``, depth aligned to colour;
``kinect``       Kinect v1 through libfreenect's ``freenect``, depth registered to colour;
``rendered``     the numpy renderer (:class:`~multifinger.vision.sensor.RenderedCamera`).

A ``[camera] dist`` (OpenCV distortion coefficients) undistorts the frames of every source
before detection (:mod:`multifinger.vision.undistort`).

Device libraries are imported only when their source is chosen: a missing library is a
:class:`~multifinger.errors.ConfigError` naming what to install, a missing device a
:class:`~multifinger.errors.PlantError`.  :class:`SourceCamera` turns any source plus a
:class:`~multifinger.vision.detect.BallDetector` into the plant's ``measure(scene)`` camera.
"""

from __future__ import annotations

import bisect
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..camera import Camera
from ..errors import ConfigError, PlantError
from ..measurement import ImageFeatures
from ..sensors import Scene
from .detect import BallDetector, Detection
from .record import Frame, FrameRecorder, Recording
from .undistort import Undistorter

#: the ``--camera`` kinds (``opencv`` and ``replay`` take an argument after a colon)
CAMERA_KINDS = ("ideal", "rendered", "replay", "opencv", "realsense", "kinect")
#: sources that deliver no depth
RGB_ONLY = ("opencv",)

Intrinsics = tuple[float, float, float, float, int, int]
#: seconds a device may take to send its first frame (make_source_camera waits for it)
FIRST_FRAME_TIMEOUT = 5.0


def parse_camera(spec: str) -> tuple[str, str | None]:
    """``"replay:DIR"`` → ("replay", "DIR"); ``"rendered"`` → ("rendered", None); a bad value
    is a ConfigError listing the valid ones."""
    kind, sep, arg = str(spec).partition(":")
    valid = "ideal, rendered, replay:DIR, opencv:N|URL, realsense, kinect"
    if kind not in CAMERA_KINDS:
        raise ConfigError(f"unknown camera {spec!r}; valid: {valid}")
    if kind in ("replay", "opencv") and not arg:
        raise ConfigError(f"camera {kind!r} needs an argument ({kind}:{'DIR' if kind == 'replay' else 'N'}); valid: {valid}")
    if kind not in ("replay", "opencv") and sep:
        raise ConfigError(f"camera {kind!r} takes no argument, got {spec!r}")
    return kind, (arg or None)


def depth_tasks(tasks: list[dict]) -> list[str]:
    """Names of the config's [[tasks]] that need a depth image: every HVS task (its law (3.35)
    maps the image error through the measured depth z_c, whatever its rows — a frame without
    depth is a dropout for it), IBVS without a fixed z0 (its interaction matrix uses the
    measured depth)."""
    out = []
    for t in tasks:
        if t.get("type") == "hvs":
            out.append(str(t.get("name")))
        elif t.get("type") == "ibvs" and t.get("z0") is None:
            out.append(str(t.get("name")))
    return out


def check_source_tasks(spec: str, tasks: list[dict]) -> None:
    """Refuse (ConfigError) an RGB-only source — ``opencv:*``, or a recording without depth —
    for tasks that need depth, before any device is opened."""
    kind, arg = parse_camera(spec)
    rgb_only = kind in RGB_ONLY
    if kind == "replay":
        assert arg is not None
        rec = Recording(arg)  # reads frames.csv only
        rgb_only = not (rec.rows[0]["depth"] or rec.rows[0]["depth_exact"])
    if rgb_only:
        need = depth_tasks(tasks)
        if need:
            raise ConfigError(f"camera {spec!r} gives no depth, and task(s) {', '.join(need)} need it "
                              "(HVS, IBVS without z0): use realsense, kinect, rendered or a "
                              "replay with depth")


class FrameSource(Protocol):
    """What :class:`SourceCamera` needs of a source."""

    has_depth: bool

    def grab(self, t: float) -> Frame | None:
        """The newest frame at run time t (None: none yet)."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...

    def describe(self) -> dict:
        """The source for a run's record."""
        ...


class ReplaySource:
    """Frames of a recording: at run time t, the last one recorded at time ≤ t."""

    def __init__(self, folder: str | Path):
        self.rec = Recording(folder)
        self.folder = Path(folder)
        self.has_depth = bool(self.rec.rows[0]["depth"] or self.rec.rows[0]["depth_exact"])
        self._cache: tuple[int, Frame] | None = None

    def grab(self, t: float) -> Frame | None:
        """The last recorded frame with time ≤ t (the same object while it is the last)."""
        i = bisect.bisect_right(self.rec.times.tolist(), float(t)) - 1
        if i < 0:
            return None
        if self._cache is None or self._cache[0] != i:
            self._cache = (i, self.rec.frame(i))
        return self._cache[1]

    def close(self) -> None:
        """Nothing to release."""

    def describe(self) -> dict:
        """The recording played back."""
        return {"source": "replay", "folder": str(self.folder), "frames": len(self.rec)}


class LiveSource:
    """A device read in a background thread: ``read_raw() -> (bgr, depth m | None)`` blocks
    for the next frame; ``grab(t)`` returns the newest one not yet returned, stamped with t."""

    def __init__(self, name: str, read_raw: Callable[[], tuple[np.ndarray, np.ndarray | None]],
                 intrinsics: Intrinsics, has_depth: bool, release: Callable[[], None] | None = None):
        self.name, self.has_depth, self.intrinsics = name, has_depth, intrinsics
        self._read, self._release = read_raw, release
        self._lock = threading.Lock()
        self._latest: tuple[np.ndarray, np.ndarray | None] | None = None
        self._new = False
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._k = -1
        self._frame: Frame | None = None
        self._first = threading.Event()  # set by the first frame (or the reader's failure)
        self._thread = threading.Thread(target=self._loop, name=f"camera-{name}", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                img = self._read()
            except Exception as exc:  # reported at the next grab
                self.error = exc
                self._first.set()
                return
            with self._lock:
                self._latest, self._new = img, True
            self._first.set()

    def wait_first(self, timeout: float = FIRST_FRAME_TIMEOUT) -> None:
        """Block until the device has sent its first frame, so that a run starts on an image;
        a PlantError if it failed first or sent none within ``timeout`` s."""
        if not self._first.wait(timeout):
            raise PlantError(f"camera {self.name}: no frame within {timeout:g} s")
        if self.error is not None and self._latest is None:
            if isinstance(self.error, PlantError):
                raise self.error
            raise PlantError(f"camera {self.name}: {self.error}")

    def grab(self, t: float) -> Frame | None:
        """The newest device frame (a new Frame only when the device sent one since); a
        PlantError once the device failed (or a stream ended) and its last frame was taken."""
        with self._lock:
            img, new = self._latest, self._new
            self._new = False
        if self.error is not None and not new:
            if isinstance(self.error, PlantError):
                raise self.error
            raise PlantError(f"camera {self.name}: {self.error}")
        if img is not None and new:
            self._k += 1
            self._frame = Frame(img[0], img[1], float(t), self.intrinsics, self._k)
        return self._frame

    def close(self) -> None:
        """Stop the reader thread and release the device."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._release is not None:
            self._release()

    def describe(self) -> dict:
        """The device."""
        return {"source": self.name, "frames": self._k + 1, "intrinsics": list(self.intrinsics)}


def _intrinsics_of(camera: Camera) -> Intrinsics:
    return (camera.fx, camera.fy, camera.cx, camera.cy, int(camera.width), int(camera.height))


def open_opencv(arg: str, camera: Camera) -> LiveSource:
    """``opencv:N`` (device index) or ``opencv:URL`` — colour only; intrinsics from ``camera``.
    A video *file* is played at its own frame rate (as a camera would deliver it), not read
    as fast as it decodes."""
    import cv2

    cap = cv2.VideoCapture(int(arg) if arg.isdigit() else arg)
    if not cap.isOpened():
        raise PlantError(f"camera opencv:{arg}: cannot open the device or stream")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) if Path(arg).is_file() else 0.0
    period = 1.0 / fps if 0.0 < fps < 1000.0 else 0.0
    clock: dict[str, float | None] = {"next": None}

    def read() -> tuple[np.ndarray, np.ndarray | None]:
        if period:
            now = time.perf_counter()
            nxt = clock["next"]
            if nxt is not None and nxt > now:
                time.sleep(nxt - now)
            clock["next"] = max(now, nxt or now) + period
        ok, img = cap.read()
        if not ok:
            raise PlantError(f"camera opencv:{arg}: no more frames")
        return img, None

    return LiveSource(f"opencv:{arg}", read, _intrinsics_of(camera), False, cap.release)


def open_realsense(camera: Camera) -> LiveSource:
    """An Intel RealSense (pyrealsense2): colour BGR8 at the camera's size, depth aligned to it."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise ConfigError("camera realsense needs pyrealsense2: pip install pyrealsense2") from None
    W, H = int(camera.width), int(camera.height)
    pipe, cfg = rs.pipeline(), rs.config()
    cfg.enable_stream(rs.stream.color, W, H, rs.format.bgr8, 30)
    cfg.enable_stream(rs.stream.depth, W, H, rs.format.z16, 30)
    try:
        profile = pipe.start(cfg)
    except RuntimeError as exc:
        raise PlantError(f"camera realsense: cannot start ({exc})") from None
    scale = profile.get_device().first_depth_sensor().get_depth_scale()
    vs = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
    align = rs.align(rs.stream.color)

    def read() -> tuple[np.ndarray, np.ndarray | None]:
        fs = align.process(pipe.wait_for_frames())
        c, d = fs.get_color_frame(), fs.get_depth_frame()
        depth = np.asanyarray(d.get_data()).astype(np.float32) * np.float32(scale)
        depth[depth == 0] = np.nan
        return np.asanyarray(c.get_data()).copy(), depth

    return LiveSource("realsense", read, (vs.fx, vs.fy, vs.ppx, vs.ppy, vs.width, vs.height), True, pipe.stop)


def open_kinect(camera: Camera) -> LiveSource:
    """A Kinect v1 (libfreenect's ``freenect``): RGB → BGR, depth registered to it in mm."""
    try:
        import freenect
    except ImportError:
        raise ConfigError("camera kinect needs libfreenect's Python binding: apt install python3-freenect "
                          "(or build libfreenect with -DBUILD_PYTHON3=ON)") from None
    if freenect.sync_get_video() is None:
        raise PlantError("camera kinect: no Kinect found (is it plugged in and powered?)")

    def read() -> tuple[np.ndarray, np.ndarray | None]:
        v = freenect.sync_get_video()
        d = freenect.sync_get_depth(format=freenect.DEPTH_REGISTERED)
        if v is None or d is None:
            raise PlantError("camera kinect: the device stopped sending frames")
        depth = d[0].astype(np.float32) / np.float32(1000.0)
        depth[d[0] == 0] = np.nan
        return np.ascontiguousarray(v[0][:, :, ::-1]), depth

    return LiveSource("kinect", read, _intrinsics_of(camera), True, freenect.sync_stop)


def open_source(spec: str, camera: Camera) -> FrameSource:
    """The frame source of a ``--camera`` value (not ``ideal``/``rendered``, which have no source
    of their own)."""
    kind, arg = parse_camera(spec)
    if kind == "replay":
        assert arg is not None
        return ReplaySource(arg)
    if kind == "opencv":
        assert arg is not None
        return open_opencv(arg, camera)
    if kind == "realsense":
        return open_realsense(camera)
    if kind == "kinect":
        return open_kinect(camera)
    raise ConfigError(f"camera {spec!r} has no frame source")


class SourceCamera:
    """A source + a BallDetector as the plant's camera: ``measure(scene)`` detects the ball in
    the newest frame at ``scene.t`` (held while no new frame came), records it if asked.

    The scene is used only for its time: what is seen comes from the frames.  ``undistort``
    (an :class:`~multifinger.vision.undistort.Undistorter`, from ``[camera] dist``) removes
    the lens distortion before detection; the recorder keeps the frame as the source gave it
    (a replay with the same [camera] undistorts it again, identically)."""

    def __init__(self, source: FrameSource, detector: BallDetector, camera: Camera,
                 recorder: FrameRecorder | None = None, undistort: Undistorter | None = None):
        self.source, self.detector, self.camera, self.recorder = source, detector, camera, recorder
        self.undistort = undistort
        self._closed = False
        self.last: tuple[np.ndarray, np.ndarray | None, Detection] | None = None
        self.frames = self.dropouts = 0
        self.frame_time = self.frame_age = float("nan")
        self._frame: Frame | None = None
        self._features: ImageFeatures | None = None

    def measure(self, scene: Scene) -> ImageFeatures:
        """Features of the newest frame at ``scene.t``; a dropout (valid=False) before the first."""
        t = float(scene.t)
        frame = self.source.grab(t)
        if frame is None:
            return ImageFeatures.invalid("no camera frame yet")
        self.frame_age = t - frame.t
        if frame is self._frame and self._features is not None:
            return self._features
        self._frame, self.frame_time = frame, frame.t
        self.frames += 1
        if self.recorder is not None:
            self.recorder.write(frame)
        rgb, depth = frame.rgb, frame.depth
        if self.undistort is not None:
            rgb, depth = self.undistort(rgb, depth)
        det = self.detector.detect_full(rgb, depth)
        self.last = (rgb, depth, det)
        self._features = det.features
        if not det.features.valid:
            self.dropouts += 1
        return det.features

    def describe(self) -> dict[str, Any]:
        """The source and the frame counts."""
        out = {"camera": "source", **self.source.describe(), "frames_used": self.frames,
               "dropouts": self.dropouts}
        if self.undistort is not None and self.undistort.active:
            out["undistort"] = self.undistort.describe()
        return out

    def close(self) -> None:
        """Close the source and the recording (once; later calls do nothing)."""
        if self._closed:
            return
        self._closed = True
        self.source.close()
        if self.recorder is not None:
            self.recorder.close()


def make_source_camera(spec: str, camera: Camera, ball_radius: float, rendered: dict | None = None,
                       record: str | Path | None = None,
                       dist: Sequence[float] | None = None) -> SourceCamera:
    """The sensor of a source ``--camera`` value: the detector configured as the rendered
    camera's (the [rendered] table), so a replayed rendered run detects exactly as it did
    (with a source that gives no depth, ``require_depth`` is off: the tasks it may serve were
    checked by :func:`check_source_tasks`);
    ``dist``: the lens's distortion coefficients (``[camera] dist``), removed from each frame."""
    from .sensor import RenderedCamera

    detector = RenderedCamera(camera, ball_radius, **dict(rendered or {})).detector
    undistort = None if dist is None else Undistorter(camera, dist)  # ConfigError before a device opens
    source = open_source(spec, camera)
    if not source.has_depth:  # RGB only: [rendered] require_depth would drop every frame
        detector.require_depth = False
    wait = getattr(source, "wait_first", None)
    if wait is not None:  # a device: the run starts on its first frame
        try:
            wait()
        except BaseException:
            source.close()
            raise
    return SourceCamera(source, detector, camera, None if record is None else FrameRecorder(record),
                        undistort)
