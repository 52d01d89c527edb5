# The thesis gains (thesis.yaml) for a vehicle whose attitude loop is PX4 v1.16's factory cascade
# (the px4-sih profile, docs/simulator/px4-sih-profile.md): the position law leads the
# disturbance estimate over the inner loop's lag (offboard.core.controllers.lag,
# docs/design/control.md) and may tilt to PX4's own MPC_TILTMAX_AIR (45 deg).
schema: offboard.gains/1
description: "Thesis Table 3.2 + corrected Table 4.1, inner-loop lag of PX4 SIH"
controller:
  position:
    k1: [2.0313, 2.0313, 2.216]
    k2: [0.0313, 0.0313, 0.216]
    form: ch3
    max_tilt_rad: 0.7853981633974483   # 45 deg
  attitude:
    k1: [12.861, 12.861, 12.861]
    k2: [10.861, 10.861, 10.861]
    a: [0.7, 0.7, 0.7]
  inner_lag:
    delay_s: 0.07        # the attitude step's dead time (calibration table: 0.060 recorded)
    tau_s: 0.07          # its 10-90 % rise of 0.155 s as a first order (rise = 2.2 tau)
    observer_s: 0.0667   # 1 / L_p
    filter_rad_s: 30.0
observer:
  ndo: {l_p: 15.0, l_theta: 20.0}
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}
