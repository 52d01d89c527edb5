# Chapter 3 (section 3.8): the circle of eq. 3.83 under the wind gust, NDO + backstepping/SMC.
schema: offboard.scenario/1
description: "Thesis ch. 3: circle eq. 3.83 with the wind gust of section 3.8 (bsmc + ndo)"
vehicle: {file: s500, layout: plus}   # the thesis' simulations use the plus layout
trajectory: {type: ch3_circle}        # [0.5 sin(2 pi t/40), 0.5 cos(2 pi t/40), 1], yaw 0
disturbance: {type: gust}             # d1 / m (m/s^2), d2 as rad/s^2 (DESIGN 3.6)
duration_s: 80
initial_state: {p_L: [0.0, 0.5, 1.0]} # hovering at the reference's first point
start_hover: true
rate_hz: 1000
inner_rate_hz: 1000
sensing: {kind: ideal}
controller: bsmc
observer: ndo
gains: thesis
observer_d0: 0.45
seed: 1
metrics_from_s: 5.0
