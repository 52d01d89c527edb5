# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect: best of 260 trials, cost 0.04520 (trial 0 = thesis: 0.06210)
# search: ch3-circle-gust, sensing kinect, rate 100.0 Hz, 15.0 s, seeds 2, variants 1, structure critical, weights max 0.25 effort 0.02 sat 0.5 feas 5, saturation <= 1 x baseline
schema: offboard.gains/1
description: 'offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect: best of
  260 trials, cost 0.04520 (trial 0 = thesis: 0.06210)'
controller:
  position:
    k1: [2.0137310902905012, 6.251363992602311, 19.805899733393797]
    k2: [0.0137310902905014, 4.251363992602311, 17.805899733393797]
    form: ch3
    max_tilt_rad: 0.6108652381980153
    u_zd_min_m_s2: 0.5
  attitude:
    k1: [7.480278394957369, 7.480278394957369, 7.480278394957369]
    k2: [5.480278394957369, 5.480278394957369, 5.480278394957369]
    a: [1.4560603933761278, 1.4560603933761278, 1.4560603933761278]
    varsigma: 0.05
    filter_rad_s: 25.308112601862153
observer:
  ndo: {l_p: 33.41176219806572, l_theta: 37.43561036452068}
