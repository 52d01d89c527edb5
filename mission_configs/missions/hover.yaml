# Take off to 1 m, hover 10 s at the centre of the lab, land.
schema: offboard.mission/1
name: hover
takeoff: {altitude_m: 1.0, duration_s: 4.0}
landing: {duration_s: 4.0}
tolerances: {tracking_m: 0.3, end_m: 0.1, settle_timeout_s: 5.0}
segments:
  - name: hover
    trajectory: {type: hover, p: [0.0, 0.0, 1.0], duration_s: 10.0}
