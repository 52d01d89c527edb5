"""Frame sources and transports: recordings, the loopback shared-memory transport, the live
Kinect's absence, the worker thread and its latest-value holder."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vision.camera import load_extrinsic, load_rig
from vision.detect import MarkerTracker
from vision.frames import Frame, FrameError
from vision.live import KinectUnavailable, LiveKinect
from vision.pipeline import Latest, VisionWorker
from vision.recorded import FrameRecorder, RecordedFrames
from vision.synthetic import SyntheticKinect
from vision.transport import FrameClient, FrameServer, TransportError

RIG = load_rig()
T_LC = load_extrinsic().T_LC


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    cam = SyntheticKinect(RIG, T_LC, seed=9)
    return [cam.render(0.1 + i / 30, np.array([0.1 * i, 0.0, 1.0])) for i in range(3)]


def test_recorder_and_reader_round_trip_bit_exact(tmp_path: Path, frames: list[Frame]) -> None:
    with FrameRecorder(tmp_path / "rec") as rec:
        for f in frames:
            rec.write(f)
    src = RecordedFrames(tmp_path / "rec")
    assert len(src) == 3
    for f in frames:
        g = src.read()
        assert g is not None
        assert g.t == f.t and g.seq == f.seq and g.registered == f.registered
        assert np.array_equal(g.colour_bgr, f.colour_bgr)
        assert np.array_equal(g.depth_mm, f.depth_mm) and g.depth_mm.dtype == np.uint16
    assert src.read() is None


def test_recorded_frames_give_the_same_detection(tmp_path: Path, frames: list[Frame]) -> None:
    with FrameRecorder(tmp_path / "rec") as rec:
        rec.write(frames[1])
    g = RecordedFrames(tmp_path / "rec").read()
    assert g is not None
    a = MarkerTracker(RIG, T_LC).process(frames[1])
    b = MarkerTracker(RIG, T_LC).process(g)
    assert a.ok and b.ok and a.p_L == b.p_L


def test_a_broken_recording_names_the_problem(tmp_path: Path, frames: list[Frame]) -> None:
    with pytest.raises(FrameError, match=r"no index\.csv"):
        RecordedFrames(tmp_path)
    with FrameRecorder(tmp_path / "rec") as rec:
        rec.write(frames[0])
    (tmp_path / "rec" / "depth_000000.png").unlink()
    src = RecordedFrames(tmp_path / "rec")
    with pytest.raises(FrameError, match=r"index.csv:2: cannot read .*depth_000000.png"):
        src.read()


def test_transport_delivers_identical_frames_through_shared_memory(frames: list[Frame]) -> None:
    with FrameServer() as server:
        client = FrameClient(server.port)
        try:
            server.publish(frames[0])
            got = client.read(timeout_s=2.0)
            assert got is not None
            assert got.t == frames[0].t and got.seq == frames[0].seq
            assert np.array_equal(got.colour_bgr, frames[0].colour_bgr)
            assert np.array_equal(got.depth_mm, frames[0].depth_mm)
            # a slow client gets the newest frame and counts what it skipped
            server.publish(frames[1])
            server.publish(frames[2])
            time.sleep(0.05)
            newest = client.read(timeout_s=2.0)
            assert newest is not None and newest.seq == frames[2].seq
            assert client.skipped == 1
            assert client.read(timeout_s=0.05) is None  # nothing new: timeout, not a stale frame
        finally:
            client.close()


def test_a_view_of_the_transport_knows_when_its_slot_is_overwritten(
    frames: list[Frame],
) -> None:
    with FrameServer(slots=3) as server:
        client = FrameClient(server.port)
        try:
            server.publish(frames[0])
            got = client.read_view(timeout_s=2.0)
            assert got is not None
            view, intact = got
            assert view.seq == frames[0].seq and intact()
            assert np.array_equal(view.colour_bgr, frames[0].colour_bgr)  # no copy, same pixels
            del view
            later = Frame(9.0, 99, frames[0].colour_bgr, frames[0].depth_mm)
            for f in (frames[1], frames[2], later):  # round-robin: slot 0 is written again
                server.publish(f)
            assert not intact()  # a detection on those pixels must be dropped
        finally:
            client.close()


def test_transport_to_another_process(frames: list[Frame]) -> None:
    with FrameServer() as server:
        code = (
            "import sys\nfrom vision.transport import FrameClient\n"
            f"c = FrameClient({server.port})\nprint('ready', flush=True)\n"
            "f = c.read(timeout_s=5.0)\n"
            "print(f.seq, int(f.colour_bgr.sum()), int(f.depth_mm.sum()), flush=True)\n"
            "c.close()\n"
        )
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                cwd=str(Path(__file__).resolve().parent.parent))
        try:
            assert proc.stdout is not None
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not server.clients:
                time.sleep(0.02)
            assert proc.stdout.readline().strip() == "ready"
            server.publish(frames[1])
            out = proc.stdout.readline().split()
            assert proc.wait(timeout=20) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    f = frames[1]
    assert out == [str(f.seq), str(int(f.colour_bgr.sum())), str(int(f.depth_mm.sum()))]


def test_transport_without_a_server_is_a_clear_error() -> None:
    with pytest.raises(TransportError, match="no frame server"):
        FrameClient(1, connect_timeout_s=0.3)


def test_transport_refuses_a_frame_of_another_size(frames: list[Frame]) -> None:
    with FrameServer() as server:
        small = Frame(0.0, 0, np.zeros((480, 640, 3), np.uint8), frames[0].depth_mm)
        with pytest.raises(ValueError, match="colour"):
            server.publish(small)


def test_live_kinect_without_the_driver_says_what_is_missing() -> None:
    try:
        import pylibfreenect2  # noqa: F401
    except ImportError:
        with pytest.raises(KinectUnavailable, match="pylibfreenect2"):
            LiveKinect()
    else:  # pragma: no cover - machines with the driver but no device
        with pytest.raises(KinectUnavailable):
            LiveKinect()


def test_latest_holder_keeps_only_the_newest_value() -> None:
    box: Latest[int] = Latest()
    assert box.get() is None
    for i in range(5):
        box.put(i)
    assert box.get_with_seq() == (4, 5)
    t = threading.Thread(target=lambda: (time.sleep(0.05), box.put(9)))
    t.start()
    assert box.wait_newer(5, 5.0) == (9, 6)
    t.join()


class _FlakySource:
    """Synthetic frames, with a corrupt frame and an exception in between."""

    def __init__(self) -> None:
        self.cam = SyntheticKinect(RIG, T_LC, seed=1)
        self.n = 0

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        self.n += 1
        if self.n == 2:
            raise OSError("USB hiccup")
        if self.n == 3:
            return Frame(0.1, 3, np.zeros((10, 10, 3), np.uint8), np.zeros((4, 4), np.uint16))
        if self.n > 8:
            time.sleep(0.01)
            return None
        return self.cam.render(self.n / 30, np.array([0.0, 0.2, 1.0]))

    def close(self) -> None:
        return None


def test_worker_thread_survives_a_broken_source_and_publishes_fixes() -> None:
    src = _FlakySource()
    worker = VisionWorker(src, MarkerTracker(RIG, T_LC))
    worker.start()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and src.n <= 8:
        time.sleep(0.01)
    time.sleep(0.05)
    worker.stop()
    fix = worker.latest.get()
    assert fix is not None and fix.ok and fix.p_L is not None
    assert np.linalg.norm(np.subtract(fix.p_L, [0.0, 0.2, 1.0])) < 0.02
    assert worker.frames == 7 and worker.detections == 6
    assert "USB hiccup" in worker.last_error
    assert not worker.running


def test_synthetic_source_through_the_transport_to_the_worker_end_to_end() -> None:
    def path(t: float) -> tuple[float, float, float]:
        return (0.5 * np.sin(t), 0.5 * np.cos(t), 1.0)

    cam = SyntheticKinect(RIG, T_LC, seed=2, trajectory=path, rate_hz=30.0)
    fixes = []
    with FrameServer() as server:
        client = FrameClient(server.port)
        worker = VisionWorker(client, MarkerTracker(RIG, T_LC), predictor=lambda t: path(t),
                              on_fix=fixes.append)
        worker.start()
        try:
            for _ in range(10):
                frame = cam.read()
                assert frame is not None
                server.publish(frame)
                deadline = time.monotonic() + 5.0
                while time.monotonic() < deadline and len(fixes) < frame.seq + 1:
                    time.sleep(0.002)
        finally:
            worker.stop()
            client.close()
    assert len(fixes) == 10
    for fix in fixes:
        assert fix.ok and fix.p_L is not None
        assert fix.t_capture == pytest.approx(fix.seq / 30.0)
        assert np.linalg.norm(np.subtract(fix.p_L, path(fix.t_capture))) < 0.02
