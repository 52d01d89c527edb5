"""Vision benchmarks: detection time (full frame, ROI), accuracy, and the pipeline latency.

``python -m benchmarks vision``. Synthetic Kinect v2 frames (1920x1080 colour, 512x424 depth),
the noise model on, the distractor present.
"""

from __future__ import annotations

import os
import time
from functools import partial
from typing import Any

import numpy as np

from benchmarks.rows import row
from vision.camera import load_extrinsic, load_rig
from vision.detect import MarkerTracker
from vision.estimator import ImuKalmanEstimator
from vision.pipeline import VisionFix, VisionWorker
from vision.synthetic import SceneSpec, SyntheticKinect
from vision.transport import FrameClient, FrameServer

CMD = "python -m benchmarks vision"
_row = partial(row, CMD)


def _positions(n: int, seed: int) -> list[np.ndarray]:
    T = load_extrinsic().T_LC
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        d = T.R @ np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.25, 0.25), 1.0])
        p = T.t + d / np.linalg.norm(d) * rng.uniform(1.0, 3.5)
        if p[2] > 0.3:
            out.append(p)
    return out


def _median_ms(fn: Any, n: int, clock: Any = time.perf_counter) -> float:
    ts = []
    for _ in range(n):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return 1000.0 * float(np.median(ts))


def _wall_and_cpu(fn: Any, n: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this thread (the latter is what the work costs
    when other jobs share the 2 cores)."""
    return _median_ms(fn, n), _median_ms(fn, n, time.thread_time)


def _detection_times(
    tracker: MarkerTracker, cam: SyntheticKinect, pts: list[np.ndarray]
) -> dict[str, float]:
    """Median wall and CPU times of the detector (full frame, ROI), the tracker, the renderer."""
    frames = [cam.render(0.3 * i, p) for i, p in enumerate(pts)]
    blobs = [tracker.detect_blob_full(f.colour_bgr) for f in frames]
    full = np.array([_wall_and_cpu(lambda f=f: tracker.detect_blob_full(f.colour_bgr), 7)
                     for f in frames[:30]])
    roi = np.array([
        _wall_and_cpu(lambda f=f, b=b: tracker.detect_blob_roi(f.colour_bgr, b), 21)
        for f, b in zip(frames[:30], blobs[:30]) if b is not None
    ])
    out = {
        "full_ms": float(np.median(full[:, 0])),
        "full_cpu": float(np.median(full[:, 1])),
        "roi_ms": float(np.median(roi[:, 0])),
        "roi_cpu": float(np.median(roi[:, 1])),
        "load": os.getloadavg()[0],
    }
    out["proc_ms"] = float(np.median([_median_ms(lambda f=f, p=p: tracker.process(f, p), 5)
                                      for f, p in zip(frames[:30], pts[:30])]))
    out["render_ms"] = _median_ms(lambda: cam.render(0.0, pts[0]), 30)
    return out


def _accuracy(rig: Any, T_LC: Any, cam: SyntheticKinect) -> tuple[float, float]:
    """RMS position error (cm) and detection rate (%), 1-3.5 m, lighting sweeping, distractor
    present."""
    errs, miss = [], 0
    tr = MarkerTracker(rig, T_LC)
    acc_pts = _positions(400, 3)
    for i, p in enumerate(acc_pts):
        det = tr.process(cam.render(0.37 * i, p), None if i % 4 == 0 else p)
        if det.ok:
            errs.append(np.subtract(det.p_L, p))
        else:
            miss += 1
    rms_cm = 100.0 * float(np.sqrt(np.mean(np.sum(np.square(errs), axis=1))))
    return rms_cm, 100.0 * (1.0 - miss / len(acc_pts))


def _pipeline(rig: Any, T_LC: Any, p0: np.ndarray) -> tuple[list[float], int, int]:
    """Frame published -> loopback transport -> detection -> estimator updated: the latencies
    (s), the frames skipped (newest only) and the frames torn or undetected."""
    lat: list[float] = []
    est = ImuKalmanEstimator()
    est.reset(0.0, tuple(p0))
    sent: dict[int, float] = {}

    def on_fix(fix: VisionFix) -> None:
        if fix.ok and fix.p_L is not None:
            est.predict_imu(fix.t_capture, (0.0, 0.0, 0.0))
            est.update_position(fix.t_capture, fix.p_L)
            lat.append(time.monotonic() - sent[fix.seq])

    with FrameServer() as server:
        client = FrameClient(server.port)
        worker = VisionWorker(client, MarkerTracker(rig, T_LC), on_fix=on_fix)
        worker.start()
        traj = SyntheticKinect(rig, T_LC, SceneSpec(), seed=4)
        t0 = time.monotonic()
        for k in range(90):  # 3 s at 30 Hz
            t_cap = t0 + k / 30.0
            while time.monotonic() < t_cap:
                time.sleep(0.001)
            f = traj.render(k / 30.0, np.array([0.5 * np.sin(k / 30), 0.5 * np.cos(k / 30), 1.0]))
            sent[f.seq] = time.monotonic()
            server.publish(f)
        time.sleep(0.2)
        worker.stop()
        skipped, torn, missed = client.skipped, client.torn, worker.frames - worker.detections
        client.close()
    return lat, skipped, torn + missed


def run() -> list[dict[str, Any]]:
    rig, T_LC = load_rig(), load_extrinsic().T_LC
    cam = SyntheticKinect(rig, T_LC, SceneSpec(), seed=1)
    pts = _positions(60, 2)
    d = _detection_times(MarkerTracker(rig, T_LC), cam, pts)
    rms_cm, rate = _accuracy(rig, T_LC, cam)
    lat, skipped, torn_or_missed = _pipeline(rig, T_LC, pts[0])
    lat_ms = 1000.0 * np.array(lat)
    return [
        _row("detect_full_frame_median", d["full_ms"], "ms", "<= 5 ms"),
        _row("detect_roi_median", d["roi_ms"], "ms", "<= 1 ms"),
        _row("detect_full_frame_median_cpu", d["full_cpu"], "ms", "<= 5 ms"),
        _row("detect_roi_median_cpu", d["roi_cpu"], "ms", "<= 1 ms"),
        _row("load_average_1min_during_run", d["load"], ""),
        _row("tracker_process_roi_median (blob + depth + lab)", d["proc_ms"], "ms"),
        _row("synthetic_render_median", d["render_ms"], "ms"),
        _row("position_rms_1_to_3.5m", rms_cm, "cm", "<= 1.5 cm"),
        _row("detection_rate_with_distractor", rate, "%", ">= 99 %"),
        _row("pipeline_latency_median (publish->transport->detect->estimator)",
             float(np.median(lat_ms)), "ms"),
        _row("pipeline_latency_p95", float(np.percentile(lat_ms, 95)), "ms"),
        _row("pipeline_frames_fused", 100.0 * len(lat) / 90.0, "%"),
        _row("pipeline_frames_skipped_newest_only", float(skipped), ""),
        _row("pipeline_frames_torn_or_undetected", float(torn_or_missed), ""),
    ]
