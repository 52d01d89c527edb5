"""Camera-to-lab extrinsic T_LC from known lab points (``cv2.solvePnP``).

Three ways to get the 2-D/3-D pairs:

- a chessboard lying at a known place in the lab (:class:`BoardSpec`: inner corners, square
  size, the lab position of the first inner corner and the lab directions of the board's rows
  and columns), found with ``cv2.findChessboardCorners`` and refined to sub-pixel;
- coloured markers at known lab positions, detected as blobs and matched to their lab points
  through a rough initial extrinsic (the nominal mounting) and an optimal assignment;
- pairs typed in by hand (lab point, pixel).

:func:`solve_extrinsic` returns the pose with its RMS reprojection error in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from vision.camera import Extrinsic, Intrinsics, Pose
from vision.detect import ColourSpec, _blobs, _threshold


class CalibrationError(ValueError):
    """Not enough or inconsistent calibration data (the message says what)."""


@dataclass(frozen=True, slots=True)
class BoardSpec:
    cols: int = 9  # inner corners along a row
    rows: int = 6  # inner corners along a column
    square_m: float = 0.08
    origin_L: tuple[float, float, float] = (-0.4, 0.0, 0.4)
    x_axis_L: tuple[float, float, float] = (1.0, 0.0, 0.0)  # along a row (increasing col)
    y_axis_L: tuple[float, float, float] = (0.0, 0.0, -1.0)  # down a column (increasing row)

    def points_L(self) -> np.ndarray:
        """Lab positions (rows*cols, 3) of the inner corners, in OpenCV's order (row-major)."""
        o = np.asarray(self.origin_L, float)
        ex = np.asarray(self.x_axis_L, float)
        ey = np.asarray(self.y_axis_L, float)
        if abs(np.linalg.norm(ex) - 1) > 1e-6 or abs(np.linalg.norm(ey) - 1) > 1e-6:
            raise CalibrationError("board axes must be unit vectors")
        if abs(float(ex @ ey)) > 1e-6:
            raise CalibrationError("board axes must be perpendicular")
        pts = [o + self.square_m * (c * ex + r * ey) for r in range(self.rows)
               for c in range(self.cols)]
        return np.array(pts)


def solve_extrinsic(
    points_L: np.ndarray, pixels: np.ndarray, K: Intrinsics, source: str = ""
) -> Extrinsic:
    """T_LC from >= 4 lab points and their pixels; RMS reprojection error in the result."""
    P = np.asarray(points_L, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if len(P) != len(uv):
        raise CalibrationError(f"{len(P)} lab points but {len(uv)} pixels")
    if len(P) < 4:
        raise CalibrationError(f"need at least 4 point pairs, got {len(P)}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(uv))):
        raise CalibrationError("non-finite calibration data")
    flags = cv2.SOLVEPNP_ITERATIVE if len(P) >= 6 else cv2.SOLVEPNP_EPNP
    ok, rvec, tvec = cv2.solvePnP(P, uv, K.K, K.dist_array, flags=flags)
    if not ok:
        raise CalibrationError("solvePnP found no pose")
    if len(P) >= 4:
        rvec, tvec = cv2.solvePnPRefineLM(P, uv, K.K, K.dist_array, rvec, tvec)
    proj, _ = cv2.projectPoints(P, rvec, tvec, K.K, K.dist_array)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - uv) ** 2, axis=1))))
    R_CL, _ = cv2.Rodrigues(rvec)
    T_CL = Pose(R_CL, tvec.reshape(3))
    # every point must be in front of the camera
    if np.any(T_CL.apply(P)[:, 2] <= 0):
        raise CalibrationError("solved pose puts calibration points behind the camera")
    return Extrinsic(T_CL.inverse(), err, source or f"solvePnP on {len(P)} points")


def find_board(colour_bgr: np.ndarray, board: BoardSpec) -> np.ndarray:
    """Sub-pixel inner corners (rows*cols, 2) of the chessboard, or CalibrationError."""
    gray = cv2.cvtColor(colour_bgr, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows), flags=flags)
    if not found:
        raise CalibrationError(
            f"no {board.cols}x{board.rows} chessboard (inner corners) found in the image"
        )
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
    # row-major like BoardSpec.points_L, possibly from the other end (board_extrinsic resolves it)
    return np.asarray(corners.reshape(-1, 2))


def board_extrinsic(colour_bgr: np.ndarray, board: BoardSpec, K: Intrinsics) -> Extrinsic:
    """Find the board and solve T_LC; the corner order ambiguity (OpenCV may list the grid
    from either end) is resolved by the smaller reprojection error."""
    px = find_board(colour_bgr, board)
    P = board.points_L()
    best: Extrinsic | None = None
    for cand in (px, px[::-1]):
        try:
            e = solve_extrinsic(P, cand, K, f"chessboard {board.cols}x{board.rows}")
        except CalibrationError:
            continue
        if best is None or e.reprojection_error_px < best.reprojection_error_px:
            best = e
    if best is None:
        raise CalibrationError("chessboard found but no consistent pose")
    return best


def detect_marker_pixels(
    colour_bgr: np.ndarray, colour: ColourSpec, min_area_px: float = 30.0
) -> np.ndarray:
    """Centres (N, 2) of every round blob of the given colour."""
    hsv = cv2.cvtColor(colour_bgr, cv2.COLOR_BGR2HSV)
    mask = _threshold(hsv, colour)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k3)
    out = [(b.u, b.v) for b, _ in _blobs(mask, min_area_px) if b.roundness > 0.7]
    return np.array(out, dtype=float).reshape(-1, 2)


def markers_extrinsic(
    colour_bgr: np.ndarray,
    points_L: np.ndarray,
    K: Intrinsics,
    guess_T_LC: Pose,
    colour: ColourSpec | None = None,
    max_match_px: float = 150.0,
) -> Extrinsic:
    """T_LC from coloured markers at known lab positions, matched through a rough guess."""
    P = np.asarray(points_L, float).reshape(-1, 3)
    px = detect_marker_pixels(colour_bgr, colour or ColourSpec())
    if len(px) < 4:
        raise CalibrationError(f"found {len(px)} markers in the image, need at least 4")
    pred = K.project(guess_T_LC.inverse().apply(P))
    cost = np.linalg.norm(pred[:, None, :] - px[None, :, :], axis=-1)
    ri, ci = linear_sum_assignment(cost)
    keep = cost[ri, ci] < max_match_px
    if keep.sum() < 4:
        raise CalibrationError(
            f"only {int(keep.sum())} markers within {max_match_px:.0f} px of where the "
            "initial extrinsic puts them: improve the guess or the marker list"
        )
    return solve_extrinsic(P[ri[keep]], px[ci[keep]], K, f"{int(keep.sum())} colour markers")


def render_board(
    colour_bgr: np.ndarray, board: BoardSpec, K: Intrinsics, T_LC: Pose, px_per_square: int = 40
) -> np.ndarray:
    """Draw the chessboard (with a white border of one square) into a colour image as the
    camera at T_LC would see it; for synthetic calibration runs and tests."""
    n_c, n_r = board.cols + 1, board.rows + 1  # squares
    s = px_per_square
    tex = np.full(((n_r + 2) * s, (n_c + 2) * s), 255, np.uint8)
    for r in range(n_r):
        for c in range(n_c):
            if (r + c) % 2 == 0:
                tex[(r + 1) * s:(r + 2) * s, (c + 1) * s:(c + 2) * s] = 0
    # texture pixel (x, y) -> board coords: corner (0,0) of the inner grid is at (2s, 2s)
    o = np.asarray(board.origin_L, float)
    ex, ey = np.asarray(board.x_axis_L, float), np.asarray(board.y_axis_L, float)
    q = board.square_m

    def lab(x: float, y: float) -> np.ndarray:
        p: np.ndarray = o + ((x - 2 * s) / s) * q * ex + ((y - 2 * s) / s) * q * ey
        return p

    h, w = tex.shape
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32) - 0.5
    corners_L = np.array([lab(x + 0.5, y + 0.5) for x, y in src])
    dst = K.project(T_LC.inverse().apply(corners_L)).astype(np.float32)
    H = cv2.getPerspectiveTransform(src.astype(np.float32), dst)
    out = colour_bgr.copy()
    warped = cv2.warpPerspective(tex, H, (out.shape[1], out.shape[0]), flags=cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.full_like(tex, 255), H, (out.shape[1], out.shape[0]))
    m = cover > 127
    out[m] = np.repeat(warped[m][:, None], 3, axis=1)
    return out


def pose_difference(a: Pose, b: Pose) -> tuple[float, float]:
    """(translation difference m, rotation difference deg) between two poses."""
    dt = float(np.linalg.norm(a.t - b.t))
    c = (np.trace(a.R.T @ b.R) - 1.0) / 2.0
    return dt, math.degrees(math.acos(max(-1.0, min(1.0, c))))
