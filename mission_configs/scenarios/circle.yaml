# Flight-like: take off, three turns of a 0.5 m circle at 1 m (inside the 2 m x 2 m lab box),
# spun up and down smoothly, land; X layout, 100 Hz outer / 250 Hz inner, bsmc + ndo.
schema: offboard.scenario/1
description: "Take-off, 3 turns of a 0.5 m circle at 1 m (period 12 s), land (bsmc + ndo)"
vehicle: s500
trajectory:
  type: sequence
  segments:
    - {type: takeoff, p0: [0.5, 0.0, 0.0], altitude_m: 1.0, duration_s: 4.0}
    - {type: hover, duration_s: 2.0}
    - {type: circle, center: [0.0, 0.0, 1.0], radius_m: 0.5, period_s: 12.0, cycles: 3, ramp_s: 3.0}
    - {type: hover, duration_s: 2.0}
    - {type: landing, duration_s: 4.0}
    - {type: hover}
duration_s: 52
rate_hz: 100
inner_rate_hz: 250
sensing: {kind: ideal}
controller: bsmc
observer: ndo
gains: thesis
seed: 1
metrics_from_s: 5.0
