# Chapter 5 (section 5.8): the piecewise-cubic path, from the origin up to (0.2, 0.2, 0.2) m and
# around, flown 0.8 m higher (it starts on the floor: flown as printed, the vehicle would creep
# off the ground at hover thrust and PX4's land detector would call it landed).
schema: offboard.mission/1
name: ch5-path
takeoff: {altitude_m: 0.8, duration_s: 3.0}
landing: {duration_s: 4.0}
tolerances: {tracking_m: 0.3, end_m: 0.08, settle_timeout_s: 5.0}
segments:
  - name: ch5
    trajectory: {type: ch5_path}
    offset_m: [0.0, 0.0, 0.8]
    scored: true
