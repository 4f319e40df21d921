"""Synthetic RGB-D camera: render the ball, the fingers and a background through a
:class:`~multifinger.camera.Camera`.

Conventions
-----------
* The RGB image is ``uint8`` of shape (H, W, 3) in **OpenCV BGR order**.
* The depth image is ``float32`` metric depth z (m, along the camera's optical axis, not
  the ray length), ``NaN`` where the sensor has no return (no surface, closer than
  ``min_depth``, farther than ``max_depth``).  It is *registered* to the RGB camera (same
  viewpoint); with ``depth_size`` it has another resolution, obtained by scaling the
  intrinsics (:func:`scaled_camera`).
* Pixel (row v, column u) samples the ray through the image point (x_v, y_v) = (u, v):
  pixel centres sit at integer coordinates, the OpenCV / image-moment convention, so a
  blob's moment centroid is directly comparable with :meth:`Camera.project`.
* Surfaces are exact ray intersections: ray–sphere for the ball and ray–capsule (a
  cylinder with two hemispherical caps, the union of a finite cylinder and two spheres)
  for every finger link between consecutive ``finger_points``.  The nearest hit wins, so
  fingers occlude the ball and vice versa.  Work is restricted to the bounding box of each
  primitive's image (computed from the sphere's image conic), which keeps a VGA frame
  within a few milliseconds.

A :class:`~multifinger.vision.markerpose.PalmMarker` (``RenderOptions.marker``) is drawn as a
textured square fixed on the palm (the printed ArUco marker and its white quiet zone),
occluded like any other primitive, its texture area-averaged over ``marker_supersample``²
sub-samples per pixel so its edges land sub-pixel (the pose of a moving camera is estimated
from it, vision/markerpose.py).

Sensor effects (all off by default; :meth:`RenderOptions.kinect` turns on Kinect-like
values): Gaussian RGB noise of σ ``rgb_noise`` grey levels, depth noise σ_z =
``depth_noise_k``·z², depth quantisation of the disparity 1/z with step ``depth_step_k`` (so the depth step is
≈ ``depth_step_k``·z², the law of a structured-light sensor), the range gate [``min_depth``,
``max_depth``], and anti-aliased ball/finger edges by supersampling the boundary pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..camera import Camera
from ..sensors import Scene

#: BGR colours (OpenCV order)
RED = (30, 30, 210)
GREY = (150, 150, 150)
DARK = (60, 60, 60)


@dataclass(frozen=True)
class Distractor:
    """A static object of the scene that is not the ball (palm frame, m), e.g. a red box
    that a colour detector could take for the ball (issue 13).

    ``kind`` ``"sphere"`` (``center``, ``radius``), ``"disc"`` (``center``, ``radius``,
    ``normal``) or ``"box"`` (``center``, ``half_size`` (3,), rotation ``R`` box→palm);
    ``bgr`` its colour (default the ball's red)."""

    kind: str
    center: tuple
    radius: float = 0.0
    normal: tuple = (0.0, 0.0, 1.0)
    half_size: tuple = (0.0, 0.0, 0.0)
    R: tuple | None = None
    bgr: tuple[int, int, int] = RED

    def __post_init__(self):
        if self.kind not in ("sphere", "disc", "box"):
            raise ValueError(f"distractor kind must be 'sphere', 'disc' or 'box', got {self.kind!r}")
        if np.shape(self.center) != (3,):
            raise ValueError(f"distractor center must be (x, y, z) m, got {self.center!r}")
        if self.kind in ("sphere", "disc") and not self.radius > 0:
            raise ValueError(f"a {self.kind} distractor needs a radius > 0 m, got {self.radius}")
        if self.kind == "disc" and not np.linalg.norm(self.normal) > 0:
            raise ValueError("a disc distractor needs a non-zero normal")
        if self.kind == "box":
            if np.shape(self.half_size) != (3,) or not np.all(np.asarray(self.half_size, float) > 0):
                raise ValueError(f"a box distractor needs half_size (3,) > 0 m, got {self.half_size!r}")
            if self.R is not None and np.shape(self.R) != (3, 3):
                raise ValueError("box rotation R must be 3×3")


@dataclass
class RenderOptions:
    """What to draw and which sensor effects to apply (SI units, grey levels 0–255)."""

    ball_bgr: tuple[int, int, int] = RED
    finger_bgr: tuple[int, int, int] = GREY
    background_bgr: tuple[int, int, int] = DARK
    finger_radius: float = 0.008  # m, capsule radius of the links
    fingers: bool = True  # draw scene.finger_points (occluders); False: the ball alone
    finger_clearance: bool = True  # push link points out of the ball to r + finger_radius
    background_depth: float | None = None  # m: a fronto-parallel wall; None → no return (NaN)
    shading: float = 0.25  # fraction of the colour modulated by Lambert shading (0 = flat)
    antialias: int = 1  # supersampling factor at primitive edges (1 = off)
    rgb_noise: float = 0.0  # σ of Gaussian pixel noise, grey levels
    depth_noise_k: float = 0.0  # σ_z = k z² (1/m)
    depth_step_k: float = 0.0  # disparity step (1/m): depth step ≈ k z²; 0 = continuous
    min_depth: float = 0.0  # m; closer → NaN (Kinect: 0.8 m)
    max_depth: float = np.inf  # m; farther → NaN (Kinect: 3.5 m)
    depth_size: tuple[int, int] | None = None  # (width, height) of the depth image
    fresh_noise: bool = False  # True: new RGB noise every frame (slower); False: noise bank
    seed: int | None = 0
    distractors: tuple = ()  # Distractor objects (or dicts of their fields) drawn with the scene
    marker: Any = None  # a vision.markerpose.PalmMarker (or a dict of its fields, m) on the palm, or None
    marker_supersample: int = 6  # sub-samples per pixel side of the marker's texture (area-averaged)

    def __post_init__(self):
        if self.finger_radius <= 0:
            raise ValueError(f"finger_radius must be > 0 m, got {self.finger_radius}")
        if not 0.0 <= self.shading <= 1.0:
            raise ValueError(f"shading must be in [0, 1], got {self.shading}")
        if int(self.antialias) < 1:
            raise ValueError(f"antialias must be an integer ≥ 1, got {self.antialias}")
        for name in ("rgb_noise", "depth_noise_k", "depth_step_k", "min_depth"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if not self.max_depth > self.min_depth:
            raise ValueError(f"max_depth ({self.max_depth}) must exceed min_depth ({self.min_depth})")
        self.distractors = tuple(d if isinstance(d, Distractor) else Distractor(**d) for d in self.distractors)
        if isinstance(self.marker, dict):  # a [rendered.options] marker table (SI units)
            from .markerpose import PalmMarker

            self.marker = PalmMarker(**self.marker)
        if int(self.marker_supersample) < 1:
            raise ValueError(f"marker_supersample must be an integer ≥ 1, got {self.marker_supersample}")
        if self.depth_size is not None:
            w, h = (int(x) for x in self.depth_size)
            if w < 1 or h < 1:
                raise ValueError(f"depth_size must be (width, height) ≥ 1, got {self.depth_size}")

    @staticmethod
    def kinect(**kw) -> RenderOptions:
        """Kinect-v1-like sensor effects (Table 4.2): 0.8–3.5 m range, σ_z ≈ 1.5 mm·(z/1 m)²,
        quantisation 1 cm at 2 m (disparity step 0.0025 /m), RGB noise σ = 2 grey levels."""
        base: dict[str, Any] = dict(rgb_noise=2.0, depth_noise_k=1.5e-3, depth_step_k=2.5e-3, min_depth=0.8,
                                    max_depth=3.5)
        base.update(kw)
        return RenderOptions(**base)


def scaled_camera(camera: Camera, width: int, height: int) -> Camera:
    """The same viewpoint sampled at another resolution (pixel-centre convention kept:
    x' + ½ = s (x + ½))."""
    sx, sy = width / camera.width, height / camera.height
    return Camera(
        camera.fx * sx, camera.fy * sy, (camera.cx + 0.5) * sx - 0.5, (camera.cy + 0.5) * sy - 0.5,
        int(width), int(height), camera.R_cp, camera.r_cp,
    )


# ------------------------------------------------------------------------------ geometry
def sphere_bbox(camera: Camera, c: np.ndarray, r: float, margin: int = 2) -> tuple[int, int, int, int] | None:
    """Pixel bounding box (u0, v0, u1, v1), half-open, of the image of the sphere with
    camera-frame centre ``c`` and radius ``r``; None if it is outside the image.  When the
    sphere is not entirely in front of the camera the whole image is returned."""
    W, H = camera.width, camera.height
    if c[2] <= r * 1.0001:
        return (0, 0, W, H) if c[2] + r > 0 else None
    k = float(c @ c - r * r)
    M = np.outer(c, c) - k * np.eye(3)  # cone: qᵀ M q ≥ 0 inside, q = (x, y, 1)
    D = np.linalg.inv(M)  # dual conic: tangent lines l satisfy lᵀ D l = 0
    out = []
    for i, (f, c0, _n) in enumerate(((camera.fx, camera.cx, W), (camera.fy, camera.cy, H))):
        # vertical/horizontal tangent line x_i = s  ↔  l = e_i − s e_3
        a, b, cc = D[2, 2], -2.0 * D[i, 2], D[i, i]
        disc = max(b * b - 4 * a * cc, 0.0)
        roots = np.array([(-b - np.sqrt(disc)) / (2 * a), (-b + np.sqrt(disc)) / (2 * a)])
        lo, hi = f * roots.min() + c0, f * roots.max() + c0
        out.append((int(np.floor(lo)) - margin, int(np.ceil(hi)) + margin + 1))
    (u0, u1), (v0, v1) = out
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W), min(v1, H)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


def _rays(camera: Camera, box, ss: int = 1):
    """Ray directions d = ((u − cx)/fx, (v − cy)/fy, 1) of the pixels in ``box`` (optionally
    ``ss``×``ss`` sub-samples per pixel, then shape (h·ss, w·ss))."""
    u0, v0, u1, v1 = box
    off = (np.arange(ss) + 0.5) / ss - 0.5
    us = (np.arange(u0, u1)[:, None] + off[None, :]).ravel()
    vs = (np.arange(v0, v1)[:, None] + off[None, :]).ravel()
    dx = ((us - camera.cx) / camera.fx)[None, :]
    dy = ((vs - camera.cy) / camera.fy)[:, None]
    return dx, dy


def ray_sphere(dx, dy, c, r):
    """Depth z (= ray parameter, d_z = 1) of the first hit of the rays (dx, dy, 1) with the
    sphere (c, r); +inf where missed."""
    dd = dx * dx + dy * dy + 1.0
    dc = dx * c[0] + dy * c[1] + c[2]
    disc = dc * dc - dd * (c @ c - r * r)
    hit = disc >= 0
    t = np.where(hit, (dc - np.sqrt(np.where(hit, disc, 0.0))) / dd, np.inf)
    t = np.where(t > 0, t, np.inf)
    return t


def ray_capsule(dx, dy, a, b, r):
    """Depth of the first hit of rays (dx, dy, 1) with the capsule of axis a→b, radius r
    (min over the finite cylinder and the two end spheres); +inf where missed."""
    t = np.minimum(ray_sphere(dx, dy, a, r), ray_sphere(dx, dy, b, r))
    ax = b - a
    L2 = ax @ ax
    if L2 <= 1e-18:
        return t
    # points o + t d at distance r from the axis line: |(t d − a) × ax|² = r² L²
    # with d·ax = p, a·ax = q:  |t d − a|² L² − (t p − q)² = r² L²
    p = dx * ax[0] + dy * ax[1] + ax[2]
    q = a @ ax
    dd = dx * dx + dy * dy + 1.0
    da = dx * a[0] + dy * a[1] + a[2]
    A = dd * L2 - p * p
    B = -2.0 * (da * L2 - p * q)
    C = (a @ a) * L2 - q * q - r * r * L2
    disc = B * B - 4 * A * C
    ok = (disc >= 0) & (A > 1e-15)
    tc = np.where(ok, (-B - np.sqrt(np.where(ok, disc, 0.0))) / (2 * np.where(ok, A, 1.0)), np.inf)
    s = (tc * p - q) / L2  # axial coordinate of the hit, 0..1 on the finite part
    tc = np.where(ok & (tc > 0) & (s >= 0) & (s <= 1), tc, np.inf)
    return np.minimum(t, tc)


def ray_disc(dx, dy, c, r, n):
    """Depth of the hit of rays (dx, dy, 1) with the disc (centre c, radius r, unit normal
    n); +inf where missed."""
    den = dx * n[0] + dy * n[1] + n[2]
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    t = np.where(np.abs(den) > 1e-12, (c @ n) / safe, np.inf)
    ex, ey, ez = dx * t - c[0], dy * t - c[1], t - c[2]
    inside = ex * ex + ey * ey + ez * ez <= r * r
    return np.where(inside & (t > 0), t, np.inf)


def ray_quad(dx, dy, c, ex, ey, half):
    """Depth of the hit of rays (dx, dy, 1) with the square (centre c, in-plane unit axes ex,
    ey, half side ``half``); +inf where missed."""
    n = np.cross(ex, ey)
    den = dx * n[0] + dy * n[1] + n[2]
    ok = np.abs(den) > 1e-12
    t = np.where(ok, (c @ n) / np.where(ok, den, 1.0), np.inf)
    ex_, ey_, ez_ = dx * t - c[0], dy * t - c[1], t - c[2]
    u = ex_ * ex[0] + ey_ * ex[1] + ez_ * ex[2]
    v = ex_ * ey[0] + ey_ * ey[1] + ez_ * ey[2]
    inside = (np.abs(u) <= half) & (np.abs(v) <= half)
    return np.where(ok & inside & (t > 0), t, np.inf)


def ray_box(dx, dy, c, Rb, hs):
    """Depth of the first hit of rays (dx, dy, 1) with the box (centre c, rotation Rb
    box→camera, half sizes hs) by the slab method; +inf where missed."""
    o = -(c @ Rb)  # camera origin in the box frame
    dx, dy = np.broadcast_arrays(dx, dy)
    D = np.stack([dx, dy, np.ones_like(dx)], -1) @ Rb  # directions in the box frame
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / D
        t1 = (-hs - o) * inv
        t2 = (hs - o) * inv
    lo = np.nanmax(np.minimum(t1, t2), axis=-1)
    hi = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (hi >= lo) & (hi > 0)
    t = np.where(lo > 0, lo, hi)
    return np.where(hit, t, np.inf)


def _corner_bbox(camera: Camera, corners, margin: int = 2):
    """Pixel box (u0, v0, u1, v1) of the convex hull of camera-frame ``corners``; the whole
    image when a corner is not in front of the camera; None when outside the image."""
    P = np.asarray(corners, float)
    W, H = camera.width, camera.height
    if np.any(P[:, 2] <= 1e-6):
        return (0, 0, W, H) if np.any(P[:, 2] > 0) else None
    u = camera.fx * P[:, 0] / P[:, 2] + camera.cx
    v = camera.fy * P[:, 1] / P[:, 2] + camera.cy
    u0, u1 = max(int(np.floor(u.min())) - margin, 0), min(int(np.ceil(u.max())) + margin + 1, W)
    v0, v1 = max(int(np.floor(v.min())) - margin, 0), min(int(np.ceil(v.max())) + margin + 1, H)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


# ------------------------------------------------------------------------------ renderer
@dataclass
class _Prim:
    kind: str  # "ball", "finger" or "extra:<distractor kind>:<index>"
    params: tuple
    box: tuple


class Renderer:
    """Renders (rgb, depth) of a :class:`Scene` through ``camera`` with ``options``.

    Holds the random generator (noise is reproducible from ``options.seed``) and reusable
    buffers; call :meth:`render` once per frame."""

    def __init__(self, camera: Camera, options: RenderOptions | None = None):
        self.camera = camera
        self.options = options or RenderOptions()
        self.rng = np.random.default_rng(self.options.seed)
        o = self.options
        if o.depth_size is not None and tuple(o.depth_size) != (camera.width, camera.height):
            self.depth_camera = scaled_camera(camera, *o.depth_size)
        else:
            self.depth_camera = camera
        self._bg = np.empty((camera.height, camera.width, 3), np.uint8)
        self._bg[:] = np.array(o.background_bgr, np.uint8)
        self._bank: list[np.ndarray] = []

    _BANK, _PAD = 6, 48

    def _noise_frame(self) -> np.ndarray:
        """Gaussian RGB noise (int16, H×W×3).  Generating 0.9 M normals per VGA frame costs
        ~3–4 ms, so with ``options.fresh_noise`` False (default) frames take a random window of
        one of a few pre-drawn, slightly larger noise images (white noise per frame, but
        not independent across frames); True draws new noise every frame."""
        o, H, W = self.options, self.camera.height, self.camera.width
        if o.fresh_noise:
            out = np.empty((H, W, 3), np.int16)
            # OpenCV's generator is fast but global: reseed it from ours so frames are reproducible
            cv2.setRNGSeed(int(self.rng.integers(2**31 - 1)))
            cv2.randn(out, np.zeros(3), np.full(3, o.rgb_noise))  # per channel (a scalar hits channel 0 only)
            return out
        if not self._bank:
            cv2.setRNGSeed(int(self.rng.integers(2**31 - 1)))
            for _ in range(self._BANK):
                b = np.empty((H + self._PAD, W + self._PAD, 3), np.int16)
                cv2.randn(b, np.zeros(3), np.full(3, o.rgb_noise))
                self._bank.append(b)
        k, dy, dx = self.rng.integers(self._BANK), self.rng.integers(self._PAD), self.rng.integers(self._PAD)
        return self._bank[k][dy:dy + H, dx:dx + W]

    def _primitives(self, scene: Scene, cam: Camera) -> list[_Prim]:
        R, t = cam.R_cp, cam.r_cp
        prims: list[_Prim] = []
        c = R @ np.asarray(scene.ball_center, float) + t
        r = float(scene.ball_radius)
        if not r > 0:
            raise ValueError(f"ball radius must be > 0 m, got {scene.ball_radius}")
        box = sphere_bbox(cam, c, r)
        if box is not None:
            prims.append(_Prim("ball", (c, r), box))
        for j, d in enumerate(self.options.distractors):
            dc = R @ np.asarray(d.center, float) + t
            if d.kind == "sphere":
                box = sphere_bbox(cam, dc, float(d.radius))
                params: tuple = (dc, float(d.radius))
            elif d.kind == "disc":
                nrm = R @ np.asarray(d.normal, float)
                nrm = nrm / np.linalg.norm(nrm)
                a = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
                a /= np.linalg.norm(a)
                b2 = np.cross(nrm, a)
                corners = [dc + float(d.radius) * (sa * a + sb * b2) for sa in (-1, 1) for sb in (-1, 1)]
                box = _corner_bbox(cam, corners)
                params = (dc, float(d.radius), nrm)
            else:
                Rb = R @ (np.eye(3) if d.R is None else np.asarray(d.R, float))
                hs = np.asarray(d.half_size, float)
                corners = [dc + Rb @ (hs * np.array([sx, sy, sz])) for sx in (-1, 1) for sy in (-1, 1)
                           for sz in (-1, 1)]
                box = _corner_bbox(cam, corners)
                params = (dc, Rb, hs)
            if box is not None:
                prims.append(_Prim(f"extra:{d.kind}:{j}", params, box))
        mk = self.options.marker
        if mk is not None:
            mc = R @ mk.r_pm + t
            Rm = R @ mk.R_pm  # marker → camera
            half = 0.5 * mk.side
            corners = [mc + half * (sx * Rm[:, 0] + sy * Rm[:, 1]) for sx in (-1, 1) for sy in (-1, 1)]
            box = _corner_bbox(cam, corners)
            if box is not None:
                prims.append(_Prim("marker", (mc, Rm[:, 0].copy(), Rm[:, 1].copy(), half), box))
        rf = self.options.finger_radius
        for pts in (scene.finger_points or []) if self.options.fingers else []:
            P = np.asarray(pts, float).reshape(-1, 3) @ R.T + t
            if self.options.finger_clearance:
                # the model's fingertip is the contact point ON the ball: move link points that
                # lie within r + ρ of the centre out to r + ρ (the pad surface touches the ball)
                dvec = P - c
                dist = np.linalg.norm(dvec, axis=1)
                inside = (dist < r + rf) & (dist > 1e-12)
                P[inside] = c + dvec[inside] * ((r + rf) / dist[inside])[:, None]
            for a, b in zip(P[:-1], P[1:], strict=False):
                ba, bb = sphere_bbox(cam, a, rf), sphere_bbox(cam, b, rf)
                if ba is None and bb is None:
                    # both end caps outside: the link may still cross the image; be safe
                    if a[2] + rf <= 0 and b[2] + rf <= 0:
                        continue
                    ba = bb = (0, 0, cam.width, cam.height)
                ba = bb if ba is None else ba
                bb = ba if bb is None else bb
                if ba is None or bb is None:
                    continue
                box = (min(ba[0], bb[0]), min(ba[1], bb[1]), max(ba[2], bb[2]), max(ba[3], bb[3]))
                prims.append(_Prim("finger", (a, b, rf), box))
        return prims

    @staticmethod
    def _hit(prim: _Prim, dx, dy):
        if prim.kind == "ball" or prim.kind.startswith("extra:sphere"):
            c, r = prim.params
            return ray_sphere(dx, dy, c, r)
        if prim.kind.startswith("extra:disc"):
            return ray_disc(dx, dy, *prim.params)
        if prim.kind.startswith("extra:box"):
            return ray_box(dx, dy, *prim.params)
        if prim.kind == "marker":
            return ray_quad(dx, dy, *prim.params)
        a, b, r = prim.params
        return ray_capsule(dx, dy, a, b, r)

    def _colour(self, prim: _Prim):
        o = self.options
        if prim.kind == "marker":
            return (255, 255, 255)  # the printed texture is looked up in _shade
        if prim.kind == "ball":
            return o.ball_bgr
        if prim.kind.startswith("extra:"):
            return o.distractors[int(prim.kind.rsplit(":", 1)[1])].bgr
        return o.finger_bgr

    def _shade(self, prim: _Prim, z, dx, dy, base):
        """Colours (n, 3) float of ``prim`` at the hits (1-D arrays z, dx, dy): Lambert with
        the light at the camera, mixed ``shading`` : (1 − shading) with the flat colour."""
        if prim.kind == "marker":
            return self._marker_grey(prim, z * dx, z * dy, z)
        k = self.options.shading
        col = np.asarray(base, float)
        if k == 0:
            return np.broadcast_to(col, z.shape + (3,))
        P = np.stack([dx * z, dy * z, z], -1)
        if prim.kind == "ball" or prim.kind.startswith("extra:sphere"):
            c, r = prim.params
            n = (P - c) / r
        elif prim.kind.startswith("extra:disc"):
            n = np.broadcast_to(prim.params[2], P.shape)
        elif prim.kind.startswith("extra:box"):
            c, Rb, hs = prim.params
            loc = (P - c) @ Rb  # box frame
            ax = np.argmax(np.abs(loc) / hs, axis=-1)
            nl = np.zeros_like(loc)
            np.put_along_axis(nl, ax[..., None], np.sign(np.take_along_axis(loc, ax[..., None], -1)), -1)
            n = nl @ Rb.T
        else:
            a, b, r = prim.params
            ax = b - a
            s = np.clip(((P - a) @ ax) / max(ax @ ax, 1e-18), 0, 1)
            n = P - (a + s[..., None] * ax)
            n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-18
        v = -P / (np.linalg.norm(P, axis=-1, keepdims=True) + 1e-18)
        lam = np.clip(np.sum(n * v, -1), 0, 1)
        return col * ((1 - k) + k * lam)[..., None]

    _TEX_PX = 480

    def _marker_grey(self, prim: _Prim, X, Y, Z):
        """BGR (…, 3) float of the printed marker at camera-frame points (X, Y, Z) on its
        plane (nearest texel of a 480-px texture; points off the square: the background)."""
        mk = self.options.marker
        c, ex, ey, half = prim.params
        u = (X - c[0]) * ex[0] + (Y - c[1]) * ex[1] + (Z - c[2]) * ex[2]
        v = (X - c[0]) * ey[0] + (Y - c[1]) * ey[1] + (Z - c[2]) * ey[2]
        tex = mk.texture(self._TEX_PX)
        S = tex.shape[0]
        col = np.floor((u / (2 * half) + 0.5) * S).astype(np.int64)
        row = np.floor((0.5 - v / (2 * half)) * S).astype(np.int64)
        inside = (col >= 0) & (col < S) & (row >= 0) & (row < S)
        g = np.where(inside, tex[np.clip(row, 0, S - 1), np.clip(col, 0, S - 1)], 0).astype(float)
        out = np.repeat(g[..., None], 3, axis=-1)
        bg = np.asarray(self.options.background_bgr, float)
        out[~inside] = bg
        return out

    def _marker_box(self, prim: _Prim, cam: Camera) -> np.ndarray:
        """The marker's colours (h, w, 3) uint8 over its pixel box, area-averaged from
        ss×ss sub-samples (``marker_supersample``): the printed texture warped through the
        plane's homography at ss× resolution, then box-filtered down — a camera pixel
        integrates the black square's edges, so they land to a small fraction of a pixel."""
        mk = self.options.marker
        ss = int(self.options.marker_supersample)
        c, ex, ey, half = prim.params
        u0, v0, u1, v1 = prim.box
        tex = mk.texture(self._TEX_PX)
        T = tex.shape[0]
        side = 2.0 * half
        # texel (col, row) → plane (u, v): centres at integer texel coordinates, row 0 at +y
        A = np.array([[side / T, 0.0, (0.5 / T - 0.5) * side], [0.0, -side / T, (0.5 - 0.5 / T) * side],
                      [0.0, 0.0, 1.0]])
        K = np.array([[cam.fx * ss, 0.0, ss * (cam.cx - u0 + 0.5) - 0.5],
                      [0.0, cam.fy * ss, ss * (cam.cy - v0 + 0.5) - 0.5], [0.0, 0.0, 1.0]])
        H = K @ np.column_stack([ex, ey, c]) @ A
        bgr = cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR)
        bg = tuple(float(x) for x in self.options.background_bgr)
        big = cv2.warpPerspective(bgr, H, ((u1 - u0) * ss, (v1 - v0) * ss), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=bg)
        return cv2.resize(big, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA) if ss > 1 else big

    def render(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 H×W×3 BGR, depth float32 H'×W' in m with NaN = no return)."""
        o = self.options
        rgb = self._render_rgb(scene)
        depth = self._render_depth(scene)
        if o.rgb_noise > 0:
            rgb = cv2.add(rgb, self._noise_frame(), dtype=cv2.CV_8U)
        return rgb, depth

    def _zbuffer(self, scene: Scene, cam: Camera):
        """Per-primitive hits composited into a z-buffer over the union of the primitives'
        boxes: (z float64 with inf = nothing, index int16 of the winning primitive (−1 none),
        prims with boxes relative to the union box, the union box) — (…, None) if empty."""
        prims = self._primitives(scene, cam)
        if not prims:
            return None, None, prims, None
        U0 = min(p.box[0] for p in prims)
        V0 = min(p.box[1] for p in prims)
        U1 = max(p.box[2] for p in prims)
        V1 = max(p.box[3] for p in prims)
        z = np.full((V1 - V0, U1 - U0), np.inf)
        idx = np.full(z.shape, -1, np.int16)
        for i, p in enumerate(prims):
            u0, v0, u1, v1 = p.box
            dx, dy = _rays(cam, p.box)
            t = self._hit(p, dx, dy)
            zz = z[v0 - V0:v1 - V0, u0 - U0:u1 - U0]
            closer = t < zz
            zz[closer] = t[closer]
            idx[v0 - V0:v1 - V0, u0 - U0:u1 - U0][closer] = i
        return z, idx, prims, (U0, V0, U1, V1)

    def _render_rgb(self, scene: Scene) -> np.ndarray:
        cam, o = self.camera, self.options
        z, idx, prims, ub = self._zbuffer(scene, cam)
        rgb = self._bg.copy()
        if ub is None:
            return rgb
        U0, V0 = ub[0], ub[1]
        for i, p in enumerate(prims):
            u0, v0, u1, v1 = p.box
            win = (slice(v0 - V0, v1 - V0), slice(u0 - U0, u1 - U0))
            sel = idx[win] == i
            if not sel.any():
                continue
            if p.kind == "marker":
                col = self._marker_box(p, cam)[sel]
            else:
                dx, dy = _rays(cam, p.box)
                dxs, dys = np.broadcast_arrays(dx, dy)
                col = self._shade(p, z[win][sel], dxs[sel], dys[sel], self._colour(p))
            rgb[v0:v1, u0:u1][sel] = np.clip(np.rint(col), 0, 255).astype(np.uint8)
        if int(o.antialias) > 1:
            self._antialias(rgb[ub[1]:ub[3], ub[0]:ub[2]], idx, prims, int(o.antialias), (U0, V0))
        return rgb

    def _antialias(self, rgb, idx, prims, ss, off0):
        """Re-render edge pixels (4-neighbour label changes) of the union box (``rgb`` is its
        view, ``off0`` its (u, v) origin) with ss×ss sub-samples."""
        cam, o = self.camera, self.options
        edge = np.zeros(idx.shape, bool)
        edge[:, 1:] |= idx[:, 1:] != idx[:, :-1]
        edge[:, :-1] |= idx[:, 1:] != idx[:, :-1]
        edge[1:, :] |= idx[1:, :] != idx[:-1, :]
        edge[:-1, :] |= idx[1:, :] != idx[:-1, :]
        vs, us = np.nonzero(edge)
        if vs.size == 0:
            return
        ru, rv = us, vs
        us, vs = us + off0[0], vs + off0[1]
        off = (np.arange(ss) + 0.5) / ss - 0.5
        su = (us[:, None, None] + off[None, None, :]) * np.ones((1, ss, 1))
        sv = (vs[:, None, None] + off[None, :, None]) * np.ones((1, 1, ss))
        dx = ((su - cam.cx) / cam.fx).reshape(len(us), -1)
        dy = ((sv - cam.cy) / cam.fy).reshape(len(us), -1)
        zbest = np.full(dx.shape, np.inf)
        colour = np.broadcast_to(np.asarray(o.background_bgr, float), dx.shape + (3,)).copy()
        for p in prims:
            t = self._hit(p, dx, dy)
            closer = t < zbest
            if not closer.any():
                continue
            zbest[closer] = t[closer]
            colour[closer] = self._shade(p, t[closer], dx[closer], dy[closer], self._colour(p))
        rgb[rv, ru] = np.clip(np.rint(colour.mean(axis=1)), 0, 255).astype(np.uint8)

    def _render_depth(self, scene: Scene) -> np.ndarray:
        o = self.options
        cam = self.depth_camera
        zs, _, _, ub = self._zbuffer(scene, cam)
        if o.background_depth is not None:
            z = np.full((cam.height, cam.width), float(o.background_depth))
            if ub is not None:
                z[ub[1]:ub[3], ub[0]:ub[2]] = np.minimum(zs, float(o.background_depth))
            return self._sensor_depth(z)
        out = np.full((cam.height, cam.width), np.nan, np.float32)
        if ub is not None:
            out[ub[1]:ub[3], ub[0]:ub[2]] = self._sensor_depth(zs)
        return out

    def _sensor_depth(self, z: np.ndarray) -> np.ndarray:
        """Noise, disparity quantisation and range gate on true depths (inf = no surface)."""
        o = self.options
        hit = np.isfinite(z)
        if o.depth_noise_k > 0 and hit.any():
            zh = z[hit]
            z[hit] = zh + self.rng.standard_normal(zh.size) * (o.depth_noise_k * zh * zh)
        if o.depth_step_k > 0 and hit.any():
            # quantise the disparity 1/z with step k: Δz ≈ k z²
            k = o.depth_step_k
            inv = np.rint(1.0 / (z[hit] * k))
            z[hit] = np.where(inv > 0, 1.0 / (np.maximum(inv, 1) * k), np.inf)
        z[(z < o.min_depth) | (z > o.max_depth) | ~hit] = np.nan
        return z.astype(np.float32)


def render(scene: Scene, camera: Camera, options: RenderOptions | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-shot rendering: ``(rgb, depth)`` of ``scene`` (see the module docstring).  For a
    stream of frames keep a :class:`Renderer` (it reuses buffers and its noise generator)."""
    return Renderer(camera, options).render(scene)
