"""``offboard calibrate``: solve and save the camera-to-lab extrinsic T_LC.

Inputs (one of):

  --image IMG --board COLSxROWS --square-m S --board-origin X,Y,Z --board-x-axis X,Y,Z
  --board-y-axis X,Y,Z
      a chessboard at a known lab place (inner corners; origin = the first inner corner)
  --image IMG --markers FILE.yaml
      coloured markers at known lab positions (``points_L: [[x, y, z], ...]``), matched through
      the current extrinsic (--guess) as a rough guess
  --points FILE.yaml
      pairs typed in: ``pairs: [{lab: [x, y, z], pixel: [u, v]}, ...]``
  --synthetic
      self-check: render the board with the synthetic Kinect from a perturbed pose and solve it

Writes ``--out`` (default mission_configs/camera/lab_extrinsic.yaml; nothing for --synthetic
unless --out is given) and prints the pose and the RMS reprojection error (pixels).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping

import cv2
import numpy as np

from offboard.app import args as checks
from offboard.config.errors import ConfigError
from offboard.config.schema import read_yaml
from vision.calibration import (
    BoardSpec,
    CalibrationError,
    board_extrinsic,
    markers_extrinsic,
    pose_difference,
    render_board,
    solve_extrinsic,
)
from vision.camera import (
    DEFAULT_EXTRINSIC_FILE,
    DEFAULT_INTRINSICS_FILE,
    CameraFileError,
    Extrinsic,
    Pose,
    load_extrinsic,
    load_rig,
    save_extrinsic,
)


def _vec(text: str, name: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError as exc:
        raise CalibrationError(f"{name}: {text!r} is not X,Y,Z") from exc
    if len(v) != 3:
        raise CalibrationError(f"{name}: {text!r} needs 3 components")
    if not all(math.isfinite(c) for c in v):
        raise CalibrationError(f"{name}: {text!r} must be finite numbers")
    return (v[0], v[1], v[2])


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--board", metavar="COLSxROWS", help="chessboard inner corners, e.g. 9x6")
    src.add_argument("--markers", metavar="YAML", help="lab positions of coloured markers")
    src.add_argument("--points", metavar="YAML", help="lab point / pixel pairs")
    src.add_argument("--synthetic", action="store_true", help="self-check on a rendered board")
    p.add_argument("--image", help="colour image (PNG/JPG) from the Kinect")
    p.add_argument(
        "--square-m",
        type=checks.real(gt=0.0, le=10.0, unit="m"),
        default=0.08,
        help="chessboard square size (m)",
    )
    p.add_argument("--board-origin", default="-0.4,0,0.4", help="lab X,Y,Z of the first corner")
    p.add_argument("--board-x-axis", default="1,0,0", help="lab direction along a row")
    p.add_argument("--board-y-axis", default="0,0,-1", help="lab direction down a column")
    p.add_argument("--intrinsics", default=str(DEFAULT_INTRINSICS_FILE), help="camera file")
    p.add_argument(
        "--guess",
        default=str(DEFAULT_EXTRINSIC_FILE),
        help="initial extrinsic (markers) / reference pose (synthetic)",
    )
    p.add_argument(
        "--out",
        type=checks.out_file(),
        help=f"extrinsic file to write (default {DEFAULT_EXTRINSIC_FILE})",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _board(args: argparse.Namespace) -> BoardSpec:
    spec = args.board or "9x6"
    try:
        cols, rows = (int(x) for x in spec.lower().split("x"))
    except ValueError as exc:
        raise CalibrationError(f"--board: {spec!r} is not COLSxROWS") from exc
    return BoardSpec(
        cols,
        rows,
        args.square_m,
        _vec(args.board_origin, "--board-origin"),
        _vec(args.board_x_axis, "--board-x-axis"),
        _vec(args.board_y_axis, "--board-y-axis"),
    )


def _image(args: argparse.Namespace) -> np.ndarray:
    if not args.image:
        raise CalibrationError("--image is required with --board and --markers")
    img = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if img is None:
        raise CalibrationError(f"{args.image}: cannot read the image")
    return img


def _yaml(path: str) -> Mapping[str, object]:
    """The strict reader of every config file: duplicate keys are errors naming the key."""
    try:
        return read_yaml(path)
    except ConfigError as exc:
        raise CalibrationError(str(exc)) from None


def solve(args: argparse.Namespace) -> tuple[Extrinsic, dict[str, float]]:
    rig = load_rig(args.intrinsics)
    K = rig.colour
    extra: dict[str, float] = {}
    if args.synthetic:
        from vision.synthetic import SyntheticKinect

        truth = load_extrinsic(args.guess).T_LC
        rv = np.array([0.02, -0.03, 0.01])
        Rp, _ = cv2.Rodrigues(rv)
        true_pose = Pose(truth.R @ Rp, truth.t + np.array([0.05, -0.04, 0.03]))
        cam = SyntheticKinect(rig, true_pose, seed=7)
        frame = cam.render(0.0, np.array([5.0, 5.0, 5.0]))  # marker out of view
        board = _board(args)
        img = render_board(frame.colour_bgr, board, K, true_pose)
        ext = board_extrinsic(img, board, K)
        dt, dr = pose_difference(ext.T_LC, true_pose)
        extra = {"true_pose_error_m": dt, "true_pose_error_deg": dr}
        ext = Extrinsic(ext.T_LC, ext.reprojection_error_px, "synthetic self-check")
        return ext, extra
    if args.board:
        return board_extrinsic(_image(args), _board(args), K), extra
    if args.markers:
        d = _yaml(args.markers)
        pts = np.asarray(d.get("points_L", []), float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise CalibrationError(f"{args.markers}: points_L must be a list of [x, y, z]")
        return markers_extrinsic(_image(args), pts, K, load_extrinsic(args.guess).T_LC), extra
    d = _yaml(args.points)
    pairs = d.get("pairs")
    if not isinstance(pairs, list):
        raise CalibrationError(f"{args.points}: needs 'pairs: [{{lab: [...], pixel: [...]}}]'")
    try:
        lab = np.array([p["lab"] for p in pairs], float)
        pix = np.array([p["pixel"] for p in pairs], float)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{args.points}: bad pair: {exc}") from exc
    return solve_extrinsic(lab, pix, K, f"{len(pairs)} hand-entered pairs"), extra


def run(args: argparse.Namespace) -> int:
    try:
        ext, extra = solve(args)
    except (CalibrationError, CameraFileError) as exc:
        print(f"offboard calibrate: {exc}", file=sys.stderr)
        return 2  # a bad input, like every command's (offboard.app.cli)
    out = args.out or (None if args.synthetic else str(DEFAULT_EXTRINSIC_FILE))
    if out:
        save_extrinsic(ext, out)
    res = {
        "reprojection_error_px": ext.reprojection_error_px,
        "R_lab_camera": ext.T_LC.R.round(6).tolist(),
        "t_lab_camera_m": ext.T_LC.t.round(5).tolist(),
        "source": ext.source,
        "written": out,
        **extra,
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(f"camera position in the lab: {np.round(ext.T_LC.t, 4).tolist()} m")
        print(f"reprojection error (RMS): {ext.reprojection_error_px:.3f} px  [{ext.source}]")
        for k, v in extra.items():
            print(f"{k}: {v:.4g}")
        if out:
            print(f"wrote {out}")
    return 0
