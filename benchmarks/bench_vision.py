"""Vision benchmarks: detection time (full frame, ROI), accuracy, and the pipeline latency.

``python -m benchmarks vision``. Synthetic Kinect v2 frames (1920x1080 colour, 512x424 depth),
the noise model on, the distractor present.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from vision.camera import load_extrinsic, load_rig
from vision.detect import MarkerTracker
from vision.estimator import ImuKalmanEstimator
from vision.pipeline import VisionFix, VisionWorker
from vision.synthetic import SceneSpec, SyntheticKinect
from vision.transport import FrameClient, FrameServer

CMD = "python -m benchmarks vision"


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


def run() -> list[dict[str, Any]]:
    rig, T_LC = load_rig(), load_extrinsic().T_LC
    cam = SyntheticKinect(rig, T_LC, SceneSpec(), seed=1)
    tracker = MarkerTracker(rig, T_LC)
    pts = _positions(60, 2)
    frames = [cam.render(0.3 * i, p) for i, p in enumerate(pts)]
    blobs = [tracker.detect_blob_full(f.colour_bgr) for f in frames]
    full = np.array([_wall_and_cpu(lambda f=f: tracker.detect_blob_full(f.colour_bgr), 7)
                     for f in frames[:30]])
    roi = np.array([
        _wall_and_cpu(lambda f=f, b=b: tracker.detect_blob_roi(f.colour_bgr, b), 21)
        for f, b in zip(frames[:30], blobs[:30]) if b is not None
    ])
    full_ms, full_cpu = float(np.median(full[:, 0])), float(np.median(full[:, 1]))
    roi_ms, roi_cpu = float(np.median(roi[:, 0])), float(np.median(roi[:, 1]))
    load = os.getloadavg()[0]
    proc_ms = float(np.median([_median_ms(lambda f=f, p=p: tracker.process(f, p), 5)
                               for f, p in zip(frames[:30], pts[:30])]))
    render_ms = _median_ms(lambda: cam.render(0.0, pts[0]), 30)

    # accuracy and detection rate, 1-3.5 m, lighting sweeping, distractor present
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
    rate = 100.0 * (1.0 - miss / len(acc_pts))

    # pipeline latency: frame published -> loopback transport -> detection -> estimator updated
    lat: list[float] = []
    est = ImuKalmanEstimator()
    est.reset(0.0, tuple(pts[0]))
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
    lat_ms = 1000.0 * np.array(lat)
    return [
        {"name": "detect_full_frame_median", "value": full_ms, "unit": "ms", "budget": "<= 5 ms",
         "command": CMD},
        {"name": "detect_roi_median", "value": roi_ms, "unit": "ms", "budget": "<= 1 ms",
         "command": CMD},
        {"name": "detect_full_frame_median_cpu", "value": full_cpu, "unit": "ms",
         "budget": "<= 5 ms", "command": CMD},
        {"name": "detect_roi_median_cpu", "value": roi_cpu, "unit": "ms", "budget": "<= 1 ms",
         "command": CMD},
        {"name": "load_average_1min_during_run", "value": load, "unit": "", "command": CMD},
        {"name": "tracker_process_roi_median (blob + depth + lab)", "value": proc_ms,
         "unit": "ms", "command": CMD},
        {"name": "synthetic_render_median", "value": render_ms, "unit": "ms", "command": CMD},
        {"name": "position_rms_1_to_3.5m", "value": rms_cm, "unit": "cm", "budget": "<= 1.5 cm",
         "command": CMD},
        {"name": "detection_rate_with_distractor", "value": rate, "unit": "%",
         "budget": ">= 99 %", "command": CMD},
        {"name": "pipeline_latency_median (publish->transport->detect->estimator)",
         "value": float(np.median(lat_ms)), "unit": "ms", "command": CMD},
        {"name": "pipeline_latency_p95", "value": float(np.percentile(lat_ms, 95)), "unit": "ms",
         "command": CMD},
        {"name": "pipeline_frames_fused", "value": 100.0 * len(lat) / 90.0, "unit": "%",
         "command": CMD},
        {"name": "pipeline_frames_skipped_newest_only", "value": float(skipped), "unit": "",
         "command": CMD},
        {"name": "pipeline_frames_torn_or_undetected", "value": float(torn + missed),
         "unit": "", "command": CMD},
    ]
