"""Camera geometry, camera files, extrinsic calibration and `offboard calibrate`."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from offboard.app import cmd_calibrate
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
    KINECT_V2_COLOUR,
    CameraFileError,
    Extrinsic,
    KinectRig,
    Pose,
    load_extrinsic,
    load_rig,
    look_at,
    save_extrinsic,
    save_rig,
)
from vision.synthetic import SceneSpec, SyntheticKinect


def _rand_pose(rng: np.random.Generator) -> Pose:
    R, _ = cv2.Rodrigues(rng.normal(0, 1, 3))
    return Pose(R, rng.normal(0, 2, 3))


def test_deprojection_round_trip_over_the_image() -> None:
    k = KINECT_V2_COLOUR
    for u, v, z in [(0, 0, 0.5), (1919, 1079, 4.5), (959.5, 539.5, 2.0), (123.4, 987.6, 3.3)]:
        p = k.deproject(u, v, z)
        assert p[2] == z
        assert np.allclose(k.project(p), [u, v], atol=1e-9)


def test_the_principal_point_deprojects_onto_the_optical_axis() -> None:
    p = KINECT_V2_COLOUR.deproject(959.5, 539.5, 2.0)
    assert np.allclose(p, [0.0, 0.0, 2.0])
    right_down = KINECT_V2_COLOUR.deproject(1500, 900, 2.0)
    assert right_down[0] > 0 and right_down[1] > 0  # OpenCV optical: x right, y down


def test_pose_inverse_and_composition_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = _rand_pose(rng), _rand_pose(rng)
        p = rng.normal(0, 3, (5, 3))
        assert np.allclose(a.inverse().apply(a.apply(p)), p)
        assert np.allclose(a.compose(b).apply(p), a.apply(b.apply(p)))


def test_a_bad_rotation_is_refused() -> None:
    with pytest.raises(ValueError, match="rotation"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))


def test_look_at_points_the_optical_axis_at_the_target_with_y_down() -> None:
    T = look_at(np.array([0.0, -2.6, 1.3]), np.array([0.0, 0.0, 0.9]))
    c = T.inverse().apply(np.array([0.0, 0.0, 0.9]))
    assert abs(c[0]) < 1e-12 and abs(c[1]) < 1e-12 and c[2] > 0
    above = T.inverse().apply(np.array([0.0, 0.0, 2.0]))
    assert above[1] < 0  # higher in the lab = up in the image = negative optical y


def test_the_shipped_camera_files_load_and_match_the_kinect_v2() -> None:
    rig = load_rig(DEFAULT_INTRINSICS_FILE)
    assert (rig.colour.width, rig.colour.height) == (1920, 1080)
    assert (rig.depth.width, rig.depth.height) == (512, 424)
    ext = load_extrinsic(DEFAULT_EXTRINSIC_FILE)
    nominal = look_at(np.array([0.0, -2.6, 1.3]), np.array([0.0, 0.0, 0.9]))
    assert pose_difference(ext.T_LC, nominal)[0] < 1e-9
    assert pose_difference(ext.T_LC, nominal)[1] < 1e-6


def test_camera_files_round_trip(tmp_path: Path) -> None:
    rig = KinectRig()
    save_rig(rig, tmp_path / "rig.yaml")
    back = load_rig(tmp_path / "rig.yaml")
    assert back.colour == rig.colour and back.depth == rig.depth
    assert np.allclose(back.T_CD.t, rig.T_CD.t)
    ext = Extrinsic(_rand_pose(np.random.default_rng(1)), 0.25, "test")
    save_extrinsic(ext, tmp_path / "ext.yaml")
    e2 = load_extrinsic(tmp_path / "ext.yaml")
    assert np.allclose(e2.T_LC.R, ext.T_LC.R) and np.allclose(e2.T_LC.t, ext.T_LC.t)
    assert e2.reprojection_error_px == 0.25


def test_a_malformed_camera_file_names_the_file_and_the_key(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"colour": {"width": 1920}, "depth": {}}))
    with pytest.raises(CameraFileError, match=r"bad.yaml: colour: missing key 'height'"):
        load_rig(p)
    p.write_text(yaml.safe_dump({"T_lab_camera": {"R": [[1, 0], [0, 1]], "t": [0, 0, 0]}}))
    with pytest.raises(CameraFileError, match="T_lab_camera"):
        load_extrinsic(p)


def test_solve_pnp_recovers_the_extrinsic_from_noisy_points() -> None:
    rng = np.random.default_rng(2)
    truth = load_extrinsic().T_LC
    P = rng.uniform([-1.5, -1.0, 0.0], [1.5, 1.5, 2.0], (12, 3))
    uv = KINECT_V2_COLOUR.project(truth.inverse().apply(P)) + rng.normal(0, 0.3, (12, 2))
    ext = solve_extrinsic(P, uv, KINECT_V2_COLOUR)
    dt, dr = pose_difference(ext.T_LC, truth)
    assert dt < 0.01 and dr < 0.2
    assert 0.1 < ext.reprojection_error_px < 0.6


def test_too_few_or_bad_points_are_refused() -> None:
    with pytest.raises(CalibrationError, match="at least 4"):
        solve_extrinsic(np.zeros((3, 3)), np.zeros((3, 2)), KINECT_V2_COLOUR)
    with pytest.raises(CalibrationError, match="non-finite"):
        solve_extrinsic(np.full((5, 3), np.nan), np.zeros((5, 2)), KINECT_V2_COLOUR)


def test_chessboard_calibration_round_trip_on_a_rendered_frame() -> None:
    rig = load_rig()
    truth = look_at(np.array([0.3, -2.5, 1.4]), np.array([0.0, 0.1, 0.8]))
    cam = SyntheticKinect(rig, truth, SceneSpec(), seed=5)
    board = BoardSpec()
    img = render_board(cam.render(0.0, np.array([9.0, 9.0, 9.0])).colour_bgr, board,
                       rig.colour, truth)
    ext = board_extrinsic(img, board, rig.colour)
    dt, dr = pose_difference(ext.T_LC, truth)
    assert dt < 0.01 and dr < 0.2
    assert ext.reprojection_error_px < 0.5


def test_a_frame_without_the_board_is_a_clear_error() -> None:
    img = np.full((1080, 1920, 3), 128, np.uint8)
    with pytest.raises(CalibrationError, match="no 9x6 chessboard"):
        board_extrinsic(img, BoardSpec(), KINECT_V2_COLOUR)


def test_colour_markers_at_known_lab_positions_give_the_extrinsic() -> None:
    rig = load_rig()
    truth = load_extrinsic().T_LC
    markers_L = np.array([[-1.0, 0.0, 0.5], [1.0, 0.0, 0.5], [-0.8, 0.5, 1.6], [0.9, 0.6, 1.7],
                          [0.0, -0.5, 1.0], [0.3, 1.0, 0.3]])
    img = None
    for i, m in enumerate(markers_L):
        cam = SyntheticKinect(rig, truth, SceneSpec(distractor=False, lighting=False), seed=i)
        f = cam.render(0.0, m).colour_bgr
        if img is None:
            img = f
        else:  # composite: take every marker's pixels
            hsv = cv2.cvtColor(f, cv2.COLOR_BGR2HSV)
            sel = hsv[..., 1] > 150
            img[sel] = f[sel]
    assert img is not None
    guess = Pose(truth.R, truth.t + np.array([0.05, 0.05, -0.05]))  # the nominal mounting
    ext = markers_extrinsic(img, markers_L, rig.colour, guess)
    dt, dr = pose_difference(ext.T_LC, truth)
    assert dt < 0.02 and dr < 0.5


def test_offboard_calibrate_synthetic_self_check_writes_the_file(tmp_path: Path) -> None:
    p = argparse.ArgumentParser()
    cmd_calibrate.add_arguments(p)
    out = tmp_path / "ext.yaml"
    args = p.parse_args(["--synthetic", "--out", str(out), "--json"])
    assert cmd_calibrate.run(args) == 0
    ext = load_extrinsic(out)
    assert ext.reprojection_error_px < 0.5
    assert ext.source == "synthetic self-check"


def test_offboard_calibrate_points_file(tmp_path: Path) -> None:
    truth = load_extrinsic().T_LC
    rng = np.random.default_rng(4)
    P = rng.uniform([-1.5, -1.0, 0.0], [1.5, 1.5, 2.0], (8, 3))
    uv = KINECT_V2_COLOUR.project(truth.inverse().apply(P))
    pairs = [{"lab": a.tolist(), "pixel": b.tolist()} for a, b in zip(P, uv)]
    src = tmp_path / "pairs.yaml"
    src.write_text(yaml.safe_dump({"pairs": pairs}))
    p = argparse.ArgumentParser()
    cmd_calibrate.add_arguments(p)
    out = tmp_path / "ext.yaml"
    assert cmd_calibrate.run(p.parse_args(["--points", str(src), "--out", str(out)])) == 0
    assert pose_difference(load_extrinsic(out).T_LC, truth)[0] < 1e-4
    bad = tmp_path / "bad.yaml"
    bad.write_text("pairs: [{lab: [0, 0]}]\n")
    assert cmd_calibrate.run(p.parse_args(["--points", str(bad), "--out", str(out)])) == 2
