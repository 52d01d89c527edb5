# s500 vehicle parameters. Every number carries its provenance;
# `offboard identify ...` rewrites this file from bench or flight data
# (README section identify).
schema: offboard.vehicle/1
name: "s500"
layout: x
mass_kg: {value: 1.354, source: "weighed (thesis 2.6.1, Table 2.1)"}
inertia_kg_m2: {value: [0.0126, 0.0125, 0.0235], source: "offboard identify pendulum mission_configs/bench/s500_pendulum.yaml: trifilar, eq. 2.34 with T^2, disc-corrected, k from reference body (0.01264, 0.01254, 0.02348; u (1 sigma) = [7.1e-05, 8.4e-05, 1.3e-04]; rounded to the 95 % digit)"}
arm_m: {value: 0.225, source: "thesis 3.8, h"}
rotor_inertia_kg_m2: {value: 3.357e-05, source: "thesis 3.8, J_R"}
gravity_m_s2: {value: 9.81, source: "thesis 3.8"}
thrust_factor: {value: 1.4e-05, source: "DESIGN 3: 10-inch propeller, hover near 486 rad/s (not in the thesis)"}
drag_ratio_m: {value: 0.013856, source: "1/72.17 from the force-torque line, eq. 2.38"}
motor:
  a2: {value: -13.0701, source: "RCbenchmark 1580 fit, eq. 2.37"}
  a1: {value: 227.6249, source: "RCbenchmark 1580 fit, eq. 2.37"}
  a0: {value: 1036.3, source: "RCbenchmark 1580 fit, eq. 2.37"}
  pwm_min_us: {value: 1000.0, source: "PX4 PWM_MAIN_MIN default"}
  pwm_max_us: {value: 2000.0, source: "PX4 PWM_MAIN_MAX default"}
motor_time_constant_s: {value: 0.02, source: "assumed: 2216 KV920 with 10-inch propeller"}
