"""Colour-blob detection on synthetic Kinect v2 frames (real OpenCV, real rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from vision.camera import load_extrinsic, load_rig
from vision.detect import ColourSpec, DetectorSpec, MarkerTracker
from vision.frames import Frame
from vision.registration import registered
from vision.synthetic import SceneSpec, SyntheticKinect

RIG = load_rig()
T_LC = load_extrinsic().T_LC


def _distractor_pixels(cam: SyntheticKinect) -> np.ndarray:
    sc = cam.scene
    cx, cy, _ = sc.distractor_centre_L
    sx, sy = sc.distractor_size_m
    corners = np.array([[cx + a * sx / 2, cy + b * sy / 2, 0.0] for a in (-1, 1) for b in (-1, 1)])
    return RIG.colour.project(T_LC.inverse().apply(corners))


def _positions(n: int, seed: int, cam: SyntheticKinect) -> list[np.ndarray]:
    """Marker centres between 1 and 3.5 m from the camera, spread over the field of view,
    above the floor, not overlapping the distractor in the image."""
    rng = np.random.default_rng(seed)
    dis = _distractor_pixels(cam)
    lo, hi = dis.min(axis=0) - 60, dis.max(axis=0) + 60
    out: list[np.ndarray] = []
    while len(out) < n:
        rng_m = rng.uniform(1.0, 3.5)
        d = T_LC.R @ np.array([rng.uniform(-0.55, 0.55), rng.uniform(-0.3, 0.3), 1.0])
        p = T_LC.t + d / np.linalg.norm(d) * rng_m
        if p[2] < 0.15:
            continue
        uv = RIG.colour.project(T_LC.inverse().apply(p))
        if np.all(uv > lo) and np.all(uv < hi):
            continue
        out.append(p)
    return out


@pytest.fixture(scope="module")
def cam() -> SyntheticKinect:
    return SyntheticKinect(RIG, T_LC, SceneSpec(), seed=3)


def test_accuracy_over_range_angle_and_lighting_with_the_distractor(cam: SyntheticKinect) -> None:
    tracker = MarkerTracker(RIG, T_LC)
    errs, misses = [], 0
    pts = _positions(200, 11, cam)
    for i, p in enumerate(pts):
        frame = cam.render(0.37 * i, p)  # lighting gain sweeps its whole range
        det = tracker.process(frame, None if i % 3 == 0 else p + 0.02)
        if not det.ok:
            misses += 1
            continue
        errs.append(np.subtract(det.p_L, p))
    e = np.array(errs)
    rms = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    assert misses <= 2, f"{misses} misses in {len(pts)} frames (need >= 99 % detection)"
    assert rms <= 0.015, f"3-D RMS error {rms * 100:.2f} cm"


def test_error_grows_with_range_but_stays_within_budget(cam: SyntheticKinect) -> None:
    tracker = MarkerTracker(RIG, T_LC)
    ray = T_LC.R @ np.array([0.05, -0.05, 1.0])
    ray /= np.linalg.norm(ray)
    rms = []
    for rng_m in (1.0, 3.5):
        e = []
        for i in range(40):
            p = T_LC.t + ray * rng_m
            det = tracker.process(cam.render(0.1 * i, p), p)
            assert det.ok, det.reason
            e.append(np.subtract(det.p_L, p))
        rms.append(float(np.sqrt(np.mean(np.sum(np.array(e) ** 2, axis=1)))))
    assert rms[0] < rms[1] <= 0.015


def test_the_distractor_alone_is_not_taken_for_the_marker(cam: SyntheticKinect) -> None:
    tracker = MarkerTracker(RIG, T_LC)
    for i in range(10):
        det = tracker.process(cam.render(0.5 * i, np.array([9.0, 9.0, 9.0])))
        assert not det.ok


def test_the_marker_is_found_at_both_ends_of_the_lighting_range() -> None:
    for gain in (0.7, 1.15):
        cam = SyntheticKinect(RIG, T_LC, SceneSpec(lighting_range=(gain, gain)), seed=1)
        det = MarkerTracker(RIG, T_LC).process(cam.render(0.0, np.array([0.4, 0.1, 1.2])))
        assert det.ok, (gain, det.reason)
        assert np.linalg.norm(np.subtract(det.p_L, [0.4, 0.1, 1.2])) < 0.02


def test_motion_blur_keeps_the_fix_within_two_centimetres() -> None:
    cam = SyntheticKinect(RIG, T_LC, SceneSpec(motion_blur=True), seed=2)
    tracker = MarkerTracker(RIG, T_LC)
    p, v = np.array([0.0, 0.0, 1.0]), np.array([1.5, 0.0, 0.5])
    det = tracker.process(cam.render(0.0, p, v))
    assert det.ok, det.reason
    assert np.linalg.norm(np.subtract(det.p_L, p)) < 0.02


def test_roi_tracking_follows_the_marker_and_full_search_recovers_after_a_jump(
    cam: SyntheticKinect,
) -> None:
    tracker = MarkerTracker(RIG, T_LC)
    for i in range(30):
        p = np.array([-0.5 + 0.03 * i, 0.2, 1.0 + 0.01 * i])
        det = tracker.process(cam.render(i / 30, p))
        assert det.ok and (i == 0 or det.used_roi), (i, det.reason)
    jumped = np.array([0.6, -0.4, 0.6])
    first = tracker.process(cam.render(1.0, jumped))  # the ROI misses it: full-frame search
    assert first.ok and not first.used_roi
    assert np.linalg.norm(np.subtract(first.p_L, jumped)) < 0.02


def test_registered_and_raw_depth_give_the_same_position(cam: SyntheticKinect) -> None:
    p = np.array([0.3, 0.2, 1.0])
    f = cam.render(0.0, p)
    a = MarkerTracker(RIG, T_LC).process(f)
    b = MarkerTracker(RIG, T_LC).process(registered(f, RIG))
    assert a.ok and b.ok
    assert np.linalg.norm(np.subtract(a.p_L, b.p_L)) < 0.01


def test_a_hue_range_through_zero_finds_a_red_marker() -> None:
    scene = SceneSpec(marker_bgr=(40, 30, 230), distractor=False)  # red: OpenCV hue near 178
    cam = SyntheticKinect(RIG, T_LC, scene, seed=4)
    spec = DetectorSpec(colour=ColourSpec(hue_lo=170, hue_hi=5))
    det = MarkerTracker(RIG, T_LC, spec).process(cam.render(0.0, np.array([0.0, 0.3, 1.1])))
    assert det.ok, det.reason
    orange = MarkerTracker(RIG, T_LC).process(cam.render(0.0, np.array([0.0, 0.3, 1.1])))
    assert not orange.ok


@pytest.mark.parametrize(
    "frame, why",
    [
        (Frame(0.0, 1, np.zeros((1080, 1920, 3), np.uint8), np.zeros((424, 512), np.uint16)),
         "no marker"),
        (Frame(0.0, 2, np.zeros((0, 0, 3), np.uint8), np.zeros((424, 512), np.uint16)),
         "empty colour"),
        (Frame(0.0, 3, np.zeros((480, 640, 3), np.uint8), np.zeros((424, 512), np.uint16)),
         "expected (1080, 1920)"),
        (Frame(0.0, 4, np.zeros((1080, 1920, 3), np.uint8),
               np.full((424, 512), np.nan, np.float32)), "uint16"),
        (Frame(0.0, 5, np.zeros((1080, 1920), np.uint8), np.zeros((424, 512), np.uint16)),
         "HxWx3"),
        (Frame(float("nan"), 6, np.zeros((1080, 1920, 3), np.uint8),
               np.zeros((424, 512), np.uint16)), "capture time"),
    ],
)
def test_corrupt_frames_are_skipped_with_a_reason(frame: Frame, why: str) -> None:
    det = MarkerTracker(RIG, T_LC).process(frame)
    assert not det.ok
    assert why in det.reason


def test_all_invalid_depth_under_the_marker_is_a_skipped_frame(cam: SyntheticKinect) -> None:
    f = cam.render(0.0, np.array([0.2, 0.0, 1.0]))
    blank = Frame(f.t, f.seq, f.colour_bgr, np.zeros_like(f.depth_mm))
    det = MarkerTracker(RIG, T_LC).process(blank)
    assert not det.ok and "depth" in det.reason


def test_a_marker_in_front_of_the_distractor_is_found_with_a_prediction(
    cam: SyntheticKinect,
) -> None:
    # on the camera ray through the distractor's centre, 1.8 m out: the blobs merge in the image
    target = np.asarray(cam.scene.distractor_centre_L)
    ray = (target - T_LC.t) / np.linalg.norm(target - T_LC.t)
    p = T_LC.t + 1.8 * ray + np.array([0.0, 0.0, 0.02])
    frame = cam.render(0.0, p)
    det = MarkerTracker(RIG, T_LC).process(frame, p + 0.01)
    assert det.ok, det.reason
    assert np.linalg.norm(np.subtract(det.p_L, p)) < 0.02
    # without a prediction the merged blob is not round: skipped rather than misplaced
    blind = MarkerTracker(RIG, T_LC).process(frame)
    assert not blind.ok or np.linalg.norm(np.subtract(blind.p_L, p)) < 0.02
