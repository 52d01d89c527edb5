"""A synthetic Kinect v2: renders what the camera sees of the lab and of the drone's marker.

The lab is a box (floor z = 0, walls, ceiling) with textured surfaces, a flat distractor of a
colour close to the marker's on the floor, and the drone's marker: a matte sphere of radius
``marker_radius_m`` (Lambertian shading, soft edges). Colour is 1920x1080 BGR, depth 512x424 uint16
mm in the depth camera's own image (not registered: the rig's T_CD separates the two cameras, as
on the real device; :func:`vision.registration.register_depth` aligns it when wanted).

Noise model (``SceneSpec``): per-pixel depth sigma ``depth_sigma0_m + depth_sigma2_per_m * z^2``
(Kinect v2 noise grows roughly with the square of the range), a per-frame error common to the
marker's pixels (``depth_frame_sigma*``, it does not average out) and a range-periodic systematic
"wiggling" error (``depth_wiggle_m``) of time-of-flight cameras, random holes, invalid or
flying pixels on grazing edges, global lighting gain varying in time, colour sensor noise,
optional motion blur (the marker rendered at several instants over the exposure and averaged).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from vision.camera import KinectRig, Pose, load_extrinsic
from vision.frames import Frame


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """The synthetic lab and its noise (lab frame L, z up, metres)."""

    room_min_L: tuple[float, float, float] = (-2.5, -3.5, 0.0)
    room_max_L: tuple[float, float, float] = (2.5, 2.5, 3.0)
    marker_radius_m: float = 0.04
    marker_bgr: tuple[int, int, int] = (20, 100, 235)  # orange (OpenCV hue about 11)
    ambient: float = 0.45
    light_dir_L: tuple[float, float, float] = (0.2, -0.6, 0.8)  # towards the light
    distractor: bool = True
    distractor_centre_L: tuple[float, float, float] = (-0.9, 0.6, 0.0)
    distractor_size_m: tuple[float, float] = (0.30, 0.14)
    distractor_bgr: tuple[int, int, int] = (30, 120, 230)  # close to the marker's colour
    lighting: bool = True
    lighting_range: tuple[float, float] = (0.7, 1.15)
    lighting_period_s: float = 7.0
    colour_noise: float = 3.0
    depth_noise: bool = True
    depth_sigma0_m: float = 0.001
    depth_sigma2_per_m: float = 0.0004
    hole_prob: float = 0.02
    # error common to a whole frame (it does not average out over the blob) and the systematic
    # range-periodic "wiggling" of time-of-flight cameras
    depth_frame_sigma0_m: float = 0.001
    depth_frame_sigma2_per_m: float = 0.0008
    depth_wiggle_m: float = 0.003
    depth_wiggle_period_m: float = 1.1
    motion_blur: bool = False
    exposure_s: float = 0.015
    blur_samples: int = 4


def lighting_gain(spec: SceneSpec, t: float) -> float:
    if not spec.lighting:
        return 1.0
    lo, hi = spec.lighting_range
    s = 0.5 + 0.35 * math.sin(2 * math.pi * t / spec.lighting_period_s) + 0.15 * math.sin(
        2 * math.pi * t / (0.37 * spec.lighting_period_s) + 1.0
    )
    return lo + (hi - lo) * s


def _pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unit-z rays (H, W, 3) through every pixel centre, camera frame."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)


def _room_hits(spec: SceneSpec, T_LX: Pose, rays_X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rays (H, W, 3) with unit z in frame X: the ray parameter (= optical z) of the first
    wall hit and which surface (0 floor, 1 ceiling, 2/3 walls -x/+x, 4/5 walls -y/+y)."""
    d_L = rays_X @ T_LX.R.T
    o = T_LX.t
    lo, hi = np.asarray(spec.room_min_L), np.asarray(spec.room_max_L)
    best = np.full(rays_X.shape[:2], np.inf)
    which = np.zeros(rays_X.shape[:2], dtype=np.int8)
    planes = [(2, lo[2], 0), (2, hi[2], 1), (0, lo[0], 2), (0, hi[0], 3), (1, lo[1], 4),
              (1, hi[1], 5)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, value, idx in planes:
            s = (value - o[axis]) / d_L[..., axis]
            ok = (s > 1e-6) & (s < best)
            best = np.where(ok, s, best)
            which = np.where(ok, np.int8(idx), which)
    return best, which


def _surface_colours(spec: SceneSpec, p_L: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Textured BGR colours (float) of wall/floor points."""
    out = np.zeros((*which.shape, 3))
    tile = ((np.floor(p_L[..., 0] / 0.5) + np.floor(p_L[..., 1] / 0.5)) % 2)[..., None]
    floor = np.array([95.0, 100.0, 110.0]) + tile * np.array([25.0, 25.0, 25.0])
    wall = np.array([185.0, 180.0, 172.0])
    ceiling = np.array([210.0, 210.0, 210.0])
    out[:] = wall
    out = np.where((which == 0)[..., None], floor, out)
    out = np.where((which == 1)[..., None], ceiling, out)
    # a blue poster and a green door on the back wall, a dark stripe on the side walls
    back = which == 5
    poster = back & (np.abs(p_L[..., 0] - 1.2) < 0.4) & (np.abs(p_L[..., 2] - 1.5) < 0.5)
    door = back & (np.abs(p_L[..., 0] + 1.6) < 0.45) & (p_L[..., 2] < 2.0)
    out = np.where(poster[..., None], np.array([170.0, 90.0, 40.0]), out)
    out = np.where(door[..., None], np.array([60.0, 120.0, 50.0]), out)
    stripe = ((which == 2) | (which == 3)) & (np.abs(p_L[..., 2] - 0.9) < 0.05)
    out = np.where(stripe[..., None], np.array([60.0, 60.0, 60.0]), out)
    # distractor: a flat orange-ish box lid on the floor
    if spec.distractor:
        cx, cy, _ = spec.distractor_centre_L
        sx, sy = spec.distractor_size_m
        dis = (which == 0) & (np.abs(p_L[..., 0] - cx) < sx / 2)
        dis &= np.abs(p_L[..., 1] - cy) < sy / 2
        out = np.where(dis[..., None], np.asarray(spec.distractor_bgr, float), out)
    return out


@dataclass
class _Cache:
    colour_bg: np.ndarray  # uint8 BGR, lit at gain 1
    depth_bg: list[np.ndarray]  # uint16 noisy variants
    rays_c: np.ndarray
    rays_d: np.ndarray


_BACKGROUNDS: dict[tuple[object, ...], _Cache] = {}


class SyntheticKinect:
    """Renders Kinect v2 frames of the lab with the marker at a given lab position.

    Use :meth:`render` (``t``, marker centre ``p_L``, optional marker velocity for motion blur) from
    a simulator, or construct with ``trajectory`` (t -> p_L) and ``rate_hz`` and call
    :meth:`read` as a :class:`vision.frames.FrameSource` (frame n captured at t0 + n / rate).
    """

    def __init__(
        self,
        rig: KinectRig | None = None,
        T_LC: Pose | None = None,
        scene: SceneSpec | None = None,
        seed: int = 0,
        trajectory: Callable[[float], tuple[float, float, float]] | None = None,
        rate_hz: float = 30.0,
        t0: float = 0.0,
    ) -> None:
        self.rig = rig or KinectRig()
        self.T_LC = T_LC if T_LC is not None else load_extrinsic().T_LC
        self.scene = scene or SceneSpec()
        self.rng = np.random.default_rng(seed)
        self.trajectory = trajectory
        self.rate_hz = rate_hz
        self.t0 = t0
        self.seq = 0
        self.T_LD = self.T_LC.compose(self.rig.T_CD)
        self.T_CL = self.T_LC.inverse()
        self.T_DL = self.T_LD.inverse()
        key = (repr(self.rig.colour), repr(self.rig.depth), self.rig.T_CD.R.tobytes(),
               self.rig.T_CD.t.tobytes(), self.T_LC.R.tobytes(), self.T_LC.t.tobytes(),
               repr(self.scene))
        cached = _BACKGROUNDS.get(key)
        if cached is None:
            cached = self._build_background()
            if len(_BACKGROUNDS) > 4:
                _BACKGROUNDS.clear()
            _BACKGROUNDS[key] = cached
        self._cache = cached

    # --- static background ------------------------------------------------------------------

    def _build_background(self) -> _Cache:
        sc, rig = self.scene, self.rig
        rng = np.random.default_rng(12345)  # the static texture is the same for every seed
        kc, kd = rig.colour, rig.depth
        rays_c = _pixel_rays(kc.K, kc.width, kc.height)
        s_c, which_c = _room_hits(sc, self.T_LC, rays_c)
        p_L = self.T_LC.t + s_c[..., None] * (rays_c @ self.T_LC.R.T)
        col = _surface_colours(sc, p_L, which_c)
        if sc.colour_noise > 0:
            col += rng.normal(0.0, sc.colour_noise, col.shape)
        colour_bg = np.clip(col, 0, 255).astype(np.uint8)
        rays_d = _pixel_rays(kd.K, kd.width, kd.height)
        z_d, _ = _room_hits(sc, self.T_LD, rays_d)
        z_d = np.where((z_d > rig.depth_min_m) & (z_d < rig.depth_max_m), z_d, 0.0)
        variants = []
        for _ in range(4 if sc.depth_noise else 1):
            z = z_d.copy()
            if sc.depth_noise:
                sig = sc.depth_sigma0_m + sc.depth_sigma2_per_m * z * z
                z = z + rng.normal(0.0, 1.0, z.shape) * sig
                z[rng.random(z.shape) < sc.hole_prob] = 0.0
            variants.append(np.clip(z * 1000.0, 0, 65535).astype(np.uint16))
        return _Cache(colour_bg, variants, rays_c.astype(np.float32), rays_d.astype(np.float32))

    # --- frame source -----------------------------------------------------------------------

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self.trajectory is None:
            raise RuntimeError("SyntheticKinect.read needs a trajectory (t -> p_L)")
        t = self.t0 + self.seq / self.rate_hz
        p = np.asarray(self.trajectory(t), float)
        dt = 1e-3
        v = (np.asarray(self.trajectory(t + dt), float) - p) / dt
        return self.render(t, p, v)

    def close(self) -> None:
        return None

    # --- rendering --------------------------------------------------------------------------

    def render(self, t: float, p_L: np.ndarray, v_L: np.ndarray | None = None) -> Frame:
        """Render the frame captured at t with the marker centre at p_L (lab, m)."""
        sc = self.scene
        gain = lighting_gain(sc, t)
        colour = cv2.convertScaleAbs(self._cache.colour_bg, alpha=gain)
        depth = self._cache.depth_bg[int(self.rng.integers(len(self._cache.depth_bg)))].copy()
        p = np.asarray(p_L, dtype=float)
        if sc.motion_blur and v_L is not None and sc.blur_samples > 1:
            offs = np.linspace(-0.5, 0.5, sc.blur_samples) * sc.exposure_s
            centres = [p + o * np.asarray(v_L, float) for o in offs]
        else:
            centres = [p]
        self._draw_marker_colour(colour, centres, gain)
        self._draw_marker_depth(depth, p)
        frame = Frame(t=float(t), seq=self.seq, colour_bgr=colour, depth_mm=depth)
        self.seq += 1
        return frame

    def _draw_marker_colour(
        self, img: np.ndarray, centres_L: list[np.ndarray], gain: float
    ) -> None:
        sc, k = self.scene, self.rig.colour
        r = sc.marker_radius_m
        cs = [self.T_CL.apply(c) for c in centres_L]
        cs = [c for c in cs if c[2] > r + 0.05]
        if not cs:
            return
        uv = np.array([k.project(c) for c in cs])
        rad_px = max(k.fx * r / float(c[2]) for c in cs)
        u0 = int(math.floor(uv[:, 0].min() - rad_px - 2))
        u1 = int(math.ceil(uv[:, 0].max() + rad_px + 3))
        v0 = int(math.floor(uv[:, 1].min() - rad_px - 2))
        v1 = int(math.ceil(uv[:, 1].max() + rad_px + 3))
        u0, v0 = max(u0, 0), max(v0, 0)
        u1, v1 = min(u1, k.width), min(v1, k.height)
        if u1 <= u0 or v1 <= v0:
            return
        rays = self._cache.rays_c[v0:v1, u0:u1].astype(np.float64)
        light = self.T_CL.R @ np.asarray(sc.light_dir_L, float)
        light /= np.linalg.norm(light)
        base = np.asarray(sc.marker_bgr, float)
        acc = np.zeros((v1 - v0, u1 - u0, 3))
        alpha_acc = np.zeros((v1 - v0, u1 - u0))
        for c in cs:
            shade, alpha = _sphere_shading(rays, c, r, light, sc.ambient, k.fx)
            acc += (alpha * shade)[..., None] * base
            alpha_acc += alpha
        n = len(cs)
        alpha = alpha_acc / n
        col = acc / n * gain
        if sc.colour_noise > 0:
            col += self.rng.normal(0.0, sc.colour_noise, col.shape) * alpha[..., None]
        patch = img[v0:v1, u0:u1].astype(np.float64)
        out = patch * (1.0 - alpha[..., None]) + col
        img[v0:v1, u0:u1] = np.clip(out, 0, 255).astype(np.uint8)

    def _draw_marker_depth(self, depth: np.ndarray, centre_L: np.ndarray) -> None:
        sc, rig = self.scene, self.rig
        k = rig.depth
        r = sc.marker_radius_m
        c = self.T_DL.apply(centre_L)
        if c[2] <= r + 0.05:
            return
        uv = k.project(c)
        rad = k.fx * r / float(c[2]) + 2.0
        u0, u1 = max(int(uv[0] - rad), 0), min(int(uv[0] + rad) + 2, k.width)
        v0, v1 = max(int(uv[1] - rad), 0), min(int(uv[1] + rad) + 2, k.height)
        if u1 <= u0 or v1 <= v0:
            return
        rays = self._cache.rays_d[v0:v1, u0:u1].astype(np.float64)
        norm = np.linalg.norm(rays, axis=-1)
        dn = rays / norm[..., None]
        b = dn @ c
        disc = b * b - (c @ c - r * r)
        hit = disc > 0
        s = b - np.sqrt(np.maximum(disc, 0.0))
        z = s / norm  # optical z of the hit (rays have unit z)
        # grazing: cos of the angle between the normal and the view ray
        cosang = np.sqrt(np.maximum(disc, 0.0)) / r
        patch = depth[v0:v1, u0:u1].astype(np.float64) / 1000.0
        zz = z
        if sc.depth_noise:
            sig = sc.depth_sigma0_m + sc.depth_sigma2_per_m * z * z
            zc = float(c[2])
            common = self.rng.normal(0.0, 1.0) * (
                sc.depth_frame_sigma0_m + sc.depth_frame_sigma2_per_m * zc * zc
            ) + sc.depth_wiggle_m * math.sin(2 * math.pi * zc / sc.depth_wiggle_period_m)
            zz = z + self.rng.normal(0.0, 1.0, z.shape) * sig + common
        out = np.where(hit, zz, patch)
        if sc.depth_noise:
            edge = hit & (cosang < 0.25)
            flying = edge & (self.rng.random(z.shape) < 0.3)
            mix = self.rng.random(z.shape)
            out = np.where(edge, 0.0, out)
            out = np.where(flying & (patch > 0), mix * z + (1 - mix) * patch, out)
            out = np.where(hit & (self.rng.random(z.shape) < sc.hole_prob), 0.0, out)
        if not (rig.depth_min_m < c[2] < rig.depth_max_m):
            out = np.where(hit, 0.0, out)
        depth[v0:v1, u0:u1] = np.clip(out * 1000.0, 0, 65535).astype(np.uint16)


def _sphere_shading(
    rays: np.ndarray, c: np.ndarray, r: float, light: np.ndarray, ambient: float, f: float
) -> tuple[np.ndarray, np.ndarray]:
    """Lambertian shade and pixel coverage (soft edge, about one pixel wide) of a sphere."""
    norm = np.linalg.norm(rays, axis=-1)
    dn = rays / norm[..., None]
    b = dn @ c
    cc = float(c @ c)
    disc = b * b - (cc - r * r)
    # distance (m, at the sphere) from the silhouette, converted to pixels for the coverage
    perp = np.sqrt(np.maximum(cc - b * b, 0.0))
    dist_px = (r - perp) * f / float(c[2])
    alpha = np.clip(dist_px + 0.5, 0.0, 1.0)
    s = b - np.sqrt(np.maximum(disc, 0.0))
    hitp = dn * s[..., None]
    nrm = (hitp - c) / r
    lam = np.clip(nrm @ light, 0.0, 1.0)
    shade = ambient + (1.0 - ambient) * lam
    return shade, alpha


__all__ = ["SceneSpec", "SyntheticKinect", "lighting_gain"]
