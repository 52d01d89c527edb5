# Camera-to-lab extrinsic T_LC (schema offboard.extrinsic/1): p_L = R p_C + t.
# Nominal mounting (not measured): Kinect at (0, -2.6, 1.3) m looking at (0, 0, 0.9) m.
# `offboard calibrate` rewrites this file with the solved pose and its reprojection error.
schema: offboard.extrinsic/1
T_lab_camera:
  R: [[1.0, 0.0, 0.0],
      [0.0, -0.1520571842539411, 0.9883716976506172],
      [0.0, -0.9883716976506172, -0.1520571842539411]]
  t: [0.0, -2.6, 1.3]
reprojection_error_px: .nan
source: "nominal mounting (not measured)"
