# Flight-like: take off in one corner of the lab box (2 m x 2 m x 2.5 m), a minimum-jerk
# translation across the lab and back, land; X layout, 100 Hz outer / 250 Hz inner, bsmc + ndo.
schema: offboard.scenario/1
description: "Take-off, minimum-jerk translation across the lab and back, land (bsmc + ndo)"
vehicle: s500
trajectory:
  type: sequence
  segments:
    - {type: takeoff, p0: [-0.6, -0.6, 0.0], altitude_m: 1.0, duration_s: 4.0}
    - {type: hover, duration_s: 2.0}
    - {type: min_jerk, p1: [0.6, 0.6, 1.2], duration_s: 6.0}
    - {type: hover, duration_s: 2.0}
    - {type: min_jerk, p1: [-0.6, -0.6, 1.0], duration_s: 6.0}
    - {type: hover, duration_s: 2.0}
    - {type: landing, duration_s: 4.0}
    - {type: hover}
duration_s: 28
rate_hz: 100
inner_rate_hz: 250
sensing: {kind: ideal}
controller: bsmc
observer: ndo
gains: thesis
seed: 1
metrics_from_s: 5.0
