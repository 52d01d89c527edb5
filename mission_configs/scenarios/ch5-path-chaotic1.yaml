# Chapter 5 (section 5.8): the piecewise cubic path (with the continuity offsets of DESIGN 4)
# under Chaotic 1 (eq. 5.109-5.110); SMC + NDO, observers initialised at 0.45 (Tables 5.1-5.4).
schema: offboard.scenario/1
description: "Thesis ch. 5: piecewise path of section 5.8 under Chaotic 1 (eq. 5.109-5.110) (smc + ndo)"
vehicle: {file: s500, layout: plus}
trajectory: {type: ch5_path}
disturbance: {type: chaotic, variant: 1}     # eq. 5.109-5.110, phases in radians
duration_s: 80
start_hover: true                     # rotors at hover at t = 0, as in the thesis' runs
floor: false                          # the thesis' simulations have no floor: the path starts at
                                      # z = 0 and is flown from the first instant (with a floor the
                                      # observers would learn its reaction during a ~3.5 s ground phase)
rate_hz: 1000
inner_rate_hz: 1000
sensing: {kind: ideal}
controller: smc
observer: ndo
gains: thesis
observer_d0: 0.45
seed: 1
metrics_from_s: 5.0
