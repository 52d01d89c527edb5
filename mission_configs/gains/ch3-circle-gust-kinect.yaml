# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect: best of 156 trials, cost 0.06462 (trial 0 = thesis: 0.07327)
# search: ch3-circle-gust, sensing kinect, rate 100.0 Hz, 20.0 s, seeds 1, variants 1, structure critical, weights max 0.25 effort 0.02 sat 0.5 feas 5, saturation <= 0.8 x baseline, start-up flights 16 x 3 s, warm start out/tune/prev.yaml
schema: offboard.gains/1
description: 'offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect: best of
  156 trials, cost 0.06462 (trial 0 = thesis: 0.07327)'
controller:
  position:
    k1: [2.551342143834053, 2.0222478381935485, 13.634940282568177]
    k2: [0.5513421438340532, 0.022247838193548697, 11.634940282568177]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [6.271776104930918, 6.271776104930918, 6.271776104930918]
    k2: [4.271776104930918, 4.271776104930918, 4.271776104930918]
    a: [2.4702125480784978, 2.4702125480784978, 2.4702125480784978]
    varsigma: 0.05
    filter_rad_s: 26.830603827402154
observer:
  ndo: {l_p: 31.140139012116542, l_theta: 93.33951416469725}
