# Chapter 3 circle with 1.5 m tracking and 1.0 m end-point tolerances: for flying a less precise
# controller (the PX4-style pid, as PX4's own position controller flew it on the recorded flights)
# over the whole circle under the gust; the fence still bounds the flight.
schema: offboard.mission/1
name: ch3-circle
takeoff: {altitude_m: 1.0, duration_s: 4.0}
landing: {duration_s: 5.0}
tolerances: {tracking_m: 1.5, end_m: 1.0, settle_timeout_s: 5.0}
segments:
  - name: circle
    trajectory: {type: ch3_circle}
    duration_s: 40.0
    scored: true
