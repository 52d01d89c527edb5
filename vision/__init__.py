"""Kinect positioning: frame sources, colour-blob tracking, calibration, the Kalman estimator.

Frames (``vision.frames``)
    ``Frame(t, seq, colour_bgr, depth_mm, registered=False)``: ``t`` is the CAPTURE time (s, the
    source's clock), colour 1920x1080x3 uint8 BGR, depth uint16 mm (0 = no reading), 512x424 in
    the depth camera unless ``registered`` (then aligned to the colour image).
    A ``FrameSource`` has ``read(timeout_s) -> Frame | None`` and ``close()``.

Sources
    ``vision.synthetic.SyntheticKinect(rig, T_LC, scene, seed)``: ``render(t, p_marker_L,
    v_marker_L=None) -> Frame`` draws the lab and the drone's marker (a 4 cm orange ball) at a
    lab position, with Kinect v2 intrinsics, range-dependent depth noise, holes, lighting changes,
    a same-colour distractor, optional motion blur (``SceneSpec``). With ``trajectory=t -> p_L``
    and ``rate_hz`` it is also a ``FrameSource``.
    ``vision.recorded.RecordedFrames(folder)`` / ``FrameRecorder(folder).write(frame)``: colour
    PNG + 16-bit depth PNG + ``index.csv`` with timestamps.
    ``vision.live.LiveKinect()``: a real Kinect v2 through pylibfreenect2 (extra ``kinect``);
    raises ``KinectUnavailable`` with what is missing.
    ``vision.registration.register_depth(depth_mm, rig)``: depth aligned to the colour image.

Transport, vehicle -> companion on one machine (``vision.transport``)
    ``FrameServer(port=0)`` (``.port``, ``.publish(frame)``) and ``FrameClient(port)`` (a
    ``FrameSource``: newest frame or None on timeout). Shared memory for the pixels, a loopback
    UDP datagram per frame; no polling.

Detection (``vision.detect``)
    ``MarkerTracker(rig, T_LC, DetectorSpec(colour=ColourSpec(...)))``:
    ``process(frame, predicted_p_L=None) -> Detection`` with ``ok``, ``reason``, ``p_C`` (camera,
    OpenCV optical), ``p_L`` (lab, m) of the marker centre. Never raises on a bad frame.
    ``vision.pipeline.VisionWorker(source, tracker, predictor=None)``: runs it in a thread;
    ``worker.latest.get() -> VisionFix | None`` (``t_capture``, ``p_L``, ``ok``).

Calibration (``vision.camera``, ``vision.calibration``; command ``offboard calibrate``)
    ``load_rig()`` (mission_configs/camera/kinect_v2.yaml), ``load_extrinsic()``
    (mission_configs/camera/lab_extrinsic.yaml, T_LC: p_L = R p_C + t), ``solve_extrinsic``,
    ``board_extrinsic``, ``markers_extrinsic``.

Estimation (``vision.estimator``; the protocol ``offboard.core.estimation.PositionEstimator``)
    ``ImuKalmanEstimator()`` / ``ConstantVelocityEstimator()`` / ``make_estimator("imu"|"cv")``:
    ``reset(t, p_L, v_L)``, ``predict_imu(t, accel_L)`` with
    ``accel_L = accel_lab_from_specific_force(f_B_flu, euler_L, g)``,
    ``update_position(t_capture, p_L) -> bool`` (False: gated), ``estimate(t) -> (p, v, stale)``.
    Pure: every call carries its time. The marker sits above the centre of mass: subtract
    ``R(euler) @ offset_B`` from the fix before ``update_position`` (the simulator uses
    (0, 0, 0.07) m, ``offboard.sim.sensing_vision.KinectSensing.marker_offset_B``).
"""
