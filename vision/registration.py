"""Depth-to-colour registration for a Kinect rig (what libfreenect2's ``Registration`` does).

:func:`register_depth` moves every valid depth pixel into the colour camera (T_CD), projects it,
keeps the nearest surface per colour pixel (z-buffer) and closes the gaps between the splats
with a small minimum filter. The blob detector does not need it (it registers only the pixels on
the blob); it serves recordings, tools and anything that wants colour-aligned depth.
"""

from __future__ import annotations

import cv2
import numpy as np

from vision.camera import KinectRig
from vision.frames import Frame


def register_depth(depth_mm: np.ndarray, rig: KinectRig) -> np.ndarray:
    """Depth image (depth camera, uint16 mm) -> depth aligned to the colour image (uint16 mm,
    optical z of the colour camera, 0 = unknown)."""
    kd, kc = rig.depth, rig.colour
    if depth_mm.shape != (kd.height, kd.width):
        raise ValueError(f"register_depth: depth is {depth_mm.shape}, expected "
                         f"{(kd.height, kd.width)}")
    vv, uu = np.nonzero(depth_mm)
    z = depth_mm[vv, uu].astype(np.float64) / 1000.0
    pts = np.stack([(uu - kd.cx) / kd.fx * z, (vv - kd.cy) / kd.fy * z, z], -1)
    pc = rig.T_CD.apply(pts)
    ok = pc[:, 2] > 0.1
    pc = pc[ok]
    u = np.rint(kc.fx * pc[:, 0] / pc[:, 2] + kc.cx).astype(np.int64)
    v = np.rint(kc.fy * pc[:, 1] / pc[:, 2] + kc.cy).astype(np.int64)
    inside = (u >= 0) & (u < kc.width) & (v >= 0) & (v < kc.height)
    u, v = u[inside], v[inside]
    zmm = np.clip(np.rint(pc[inside, 2] * 1000.0), 1, 65534).astype(np.uint16)
    out = np.full(kc.height * kc.width, 65535, dtype=np.uint16)
    np.minimum.at(out, v * kc.width + u, zmm)
    # splats are about 3 colour pixels apart: fill the gaps with the nearest surface around
    img: np.ndarray = cv2.erode(out.reshape(kc.height, kc.width), np.ones((5, 5), np.uint8))
    img[img == 65535] = 0
    return img


def registered(frame: Frame, rig: KinectRig) -> Frame:
    """The same frame with its depth aligned to the colour image."""
    if frame.registered:
        return frame
    return Frame(frame.t, frame.seq, frame.colour_bgr, register_depth(frame.depth_mm, rig), True)
