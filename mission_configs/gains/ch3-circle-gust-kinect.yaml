# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect --rate 100 --duration 80 --seeds 2 --sat-limit 0: trial 33 of 60 (warm-started from a 200-trial 40 s search); held-out (seeds 10000-10004, 80 s): RMS 0.0280 m vs thesis 0.0410 (-31.7 %), saturated ticks 6 vs 1, near-saturation ticks 146 vs 48
schema: offboard.gains/1
controller:
  position:
    k1: [2.086824530737268, 2.022885527979614, 2.125538014342702]
    k2: [0.08682453073726809, 0.02288552797961373, 0.12553801434270173]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [19.369556229018336, 19.369556229018336, 3.3181295807352944]
    k2: [17.369556229018336, 17.369556229018336, 1.3181295807352942]
    a: [1.8608606772233962, 1.8608606772233962, 0.05851046885806839]
    varsigma: 0.0183150823539476
    filter_rad_s: 26.7388983166995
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
  ndo: {l_p: 28.77830242506018, l_theta: 27.40607576969546}
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}
  kdo: {window_s: 0.1, n_knots: 20, rho: 1.0e-05, eval_point: 1.0, cond_max: 10000000000.0,
    order: 4, min_samples: 21, noise_pos_m: 0.0, noise_att_rad: 0.0, prior_rad_s: 20.0,
    root_max: 20.0, max_gap_frac: 0.25, input_compensation: true, fit_gain_min: 0.9,
    remove_mean: false}
  d0: 0.0
  saturation_m_s2: 20.0
