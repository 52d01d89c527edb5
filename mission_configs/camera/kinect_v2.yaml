# Kinect v2 intrinsics (schema offboard.camera/1). Defaults close to the factory values that
# iai_kinect2 reports; calibrate your own unit (e.g. iai_kinect2's kinect2_calibration) and
# replace them. Camera frames are OpenCV optical (x right, y down, z forward), pixels and metres.
schema: offboard.camera/1
colour: {width: 1920, height: 1080, fx: 1081.372, fy: 1081.372, cx: 959.5, cy: 539.5,
         dist: [0.0, 0.0, 0.0, 0.0, 0.0]}
depth: {width: 512, height: 424, fx: 365.456, fy: 365.456, cx: 254.878, cy: 205.395,
        dist: [0.0, 0.0, 0.0, 0.0, 0.0]}
# T_colour_depth: p_colour = R p_depth + t (the IR camera sits about 52 mm beside the RGB camera)
T_colour_depth:
  R: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  t: [0.052, 0.0, 0.0]
depth_min_m: 0.5
depth_max_m: 4.5
