"""The MuJoCo RGB-D camera: frames of the plant's own state rendered by MuJoCo from a camera
matching our pinhole :class:`~multifinger.camera.Camera`, fed to the colour detector
(docs/physics.md §10)."""

from __future__ import annotations

import time as _time
from typing import Any

import mujoco
import numpy as np

from ...camera import Camera
from ...measurement import ImageFeatures
from .render import OffscreenRenderer, make_renderer

#: name of the camera :class:`MujocoCamera` adds to its copy of the plant's MJCF
CAMERA_NAME = "multifinger_camera"
_FINGER_GROUP = 3  # geom group of the finger geoms in the camera's model copy


def camera_pose_mjcf(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(pos, quat) of a MuJoCo camera with the pose of our :class:`~multifinger.camera.Camera`
    in the palm (= world) frame.  Ours: p_c = R_cp p_palm + r_cp, x right, y down, z forward;
    MuJoCo's camera frame: x right, y up, looking along −z — the same x, y and z negated."""
    R_pc = np.asarray(camera.R_cp, dtype=float).T  # columns: our camera axes in the palm frame
    pos = -R_pc @ np.asarray(camera.r_cp, dtype=float)
    xmat = R_pc @ np.diag([1.0, -1.0, -1.0])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, xmat.reshape(-1))
    return pos, quat


def principal_pixel(camera: Camera) -> tuple[float, float]:
    """MuJoCo's ``principalpixel`` for our principal point (cx, cy).

    MuJoCo's value is the offset of the image centre from the principal point, measured
    in image directions (x right, y down), with pixel centres at i + 0.5 (OpenGL) where
    ours are at integer i: (W/2 − (cx + ½), H/2 − (cy + ½)).  The sign convention was
    fixed by rendering (tests/test_mujoco_camera.py: with the opposite x sign the ball is
    2·(cx + ½ − W/2) ≈ 6.9 px off for the Kinect intrinsics)."""
    W, H = int(camera.width), int(camera.height)
    return W / 2.0 - (float(camera.cx) + 0.5), H / 2.0 - (float(camera.cy) + 0.5)


class MujocoCamera:
    """RGB-D frames of a :class:`MujocoPlant` rendered by MuJoCo, fed to the colour detector.

    The sensor seam (``measure(scene) -> ImageFeatures``) of
    :class:`~multifinger.vision.sensor.RenderedCamera`, but the frames come from MuJoCo's
    offscreen renderer of the plant's own state (contacts, the ball's true pose, the finger
    joints as the servos hold them), not from the plant's :class:`~multifinger.sensors.Scene`
    (the ``scene`` argument is ignored).

    ``plant_or_xml``  the plant (its ``xml``; each frame copies its ``data.qpos``) or an MJCF
                      string of :func:`~multifinger.export.to_mjcf` (then call
                      :meth:`measure_qpos`);
    ``camera``        our pinhole camera: the MJCF gets a camera ``multifinger_camera`` of the
                      same pose (:func:`camera_pose_mjcf`) and intrinsics (MuJoCo's
                      ``resolution``, ``focalpixel``, ``principalpixel``, ``sensorsize``), and
                      frames are rendered at ``camera.width × camera.height``;
    ``ball_radius``   the radius the vision system assumes (m);
    ``color``         detector colour; the ball is drawn in a matching flat (non-specular)
                      colour; nothing else in the scene is saturated (grey hand, black
                      background, sites hidden);
    ``options``       a dict of :class:`~multifinger.vision.render.RenderOptions` fields
                      (the ``[rendered]`` config table).  MuJoCo frames are noise-free: only
                      the range gate ``min_depth`` / ``max_depth`` (default: the Kinect's
                      0.8–3.5 m) is applied; ``ball_bgr`` sets the ball colour; other fields
                      are accepted and ignored;
    ``require_depth``, ``detector_kw``  as for :class:`RenderedCamera`.

    Depth: MuJoCo's depth buffer linearised with the model's znear/zfar (metres along the
    optical axis, i.e. the z_c a Kinect reports); pixels at the far plane (no geometry) are
    NaN ("no return").  ``last`` keeps the last (bgr, depth, Detection); ``render_wall``
    the seconds spent rendering (``n_frames`` frames); ``frame_sink`` (None, or a callable
    taking a :class:`~multifinger.vision.record.Frame`) is given every frame :meth:`measure`
    renders, stamped with the plant's time (``--record-frames``).
    """

    def __init__(self, plant_or_xml: Any, camera: Camera, ball_radius: float, color: Any = "red",
                 options: dict[str, Any] | None = None, *, require_depth: bool = True,
                 **detector_kw: Any):
        from ...vision.detect import BallDetector
        from ...vision.sensor import _FILL, RED  # TODO: vision's public name for the fills

        if not ball_radius > 0:
            raise ValueError(f"ball radius must be > 0 m, got {ball_radius}")
        opts = dict(options or {})
        if hasattr(plant_or_xml, "xml") and hasattr(plant_or_xml, "data"):
            if getattr(plant_or_xml, "ball", True) is None:
                raise ValueError("MujocoCamera needs a plant with a ball (this one was opened "
                                 "with ball=None)")
            self.plant, xml = plant_or_xml, plant_or_xml.xml
        elif isinstance(plant_or_xml, str):
            self.plant, xml = None, plant_or_xml
        else:
            raise ValueError("MujocoCamera needs a MujocoPlant or an MJCF string, got "
                             f"{type(plant_or_xml).__name__}")
        self.camera = camera
        self.width, self.height = int(camera.width), int(camera.height)
        bgr = opts.get("ball_bgr") or (_FILL.get(color, RED) if isinstance(color, str) else RED)
        self.ball_rgb = tuple(float(c) / 255.0 for c in tuple(bgr)[::-1])
        self.fingers = bool(opts.get("fingers", True))
        self.min_depth = float(opts.get("min_depth", 0.8))
        self.max_depth = float(opts.get("max_depth", 3.5))
        if not self.max_depth > self.min_depth >= 0:
            raise ValueError(f"depth range must satisfy 0 ≤ min_depth < max_depth, got "
                             f"{self.min_depth}, {self.max_depth}")
        self.xml = self._camera_xml(xml)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.cam_id = self.model.camera(CAMERA_NAME).id
        if self.plant is not None and self.plant.model.nq != self.model.nq:
            raise ValueError("camera model and plant model differ (nq)")
        self.option = mujoco.MjvOption()
        self.option.sitegroup[:] = 0  # sites are frames, not things a camera sees
        if not self.fingers:
            self.option.geomgroup[_FINGER_GROUP] = 0
        self._renderer: OffscreenRenderer | None = None
        kw: dict[str, Any] = dict(min_depth=self.min_depth, max_depth=self.max_depth)
        kw.update(detector_kw)
        self.detector = BallDetector(color, ball_radius=ball_radius, camera=camera,
                                     require_depth=require_depth, **kw)
        self.last: tuple[np.ndarray, np.ndarray, Any] | None = None
        self.dropouts = 0
        self.n_frames = 0
        self.render_wall = 0.0
        self.frame_sink: Any = None

    # ------------------------------------------------------------------ model
    def _camera_xml(self, xml: str) -> str:
        cam = self.camera
        W, H = self.width, self.height
        spec = mujoco.MjSpec.from_string(xml)
        pos, quat = camera_pose_mjcf(cam)
        c = spec.worldbody.add_camera()
        c.name = CAMERA_NAME
        c.pos = pos
        c.quat = quat
        c.resolution = [W, H]
        c.sensor_size = [float(W), float(H)]  # 1 length unit per pixel
        c.focal_pixel = [float(cam.fx), float(cam.fy)]
        c.principal_pixel = list(principal_pixel(cam))
        spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), W)
        spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), H)
        # the ball: flat colour (no specular highlight that would wash out the hue)
        mat = spec.add_material()
        mat.name = "multifinger_ball"
        mat.rgba = [*self.ball_rgb, 1.0]
        mat.specular = 0.0
        mat.shininess = 0.0
        mat.reflectance = 0.0
        mat.emission = 0.3
        for g in spec.geoms:
            if g.name == "ball_geom":
                g.material = "multifinger_ball"
                g.rgba = [*self.ball_rgb, 1.0]
            elif g.name != "palm_geom":  # phalanges and pads: hidden with fingers = false
                g.group = _FINGER_GROUP
        return spec.to_xml()

    def _render(self) -> tuple[np.ndarray, np.ndarray]:
        w0 = _time.perf_counter()
        if self._renderer is None:
            self._renderer = make_renderer(self.model, self.height, self.width)
        r = self._renderer
        r.update_scene(self.data, camera=self.cam_id, scene_option=self.option)
        rgb, depth = r.render_rgbd()  # colour and depth buffers of the same render
        depth = np.where(depth >= 0.999 * np.float32(r.far), np.float32(np.nan), depth)  # no geometry
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        self.render_wall += _time.perf_counter() - w0
        self.n_frames += 1
        return bgr, depth

    def render_qpos(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bgr uint8 H×W×3, depth float32 H×W in m, NaN = no return) at joint state qpos."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self._render()

    def measure_qpos(self, qpos: np.ndarray, t: float | None = None) -> ImageFeatures:
        """ImageFeatures of the ball rendered at joint state ``qpos`` (``t``: the frame's time,
        for the ``frame_sink``)."""
        bgr, depth = self.render_qpos(qpos)
        if self.frame_sink is not None:
            from ...vision.record import Frame

            c = self.camera
            self.frame_sink(Frame(bgr, depth, float(self.n_frames - 1 if t is None else t),
                                  (c.fx, c.fy, c.cx, c.cy, self.width, self.height), self.n_frames - 1))
        det = self.detector.detect_full(bgr, depth)
        self.last = (bgr, depth, det)
        if not det.features.valid:
            self.dropouts += 1
        return det.features

    def measure(self, scene: Any = None) -> ImageFeatures:
        """Render the plant's current state and detect the ball (``scene`` is ignored)."""
        if self.plant is None:
            raise ValueError("MujocoCamera built from an MJCF string: use measure_qpos(qpos)")
        return self.measure_qpos(self.plant.data.qpos, float(self.plant.t))

    def close(self) -> None:
        """Free the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
