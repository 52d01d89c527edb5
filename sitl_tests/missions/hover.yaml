# The SITL tests' short flight: take off in 3 s, hover 8 s at 1 m, land in 3 s.
schema: offboard.mission/1
name: hover
takeoff: {altitude_m: 1.0, duration_s: 3.0}
landing: {duration_s: 3.0}
tolerances: {tracking_m: 0.3, end_m: 0.1, settle_timeout_s: 5.0}
segments:
  - name: hover
    trajectory: {type: hover, p: [0.0, 0.0, 1.0], duration_s: 8.0}
