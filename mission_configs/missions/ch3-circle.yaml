# Chapter 3: the circle of eq. 3.83 (radius 0.5 m, 40 s period, 1 m high), one turn.
# The wind gust (eq. 3.83's d1, d2) is the simulated vehicle's business (its --disturbance).
schema: offboard.mission/1
name: ch3-circle
takeoff: {altitude_m: 1.0, duration_s: 4.0}
landing: {duration_s: 5.0}
tolerances: {tracking_m: 0.35, end_m: 0.12, settle_timeout_s: 5.0}
segments:
  - name: circle
    trajectory: {type: ch3_circle}
    duration_s: 40.0
    scored: true
