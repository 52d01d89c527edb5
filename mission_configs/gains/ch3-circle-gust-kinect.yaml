# trial 21 of a local search around the fourth pass's gains with att.ff_acc held at 0.6:
# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect --rate 100 --duration 80
#   --seeds 4 --trials 44 --sat-limit 0 --near-sat-limit 1 --fix att.ff_acc=0.6
#   --around <the fourth pass's gains, ff_acc 0.6> --span 1.4   (out/tune/k12)
# chosen among four trials on held-out Kinect seeds 40000-40019 (80 s): RMS 0.02785 m vs thesis 0.04105
#   (-32.2 %), saturated ticks 3 (1 flight) vs 6 (5 flights), near 102 vs 167;
# validated on fresh seeds 50000-50039: RMS 0.02790 vs 0.04103 (-32.0 %), saturated ticks 1 (1 flight)
#   vs 10 (8 flights), near 134 vs 257, mean rotor-command margin 0.416 vs 0.169 N
schema: offboard.gains/1
description: 'offboard tune ch3-circle-gust (bsmc/ndo, Kinect, 100 Hz): trial 21 of out/tune/k12'
controller:
  position:
    k1: [2.019852004198363, 2.016696096614241, 2.2016414384372527]
    k2: [0.019852004198363186, 0.016696096614241124, 0.2016414384372525]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [15.1174271728678, 15.1174271728678, 3.115204511165813]
    k2: [13.1174271728678, 13.1174271728678, 1.1152045111658129]
    a: [3.949111811215514, 3.949111811215514, 0.11801579100619282]
    varsigma: 0.026055644046766992
    filter_rad_s: 28.085727497436103
    ff_acc: 0.6
  pid:
    pos_p: [0.95, 0.95, 1.0]
    vel_p: [1.8, 1.8, 4.0]
    vel_i: [0.4, 0.4, 2.0]
    vel_d: [0.2, 0.2, 0.0]
    att_p: [6.5, 6.5, 2.8]
    rate_p: [40.0, 40.0, 20.0]
    rate_i: [20.0, 20.0, 10.0]
    rate_d: [0.5, 0.5, 0.0]
    vel_i_limit_m_s2: 3.0
observer:
  ndo: {l_p: 36.01889601031194, l_theta: 17.198413034661947}
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}
  kdo: {window_s: 0.1, n_knots: 20, rho: 1.0e-05, eval_point: 1.0, cond_max: 10000000000.0,
    order: 4, min_samples: 21, noise_pos_m: 0.0, noise_att_rad: 0.0, prior_rad_s: 20.0,
    root_max: 20.0, max_gap_frac: 0.25, input_compensation: true, fit_gain_min: 0.9,
    remove_mean: false}
  d0: 0.0
  saturation_m_s2: 20.0
