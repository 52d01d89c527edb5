# Chapter 5 (section 5.8): the piecewise-cubic path from the origin up to (0.2, 0.2, 0.2) m and
# around; it takes off by itself, so no separate take-off phase.
schema: offboard.mission/1
name: ch5-path
takeoff: false
landing: {duration_s: 3.0}
tolerances: {tracking_m: 0.3, end_m: 0.08, settle_timeout_s: 5.0}
segments:
  - name: ch5
    trajectory: {type: ch5_path}
    scored: true
