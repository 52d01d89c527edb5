# Flight-like: take off from the floor to 1 m, hover, land; X layout, 100 Hz outer / 250 Hz inner
# (the companion's loop rate and the autopilot's), the PX4-style cascade PID.
schema: offboard.scenario/1
description: "Take-off to 1 m, hover 10 s, land (pid, X layout, 100/250 Hz)"
vehicle: s500                          # X layout, as the S500 flies
trajectory:
  type: sequence
  segments:
    - {type: takeoff, p0: [0.0, 0.0, 0.0], altitude_m: 1.0, duration_s: 4.0}
    - {type: hover, duration_s: 10.0}
    - {type: landing, duration_s: 4.0}
    - {type: hover}                    # rest on the floor
duration_s: 22
rate_hz: 100
inner_rate_hz: 250
sensing: {kind: ideal}
controller: pid
observer: none
gains: thesis
seed: 1
metrics_from_s: 5.0
