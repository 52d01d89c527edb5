"""Colour-blob detection of the drone's marker and its 3-D position.

Pipeline per frame (:class:`MarkerTracker`):

1. Search: with a prediction, only a region of interest (ROI) around the predicted pixel is
   thresholded at full resolution; without one (start, or after a loss) the whole frame is
   searched at 1/``coarse_scale`` resolution and each coarse candidate refined in a small
   full-resolution ROI.
2. Blob: HSV threshold (configurable colour; the hue range may wrap through 0), morphological
   opening and closing, contours. A candidate must have enough area, a round shape (area over the
   minimum enclosing circle's), and, with a prediction, lie near it (continuity).
3. Depth: the depth pixels around the blob are lifted to 3-D in the depth camera, moved into the
   colour camera (T_CD) and kept when they fall inside the blob mask (this is the registration
   step, done only for the few hundred pixels that matter); each gives the sphere centre's depth
   ``z + r sqrt(1 - rho^2)`` (rho: its distance from the blob centre over the blob radius) and
   the median of those is robust to holes and flying pixels.
4. Geometry: the blob centre is deprojected at that depth (camera frame, OpenCV optical) and
   moved into the lab frame with T_LC.

A frame that cannot be used (wrong size, empty, all depth invalid) gives a ``Detection`` with
``ok=False`` and the reason, never an exception out of :meth:`MarkerTracker.process`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vision.camera import KinectRig, Pose
from vision.frames import Frame, FrameError, check_frame


@dataclass(frozen=True, slots=True)
class ColourSpec:
    """HSV window (OpenCV units: hue 0-179, sat and value 0-255). hue_lo > hue_hi wraps."""

    hue_lo: int = 3
    hue_hi: int = 22
    sat_min: int = 120
    val_min: int = 45

    def bounds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.hue_lo <= self.hue_hi:
            return [(np.array([self.hue_lo, self.sat_min, self.val_min], np.uint8),
                     np.array([self.hue_hi, 255, 255], np.uint8))]
        return [
            (np.array([self.hue_lo, self.sat_min, self.val_min], np.uint8),
             np.array([179, 255, 255], np.uint8)),
            (np.array([0, self.sat_min, self.val_min], np.uint8),
             np.array([self.hue_hi, 255, 255], np.uint8)),
        ]


@dataclass(frozen=True, slots=True)
class DetectorSpec:
    colour: ColourSpec = ColourSpec()
    marker_radius_m: float = 0.04
    coarse_scale: int = 4
    min_area_px: float = 40.0  # full-resolution pixels (a 4 cm ball at 4.5 m covers ~ 300)
    min_roundness: float = 0.72  # blob area / minimum enclosing circle area (square: 0.64)
    size_tolerance: float = 0.45  # |physical radius from depth / marker radius - 1| allowed
    roi_margin_px: int = 24
    roi_radius_factor: float = 2.5
    gate_px: float = 80.0  # continuity: max distance of a blob from the predicted pixel
    min_depth_pixels: int = 4


@dataclass(frozen=True, slots=True)
class Blob:
    u: float  # centre, full-resolution colour pixels
    v: float
    radius_px: float
    area_px: float
    roundness: float


@dataclass(frozen=True, slots=True)
class Detection:
    """Result for one frame. p_C/p_L are None unless ok."""

    t: float
    seq: int
    ok: bool
    reason: str = ""
    blob: Blob | None = None
    depth_m: float = float("nan")
    n_depth: int = 0
    p_C: tuple[float, float, float] | None = None
    p_L: tuple[float, float, float] | None = None
    used_roi: bool = False


def _threshold(hsv: np.ndarray, colour: ColourSpec) -> np.ndarray:
    bounds = colour.bounds()
    mask = cv2.inRange(hsv, bounds[0][0], bounds[0][1])
    for lo, hi in bounds[1:]:
        mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lo, hi))
    return mask


_K3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def _blobs(mask: np.ndarray, min_area: float) -> list[tuple[Blob, np.ndarray]]:
    """Round-ish blobs of a binary mask with their contours (mask coordinates)."""
    out: list[tuple[Blob, np.ndarray]] = []
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    for c in contours:
        area = cv2.contourArea(c)
        if area < min_area:
            continue
        m = cv2.moments(c)
        if m["m00"] <= 0:
            continue
        (_, _), rad = cv2.minEnclosingCircle(c)
        # contourArea measures the polygon through pixel centres: add the half-pixel rim
        rim = cv2.arcLength(c, True) * 0.5
        roundness = (area + rim) / (math.pi * (rad + 0.5) ** 2)
        out.append(
            (Blob(m["m10"] / m["m00"], m["m01"] / m["m00"], math.sqrt((area + rim) / math.pi),
                  area + rim, roundness), c)
        )
    return out


class MarkerTracker:
    """Detects the marker frame after frame, keeping its own pixel prediction for the ROI.

    ``process(frame, predicted_p_L=None)``: when the caller has a better prediction (the
    estimator's, moved to the capture time), it is projected and used for the ROI and the
    continuity gate; otherwise the last detection is used, and after ``lost_after`` misses the
    full frame is searched.
    """

    def __init__(
        self,
        rig: KinectRig,
        T_LC: Pose,
        spec: DetectorSpec | None = None,
        lost_after: int = 2,
        cv_threads: int | None = 1,
    ) -> None:
        # OpenCV's own thread pool costs more than it gains on these small images and makes
        # the timing erratic on a loaded 2-core machine: one thread (process-wide setting;
        # None leaves OpenCV's choice alone).
        if cv_threads is not None:
            cv2.setNumThreads(cv_threads)
        self.rig = rig
        self.T_LC = T_LC
        self.T_CL = T_LC.inverse()
        self.T_DC = rig.T_CD.inverse()
        self.spec = spec or DetectorSpec()
        self.lost_after = lost_after
        self._last: Blob | None = None
        self._misses = 0
        kd = rig.depth
        self._kd_inv = (1.0 / kd.fx, 1.0 / kd.fy, kd.cx, kd.cy)

    def reset(self) -> None:
        self._last = None
        self._misses = 0

    # --- public -----------------------------------------------------------------------------

    def process(self, frame: Frame, predicted_p_L: np.ndarray | None = None) -> Detection:
        try:
            check_frame(
                frame,
                (self.rig.colour.height, self.rig.colour.width),
                (self.rig.depth.height, self.rig.depth.width),
            )
        except FrameError as exc:
            self._miss()
            return Detection(getattr(frame, "t", float("nan")), getattr(frame, "seq", -1), False,
                             f"bad frame: {exc}")
        pred = self._predicted_blob(predicted_p_L)
        det = None
        used_roi = False
        if pred is not None:
            used_roi = True
            det = self._search_roi(frame, pred, gate=True)
        if det is None:
            det = self._search_full(frame, pred)
            used_roi = False
        if det is None:
            self._miss()
            return Detection(frame.t, frame.seq, False, "no marker", used_roi=used_roi)
        blob, mask, off = det
        z, n = self._blob_depth(frame, blob, mask, off)
        if not math.isfinite(z):
            self._miss()
            return Detection(frame.t, frame.seq, False, "no valid depth on the blob", blob,
                             n_depth=n, used_roi=used_roi)
        # physical size check (rejects same-colour objects of another size)
        r_phys = blob.radius_px * z / self.rig.colour.fx
        if abs(r_phys / self.spec.marker_radius_m - 1.0) > self.spec.size_tolerance:
            self._miss()
            return Detection(frame.t, frame.seq, False,
                             f"blob size {r_phys * 100:.1f} cm does not match the marker", blob,
                             z, n, used_roi=used_roi)
        kc = self.rig.colour
        p_C = kc.deproject(blob.u, blob.v, z)
        p_L = self.T_LC.apply(p_C)
        self._last = blob
        self._misses = 0
        return Detection(
            frame.t, frame.seq, True, "", blob, z, n,
            (float(p_C[0]), float(p_C[1]), float(p_C[2])),
            (float(p_L[0]), float(p_L[1]), float(p_L[2])), used_roi,
        )

    def detect_blob_full(self, colour_bgr: np.ndarray) -> Blob | None:
        """The full-frame blob search alone (coarse pass + refinement), for benchmarks."""
        frame = Frame(0.0, 0, colour_bgr, np.zeros((1, 1), np.uint16))
        r = self._search_full(frame, None)
        return None if r is None else r[0]

    def detect_blob_roi(self, colour_bgr: np.ndarray, near: Blob) -> Blob | None:
        frame = Frame(0.0, 0, colour_bgr, np.zeros((1, 1), np.uint16))
        r = self._search_roi(frame, near, gate=True)
        return None if r is None else r[0]

    # --- internals --------------------------------------------------------------------------

    def _miss(self) -> None:
        self._misses += 1
        if self._misses >= self.lost_after:
            self._last = None

    def _predicted_blob(self, p_L: np.ndarray | None) -> Blob | None:
        if p_L is not None:
            p = np.asarray(p_L, float)
            if p.shape == (3,) and np.all(np.isfinite(p)):
                c = self.T_CL.apply(p)
                if c[2] > 0.1:
                    kc = self.rig.colour
                    uv = kc.project(c)
                    if -50 < uv[0] < kc.width + 50 and -50 < uv[1] < kc.height + 50:
                        r = kc.fx * self.spec.marker_radius_m / c[2]
                        return Blob(float(uv[0]), float(uv[1]), float(r), math.pi * r * r, 1.0)
        return self._last

    def _search_roi(
        self, frame: Frame, near: Blob, gate: bool
    ) -> tuple[Blob, np.ndarray, tuple[int, int]] | None:
        sp = self.spec
        img = frame.colour_bgr
        h, w = img.shape[:2]
        half = int(sp.roi_radius_factor * near.radius_px + sp.roi_margin_px)
        u0, u1 = max(int(near.u) - half, 0), min(int(near.u) + half + 1, w)
        v0, v1 = max(int(near.v) - half, 0), min(int(near.v) + half + 1, h)
        if u1 - u0 < 3 or v1 - v0 < 3:
            return None
        roi = img[v0:v1, u0:u1]
        mask = _threshold(cv2.cvtColor(roi, cv2.COLOR_BGR2HSV), sp.colour)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _K3)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _K3)
        best: tuple[float, Blob, np.ndarray] | None = None
        merged: list[np.ndarray] = []
        for b, c in _blobs(mask, sp.min_area_px):
            if b.roundness < sp.min_roundness:
                merged.append(c)
                continue
            bu, bv = b.u + u0, b.v + v0
            d = math.hypot(bu - near.u, bv - near.v)
            if gate and d > sp.gate_px:
                continue
            score = d - 2.0 * b.radius_px * b.roundness
            if best is None or score < best[0]:
                blob = Blob(bu, bv, b.radius_px, b.area_px, b.roundness)
                best = (score, blob, c)
        if best is None:
            # only with a prediction (continuity): a flat same-colour object seen alone has
            # inscribed circles too
            return self._inscribed(mask, merged, near, (u0, v0)) if gate else None
        one = np.zeros_like(mask)
        cv2.drawContours(one, [best[2]], -1, 255, cv2.FILLED)
        one = cv2.bitwise_and(one, mask)
        return best[1], one, (u0, v0)

    def _inscribed(
        self,
        mask: np.ndarray,
        contours: list[np.ndarray],
        near: Blob,
        off: tuple[int, int],
    ) -> tuple[Blob, np.ndarray, tuple[int, int]] | None:
        """The marker merged in the image with a same-colour object behind it: the largest
        circle inscribed in the blob (distance transform), if it is full, near the prediction
        and of the predicted size."""
        sp = self.spec
        best: tuple[float, Blob, np.ndarray] | None = None
        for c in contours:
            one = np.zeros_like(mask)
            cv2.drawContours(one, [c], -1, 255, cv2.FILLED)
            one = cv2.bitwise_and(one, mask)
            dist = cv2.distanceTransform(one, cv2.DIST_L2, 5)
            _, r_in, _, (cu, cv) = cv2.minMaxLoc(dist)
            r = r_in + 0.5
            if math.pi * r * r < sp.min_area_px or abs(r / near.radius_px - 1.0) > 0.3:
                continue
            yy, xx = np.ogrid[: one.shape[0], : one.shape[1]]
            disc = ((xx - cu) ** 2 + (yy - cv) ** 2) <= (r + 1.0) ** 2
            sel = (one > 0) & disc
            vv, uu = np.nonzero(sel)
            if len(vv) < 0.9 * math.pi * r * r:
                continue
            bu, bv = float(uu.mean()) + off[0], float(vv.mean()) + off[1]
            d = math.hypot(bu - near.u, bv - near.v)
            if d > sp.gate_px:
                continue
            score = d - 2.0 * r
            if best is None or score < best[0]:
                blob = Blob(bu, bv, math.sqrt(len(vv) / math.pi), float(len(vv)), 1.0)
                best = (score, blob, (sel * 255).astype(np.uint8))
        if best is None:
            return None
        return best[1], best[2], off

    def _search_full(
        self, frame: Frame, pred: Blob | None
    ) -> tuple[Blob, np.ndarray, tuple[int, int]] | None:
        sp = self.spec
        s = sp.coarse_scale
        img = frame.colour_bgr
        small = cv2.resize(img, (img.shape[1] // s, img.shape[0] // s),
                           interpolation=cv2.INTER_NEAREST)
        mask = _threshold(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), sp.colour)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _K3)
        n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        cands: list[tuple[float, Blob]] = []
        min_small = max(2.0, 0.5 * sp.min_area_px / (s * s))
        for i in range(1, n):
            area = float(stats[i, cv2.CC_STAT_AREA])
            if area < min_small:
                continue
            bw, bh = stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]
            r = 0.5 * max(bw, bh) * s
            guess = Blob((cents[i][0] + 0.5) * s - 0.5, (cents[i][1] + 0.5) * s - 0.5, r,
                         area * s * s, 1.0)
            cands.append((-area, guess))
        cands.sort(key=lambda c: c[0])
        best: tuple[float, tuple[Blob, np.ndarray, tuple[int, int]]] | None = None
        for _, g in cands[:8]:
            r = self._search_roi(frame, g, gate=False)
            if r is None:
                continue
            b = r[0]
            score = -b.roundness * math.sqrt(b.area_px)
            if pred is not None:
                score += 0.05 * math.hypot(b.u - pred.u, b.v - pred.v)
            if best is None or score < best[0]:
                best = (score, r)
        return None if best is None else best[1]

    def _blob_depth(
        self, frame: Frame, blob: Blob, mask: np.ndarray, off: tuple[int, int]
    ) -> tuple[float, int]:
        """Centre depth (m, colour optical z) from the depth pixels that fall on the blob."""
        rig = self.rig
        kc, kd = rig.colour, rig.depth
        depth = frame.depth_mm
        mh, mw = mask.shape
        # erode the blob to stay off its rim, where depth mixes with the background
        inner = cv2.erode(mask, _K3, iterations=2) if blob.radius_px > 6 else mask
        if frame.registered:
            roi = depth[off[1]:off[1] + mh, off[0]:off[0] + mw]
            vv, uu = np.nonzero((inner > 0) & (roi > 0))
            if len(vv) < self.spec.min_depth_pixels:
                return float("nan"), len(vv)
            z = roi[vv, uu].astype(np.float64) / 1000.0
            rho2 = ((uu + off[0] - blob.u) ** 2 + (vv + off[1] - blob.v) ** 2) / blob.radius_px**2
        else:
            # window in the depth image covering the blob over the whole parallax range
            ray = np.array([(blob.u - kc.cx) / kc.fx, (blob.v - kc.cy) / kc.fy, 1.0])
            uvs = []
            for zg in (rig.depth_min_m, rig.depth_max_m):
                pd = self.T_DC.apply(ray * zg)
                uvs.append(kd.project(pd))
            uvs_a = np.array(uvs)
            rad_d = blob.radius_px * kd.fx / kc.fx + 2.0
            u0 = max(int(uvs_a[:, 0].min() - rad_d), 0)
            u1 = min(int(uvs_a[:, 0].max() + rad_d) + 2, kd.width)
            v0 = max(int(uvs_a[:, 1].min() - rad_d), 0)
            v1 = min(int(uvs_a[:, 1].max() + rad_d) + 2, kd.height)
            if u1 <= u0 or v1 <= v0:
                return float("nan"), 0
            win = depth[v0:v1, u0:u1]
            vv, uu = np.nonzero(win)
            if len(vv) == 0:
                return float("nan"), 0
            zd = win[vv, uu].astype(np.float64) / 1000.0
            fxi, fyi, cxd, cyd = self._kd_inv
            pts = np.stack([(uu + u0 - cxd) * fxi * zd, (vv + v0 - cyd) * fyi * zd, zd], -1)
            pc = rig.T_CD.apply(pts)
            z = pc[:, 2]
            uc = kc.fx * pc[:, 0] / z + kc.cx
            vc = kc.fy * pc[:, 1] / z + kc.cy
            mu = np.rint(uc).astype(np.int64) - off[0]
            mv = np.rint(vc).astype(np.int64) - off[1]
            inside = (mu >= 0) & (mu < mw) & (mv >= 0) & (mv < mh)
            mu, mv, z, uc, vc = mu[inside], mv[inside], z[inside], uc[inside], vc[inside]
            on = inner[mv, mu] > 0
            z, uc, vc = z[on], uc[on], vc[on]
            if len(z) < self.spec.min_depth_pixels:
                return float("nan"), len(z)
            rho2 = ((uc - blob.u) ** 2 + (vc - blob.v) ** 2) / blob.radius_px**2
        r = self.spec.marker_radius_m
        zc = z + r * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
        # two-pass median: drop flying pixels far from the first median
        med = float(np.median(zc))
        keep = np.abs(zc - med) < max(3 * r, 0.05)
        if keep.sum() >= self.spec.min_depth_pixels:
            med = float(np.median(zc[keep]))
        return med, int(keep.sum())
