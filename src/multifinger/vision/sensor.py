"""The rendered camera: the sensor seam (``measure(scene) -> ImageFeatures``) closed through
images — render an RGB-D frame of the plant's ground truth, pass it through the Kinect v1
model (:mod:`multifinger.vision.noise`), run the colour detector.

Unlike :class:`~multifinger.sensors.IdealCamera`, the features carry the errors of a real
pipeline (pixel quantisation of the blob, occlusion by the fingers, depth noise and range
gate, the age of a 30 Hz frame) and drop out with ``valid=False`` and a reason when the
ball is not measurable.

Frame timing.  Frames are captured on the noise model's 30 Hz grid t_k (:class:`FrameClock`).
A read at scene time t returns the features of the last frame, captured at t_k ≤ t (up to
33 ms before); reads within one frame period return the same frame (held, not re-rendered).
The frame shows the scene *at t_k*: the camera keeps the last few scenes it was given and
interpolates the ball centre and the finger points linearly between the two that bracket
t_k (the kinematic plant moves each motor at a constant rate within a hold, so this is exact
to first order in the step).  The first frame, with nothing older to interpolate from, shows
the first scene.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..camera import Camera, CameraMotion
from ..measurement import CameraPose, ImageFeatures
from ..sensors import Scene
from .detect import BallDetector, Detection, HSVRange
from .noise import FrameClock, KinectNoise, make_noise
from .record import Frame
from .render import RED, Renderer, RenderOptions, scaled_camera

if TYPE_CHECKING:
    from .markerpose import MarkerPoseTracker, PalmMarker

#: default BGR fill used for each named detector colour
FILLS: dict[str, tuple[int, int, int]] = {"red": RED, "green": (40, 190, 40), "blue": (200, 60, 30),
                                          "yellow": (30, 210, 220)}
_FILL = FILLS  # the older private name (plants/mujoco imports it)


def ball_bgr(color) -> tuple[int, int, int]:
    """The BGR a ball of detector colour ``color`` is drawn in (a name of :data:`FILLS`;
    explicit HSV ranges: red)."""
    return FILLS.get(color, RED) if isinstance(color, str) else RED

#: RenderOptions fields that are sensor noise (the renderer's own, pre-noise-model effects)
_RENDER_NOISE = ("rgb_noise", "depth_noise_k", "depth_step_k")


def interpolate_scene(a: Scene, b: Scene, t: float) -> Scene:
    """The scene at time t between ``a`` (at a.t) and ``b`` (at b.t): ball centre and finger
    points linear in t, R_po of the nearer one; t is clamped to [a.t, b.t]."""
    if b.t <= a.t:
        return b
    s = float(np.clip((t - a.t) / (b.t - a.t), 0.0, 1.0))
    fa, fb = a.finger_points or [], b.finger_points or []
    if len(fa) == len(fb) and all(np.shape(x) == np.shape(y) for x, y in zip(fa, fb, strict=True)):
        fingers = [np.asarray(x, float) + s * (np.asarray(y, float) - np.asarray(x, float))
                   for x, y in zip(fa, fb, strict=True)]
    else:
        fingers = list(fa if s < 0.5 else fb)
    centre = np.asarray(a.ball_center, float) + s * (np.asarray(b.ball_center, float)
                                                      - np.asarray(a.ball_center, float))
    return Scene(centre, b.ball_radius, a.R_po if s < 0.5 else b.R_po, fingers, float(t))


class RenderedCamera:
    """Render → Kinect noise → detect sensor.

    ``camera``       the RGB camera (intrinsics/extrinsics) — the depth image is registered
                     to it (``options.depth_size`` for another resolution);
    ``ball_radius``  the radius the *vision system* assumes (m), used for depth = surface + r;
                     the rendered ball uses ``scene.ball_radius``;
    ``color``        detector colour name (``"red"``, ``"green"``, ``"blue"``, ``"yellow"``) or
                     HSV ranges; the ball is rendered in a matching BGR unless
                     ``options.ball_bgr`` was set explicitly via ``options``;
    ``options``      :class:`RenderOptions` (what is drawn, the range gate), or a dict of its
                     fields applied on top of the Kinect preset (handy from a TOML table,
                     e.g. ``{finger_radius = 0.01}``); its noise fields (``rgb_noise``,
                     ``depth_noise_k``, ``depth_step_k``) only with ``noise = "renderer"``;
    ``noise``        ``"kinect-v1"`` (default: :class:`KinectNoise`), a dict of KinectNoise
                     fields over its defaults, ``"none"`` (clean frames) or ``"renderer"``
                     (the renderer's older built-in Kinect-like effects);
    ``seed``         seed of the noise (and of the frame grid's phase) — runs are reproducible;
    ``draw_fingers`` draw the fingers (occluders); None: ``options.fingers`` (default True);
    ``frame_rate``   the camera's frames per second (default 30, the Kinect's); 0 or None:
                     render a new frame at every read, at the read's time;
    ``frame_phase``  offset (s) of the frame grid against t = 0; None: drawn from ``seed``;
    ``require_depth`` True (default): a frame without a usable depth (NaN window, below the
                     sensor range) is a dropout — what HVS needs.  False: the centroid/area
                     stay valid with ``depth = NaN`` and the reason filled — what IBVS at
                     close range (inside the Kinect's 0.8 m) needs.
    ``detector_kw``  extra :class:`BallDetector` arguments (``min_area``, ``max_occlusion``…).

    ``last`` keeps the last (rgb, depth, Detection) for logging/visualisation;
    ``frame_sink`` (None, or a callable taking a :class:`~multifinger.vision.record.Frame`)
    is given every frame captured, as the detector sees it (``--record-frames``);
    ``frame_time`` the capture time of the last frame and ``frame_age`` how old it was at the
    last read (s); :meth:`describe` the sensing set-up for a run's record.
    """

    def __init__(
        self,
        camera: Camera,
        ball_radius: float,
        color: str | Sequence[HSVRange] = "red",
        options: RenderOptions | dict | None = None,
        *,
        require_depth: bool = True,
        noise: str | dict | None = "kinect-v1",
        seed: int | None = 0,
        draw_fingers: bool | None = None,
        frame_rate: float | None = 30.0,
        frame_phase: float | None = None,
        **detector_kw,
    ):
        if not ball_radius > 0:
            raise ValueError(f"ball radius must be > 0 m, got {ball_radius}")
        if draw_fingers is not None and not isinstance(draw_fingers, (bool, np.bool_)):
            raise ValueError(f"draw_fingers must be true or false, got {draw_fingers!r}")
        if frame_rate is not None and not (isinstance(frame_rate, (int, float)) and frame_rate >= 0):
            raise ValueError(f"frame_rate must be ≥ 0 frames/s (0: a frame per read), got {frame_rate!r}")
        legacy = noise == "renderer"
        self.noise_name = noise if isinstance(noise, str) else ("none" if noise is None else "kinect-v1")
        self.seed = seed
        rate = float(frame_rate) if frame_rate else None
        self.noise: KinectNoise | None = None if legacy else make_noise(
            noise, seed=seed, frame_rate=rate, phase=frame_phase)
        if options is None or isinstance(options, dict):
            kw: dict[str, Any] = {"ball_bgr": ball_bgr(color)}
            user = dict(options or {})
            if not legacy:
                set_noise = [k for k in _RENDER_NOISE if user.get(k)]
                if set_noise:
                    raise ValueError(f"rendered camera options {set_noise} are the renderer's own noise; with "
                                     f"noise = {self.noise_name!r} that would be two noise models (use "
                                     "noise = 'renderer' for the renderer's)")
                kw.update({k: 0.0 for k in _RENDER_NOISE})
            if seed is not None:
                kw["seed"] = seed
            kw.update(user)
            for key in ("ball_bgr", "finger_bgr", "background_bgr", "depth_size"):
                if key in kw and kw[key] is not None:
                    kw[key] = tuple(kw[key])
            if draw_fingers is not None:
                kw["fingers"] = bool(draw_fingers)
            try:
                options = RenderOptions.kinect(**kw)
            except TypeError as exc:
                raise ValueError(f"rendered camera options: {exc}") from exc
        elif draw_fingers is not None:
            options.fingers = bool(draw_fingers)
        self.camera = camera
        self.options = options
        self.renderer = Renderer(camera, options)
        dkw: dict[str, Any] = dict(min_depth=options.min_depth, max_depth=options.max_depth)
        dkw.update(detector_kw)
        try:
            self.detector = BallDetector(color, ball_radius=ball_radius, camera=camera,
                                         require_depth=require_depth, **dkw)
        except TypeError as exc:
            raise ValueError(f"rendered camera: unknown option ({exc})") from None
        if rate is None:
            self.clock: FrameClock | None = None
        elif self.noise is not None:
            self.clock = self.noise.clock
        else:
            phase = frame_phase
            if phase is None:
                phase = float(np.random.default_rng([0 if seed is None else int(seed), 0x5EED]).uniform(0, 1 / rate))
            self.clock = FrameClock(rate, float(phase))
        self.last: tuple[np.ndarray, np.ndarray, Detection] | None = None
        self.frame_sink: Callable[[Frame], None] | None = None
        self.dropouts = 0
        self.frames = 0
        self.frame_time = float("nan")
        self.frame_age = float("nan")
        self._scenes: deque[Scene] = deque(maxlen=8)
        self._frame_k: int | None = None
        self._features: ImageFeatures | None = None
        self.motion: CameraMotion | None = None
        self.pose_tracker: MarkerPoseTracker | None = None

    def set_motion(self, motion: CameraMotion, marker: PalmMarker | None = None,
                   tracker: MarkerPoseTracker | None = None) -> None:
        """Move the camera relative to the palm (future work iv): every frame is rendered
        from ``motion``'s pose at its capture time, with ``marker`` drawn on the palm; the
        features carry the pose ``tracker`` estimates from the frame (``CameraPose(source=
        "marker")``), or the true pose and rates without a tracker."""
        o = self.options
        self.options = replace(o, marker=marker) if marker is not None else o
        base = motion.base
        cam = Camera(base.fx, base.fy, base.cx, base.cy, base.width, base.height, base.R_cp, base.r_cp)
        self.renderer = Renderer(cam, self.options)  # its own camera: the task's stays at rest
        self.motion, self.pose_tracker = motion, tracker

    def _pose_at(self, t_f: float) -> None:
        assert self.motion is not None
        R, r = self.motion.pose(t_f)
        rc = self.renderer
        rc.camera.R_cp, rc.camera.r_cp = R, r
        if rc.depth_camera is not rc.camera:
            dc = rc.depth_camera
            rc.depth_camera = scaled_camera(rc.camera, dc.width, dc.height)

    def describe(self) -> dict:
        """The sensing set-up: camera kind, noise model (its parameters), seed, frame rate."""
        return {"camera": "rendered", "noise": self.noise_name, "seed": self.seed,
                "noise_params": None if self.noise is None else self.noise.describe(),
                "frame_rate": None if self.clock is None else self.clock.rate,
                "frame_phase": None if self.clock is None else self.clock.phase,
                "fingers": bool(self.options.fingers),
                **({} if self.motion is None else
                   {"camera_pose": "true" if self.pose_tracker is None else "marker"})}

    def _scene_at(self, t: float) -> Scene:
        hist = list(self._scenes)
        if t <= hist[0].t:
            return hist[0]
        for a, b in zip(hist[:-1], hist[1:], strict=True):
            if a.t <= t <= b.t:
                return interpolate_scene(a, b, t)
        return hist[-1]

    def measure(self, scene: Scene) -> ImageFeatures:
        """Features of the last frame captured at or before ``scene.t``; never raises on scene
        content (a ball behind the camera, out of view or occluded is a dropout with a reason)."""
        t = float(scene.t)
        if self._scenes and t < self._scenes[-1].t:  # time went back: a new run
            self._scenes.clear()
            self._frame_k = None
        self._scenes.append(scene)
        if self.clock is None:
            t_f, k = t, None
        else:
            k = self.clock.index(t)
            t_f = self.clock.time(k)
            if k == self._frame_k and self._features is not None:
                self.frame_age = t - t_f
                return self._features  # the same frame, held
        self.frame_time, self.frame_age = t_f, t - t_f
        self._frame_k = k
        self.frames += 1
        self._features = feats = self._capture(self._scene_at(t_f) if k is not None else scene, t_f)
        if not feats.valid:
            self.dropouts += 1
        return feats

    def _capture(self, scene: Scene, t_f: float) -> ImageFeatures:
        if self.motion is not None:
            self._pose_at(t_f)
        try:
            rgb, depth = self.renderer.render(scene)
        except ValueError as exc:
            return ImageFeatures.invalid(f"render failed: {exc}")
        if self.noise is not None:
            rgb, depth = self.noise(rgb, depth, t_f)
        if self.frame_sink is not None:
            c = self.camera
            self.frame_sink(Frame(rgb, depth, t_f, (c.fx, c.fy, c.cx, c.cy, int(c.width), int(c.height)),
                                  self.frames - 1))
        det = self.detector.detect_full(rgb, depth)
        self.last = (rgb, depth, det)
        if self.motion is None:
            return det.features
        pose: CameraPose | None
        if self.pose_tracker is None:  # the true pose and rates of the frame
            w, rd = self.motion.rates(t_f)
            pose = CameraPose(self.renderer.camera.R_cp, self.renderer.camera.r_cp, w, rd, t_f, "true")
        else:
            pose = self.pose_tracker.update(rgb, t_f)
        return replace(det.features, camera_pose=pose)
