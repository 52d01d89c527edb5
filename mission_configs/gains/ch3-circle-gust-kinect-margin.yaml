# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect --rate 100 --duration 80 --seeds 2 --sat-limit 1 --near-sat-limit 1: best of 40 trials; held-out (seeds 10000-10004, 80 s): RMS 0.0380 m vs thesis 0.0410 (-7.3 %), saturated ticks 5 vs 1, near-saturation ticks 35 vs 48
schema: offboard.gains/1
controller:
  position:
    k1: [2.147892367859146, 2.03761342318194, 2.329213283505997]
    k2: [0.14789236785914575, 0.03761342318194026, 0.32921328350599705]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [12.725248359850553, 12.725248359850553, 8.631532643531946]
    k2: [10.725248359850553, 10.725248359850553, 6.631532643531946]
    a: [1.2799959216955474, 1.2799959216955474, 0.3684482385695811]
    varsigma: 0.02600859800840377
    filter_rad_s: 40.026335010661946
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
  ndo: {l_p: 15.852735363948387, l_theta: 25.865512847126933}
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}
  kdo: {window_s: 0.1, n_knots: 20, rho: 1.0e-05, eval_point: 1.0, cond_max: 10000000000.0,
    order: 4, min_samples: 21, noise_pos_m: 0.0, noise_att_rad: 0.0, prior_rad_s: 20.0,
    root_max: 20.0, max_gap_frac: 0.25, input_compensation: true, fit_gain_min: 0.9,
    remove_mean: false}
  d0: 0.0
  saturation_m_s2: 20.0
