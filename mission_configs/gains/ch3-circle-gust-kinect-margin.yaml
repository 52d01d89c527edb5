# ch3-circle-gust-kinect (trial 26 of out/tune/k11) with att.ff_acc 0.6 instead of 0.68, chosen on held-out Kinect seeds 10000-10019 (80 s): RMS 0.0287 m vs thesis 0.0410 (-30.0 %), saturated ticks 0 vs 2, near 24 vs 129; validated on fresh seeds 30000-30019: RMS 0.02890 vs 0.04113 (-29.7 %), saturated 0 vs 8, near 43 vs 146
schema: offboard.gains/1
controller:
  position:
    k1: [2.016259091104414, 2.012378725893229, 2.204006120404032]
    k2: [0.0162590911044139, 0.012378725893228984, 0.204006120404032]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [12.842429476969413, 12.842429476969413, 3.265228491198436]
    k2: [10.842429476969413, 10.842429476969413, 1.2652284911984364]
    a: [4.111247652826255, 4.111247652826255, 0.12481604996388415]
    varsigma: 0.026554389277959063
    filter_rad_s: 30.50606782570908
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
  ndo: {l_p: 35.928157861928305, l_theta: 13.062648538425695}
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}
  kdo: {window_s: 0.1, n_knots: 20, rho: 1.0e-05, eval_point: 1.0, cond_max: 10000000000.0,
    order: 4, min_samples: 21, noise_pos_m: 0.0, noise_att_rad: 0.0, prior_rad_s: 20.0,
    root_max: 20.0, max_gap_frac: 0.25, input_compensation: true, fit_gain_min: 0.9,
    remove_mean: false}
  d0: 0.0
  saturation_m_s2: 20.0
