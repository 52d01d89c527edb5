# offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect --rate 100 --duration 80 --seeds 2 --sat-limit 0 --near-sat-limit 2.5: best of 50 trials (out/tune/k10); held-out (seeds 10000-10004, 80 s): RMS 0.0315 m vs thesis 0.0410 (-23.1 %), saturated ticks 0 vs 1, near-saturation ticks 34 vs 48; seeds 10005-10019: RMS 0.0315 vs 0.0410, saturated 0 vs 1, near 70 vs 81
schema: offboard.gains/1
description: 'offboard tune ch3-circle-gust --controller bsmc --observer ndo --sensing kinect: best of
  50 trials, cost 0.04766 (trial 0 = thesis: 0.06053)'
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
    ff_acc: 0.3
observer:
  ndo: {l_p: 28.77830242506018, l_theta: 27.40607576969546}
