# A square of minimum-jerk legs through waypoints at 1 m, then a horizontal line there and back.
schema: offboard.mission/1
name: square
takeoff: {altitude_m: 1.0, duration_s: 4.0}
landing: {duration_s: 4.0}
tolerances: {tracking_m: 0.3, end_m: 0.1}
segments:
  - name: square
    trajectory:
      type: waypoints
      points: [[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [0.5, 0.5, 1.0], [0.0, 0.5, 1.0], [0.0, 0.0, 1.0]]
      segment_s: 4.0
  - name: line
    trajectory: {type: line, p0: [0.0, 0.0, 1.0], p1: [-0.5, 0.0, 1.0], period_s: 8.0, cycles: 1}
