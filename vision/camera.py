"""Camera geometry: pinhole intrinsics, rigid poses, Kinect v2 rig, YAML files.

Camera frame C is OpenCV optical (x right, y down, z forward); the depth (IR) camera frame D
likewise. A pose ``T_AB`` maps points of frame B into frame A: ``p_A = R_AB p_B + t_AB``.
The lab extrinsic is ``T_LC`` (camera to lab). Depth images are in millimetres (uint16, 0 =
no reading) and hold the optical z coordinate, as the Kinect v2 reports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from offboard.config.errors import ConfigError
from offboard.config.schema import read_yaml

REPO = Path(__file__).resolve().parent.parent
CAMERA_DIR = REPO / "mission_configs" / "camera"
DEFAULT_INTRINSICS_FILE = CAMERA_DIR / "kinect_v2.yaml"
DEFAULT_EXTRINSIC_FILE = CAMERA_DIR / "lab_extrinsic.yaml"


class CameraFileError(ValueError):
    """A malformed camera file: names the file and the key."""


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics (pixels) with OpenCV distortion coefficients (k1 k2 p1 p2 k3)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_array(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=float)

    def scaled(self, s: float) -> Intrinsics:
        """The intrinsics of the image resized by s (pixel centres kept consistent)."""
        return Intrinsics(
            width=round(self.width * s),
            height=round(self.height * s),
            fx=self.fx * s,
            fy=self.fy * s,
            cx=(self.cx + 0.5) * s - 0.5,
            cy=(self.cy + 0.5) * s - 0.5,
            dist=self.dist,
        )

    def deproject(self, u: float, v: float, z: float) -> np.ndarray:
        """Pixel (u, v) with optical depth z (m) -> point in the camera frame (m), no distortion."""
        return np.array([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z])

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Points (..., 3) in the camera frame -> pixels (..., 2), no distortion."""
        p = np.asarray(p_C, dtype=float)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], -1)


# Kinect v2 defaults (iai_kinect2 factory-style values; calibrate your own unit for best results).
KINECT_V2_COLOUR = Intrinsics(1920, 1080, 1081.372, 1081.372, 959.5, 539.5)
KINECT_V2_DEPTH = Intrinsics(512, 424, 365.456, 365.456, 254.878, 205.395)


@dataclass(frozen=True, slots=True)
class Pose:
    """Rigid transform T_AB: p_A = R p_B + t."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=float)
        t = np.asarray(self.t, dtype=float).reshape(3)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.all(np.isfinite(t)):
            raise ValueError(f"pose: need a finite 3x3 R and 3-vector t, got {R.shape}")
        if abs(np.linalg.det(R) - 1.0) > 1e-3 or np.abs(R @ R.T - np.eye(3)).max() > 1e-3:
            raise ValueError("pose: R is not a rotation matrix")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    def apply(self, p: np.ndarray) -> np.ndarray:
        """Points (..., 3) of frame B -> frame A."""
        out: np.ndarray = np.asarray(p, dtype=float) @ self.R.T + self.t
        return out

    def inverse(self) -> Pose:
        return Pose(self.R.T, -self.R.T @ self.t)

    def compose(self, other: Pose) -> Pose:
        """self * other: T_AB * T_BC = T_AC."""
        return Pose(self.R @ other.R, self.R @ other.t + self.t)


def look_at(eye_L: np.ndarray, target_L: np.ndarray, up_L: np.ndarray | None = None) -> Pose:
    """T_LC of an optical camera at eye looking at target (y down = against the lab's up)."""
    up = np.array([0.0, 0.0, 1.0]) if up_L is None else np.asarray(up_L, float)
    z = np.asarray(target_L, float) - np.asarray(eye_L, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Pose(np.column_stack([x, y, z]), np.asarray(eye_L, float))


@dataclass(frozen=True, slots=True)
class KinectRig:
    """Colour and depth cameras of one Kinect, with T_CD (depth camera to colour camera)."""

    colour: Intrinsics = KINECT_V2_COLOUR
    depth: Intrinsics = KINECT_V2_DEPTH
    T_CD: Pose = field(default_factory=lambda: Pose(np.eye(3), np.array([0.052, 0.0, 0.0])))
    depth_min_m: float = 0.5
    depth_max_m: float = 4.5


# --- files ---------------------------------------------------------------------------------------


def _need(d: dict[str, Any], key: str, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise CameraFileError(f"{where}: missing key {key!r}")
    return d[key]


def _intrinsics_from(d: dict[str, Any], where: str) -> Intrinsics:
    try:
        dist = tuple(float(x) for x in d.get("dist", (0.0,) * 5))
        out = Intrinsics(
            width=int(_need(d, "width", where)),
            height=int(_need(d, "height", where)),
            fx=float(_need(d, "fx", where)),
            fy=float(_need(d, "fy", where)),
            cx=float(_need(d, "cx", where)),
            cy=float(_need(d, "cy", where)),
            dist=dist,
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, CameraFileError):
            raise
        raise CameraFileError(f"{where}: {exc}") from exc
    if out.width <= 0 or out.height <= 0 or out.fx <= 0 or out.fy <= 0:
        raise CameraFileError(f"{where}: width, height, fx, fy must be positive")
    return out


def _intrinsics_to(k: Intrinsics) -> dict[str, Any]:
    return {
        "width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
        "dist": list(k.dist),
    }


def _pose_from(d: dict[str, Any], where: str) -> Pose:
    try:
        R = np.asarray(_need(d, "R", where), dtype=float)
        t = np.asarray(_need(d, "t", where), dtype=float)
        return Pose(R, t)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, CameraFileError):
            raise
        raise CameraFileError(f"{where}: {exc}") from exc


def _load_yaml(path: Path) -> dict[str, Any]:
    """The file through the config layer's strict reader (duplicate keys are errors)."""
    try:
        return dict(read_yaml(path))
    except ConfigError as exc:
        raise CameraFileError(str(exc)) from None


def load_rig(path: Path | str = DEFAULT_INTRINSICS_FILE) -> KinectRig:
    """Read a Kinect intrinsics file (schema offboard.camera/1)."""
    p = Path(path)
    d = _load_yaml(p)
    return KinectRig(
        colour=_intrinsics_from(_need(d, "colour", str(p)), f"{p}: colour"),
        depth=_intrinsics_from(_need(d, "depth", str(p)), f"{p}: depth"),
        T_CD=_pose_from(_need(d, "T_colour_depth", str(p)), f"{p}: T_colour_depth"),
        depth_min_m=float(d.get("depth_min_m", 0.5)),
        depth_max_m=float(d.get("depth_max_m", 4.5)),
    )


def save_rig(rig: KinectRig, path: Path | str) -> None:
    data = {
        "schema": "offboard.camera/1",
        "colour": _intrinsics_to(rig.colour),
        "depth": _intrinsics_to(rig.depth),
        "T_colour_depth": {"R": rig.T_CD.R.tolist(), "t": rig.T_CD.t.tolist()},
        "depth_min_m": rig.depth_min_m,
        "depth_max_m": rig.depth_max_m,
    }
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


@dataclass(frozen=True, slots=True)
class Extrinsic:
    """T_LC with how it was obtained."""

    T_LC: Pose
    reprojection_error_px: float = float("nan")
    source: str = ""


def load_extrinsic(path: Path | str = DEFAULT_EXTRINSIC_FILE) -> Extrinsic:
    """Read a camera-to-lab extrinsic file (schema offboard.extrinsic/1)."""
    p = Path(path)
    d = _load_yaml(p)
    return Extrinsic(
        T_LC=_pose_from(_need(d, "T_lab_camera", str(p)), f"{p}: T_lab_camera"),
        reprojection_error_px=float(d.get("reprojection_error_px", float("nan"))),
        source=str(d.get("source", "")),
    )


def save_extrinsic(ext: Extrinsic, path: Path | str) -> None:
    data = {
        "schema": "offboard.extrinsic/1",
        "T_lab_camera": {"R": ext.T_LC.R.tolist(), "t": ext.T_LC.t.tolist()},
        "reprojection_error_px": float(ext.reprojection_error_px),
        "source": ext.source,
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
