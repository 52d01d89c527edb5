# Geometric inertia model of the thesis (section 2.6.2, eq. 2.35-2.36, Table 2.2).
# `offboard identify geometry mission_configs/bench/s500_geometry.yaml`
schema: offboard.bench.geometry/1
source: "thesis Table 2.2"
m_base_kg: 0.7662
r_base_m: 0.08
h_base_m: 0.085
m_arm_kg: 0.0704
l_arm_m: 0.18        # printed "0.0.18"
m_motor_kg: 0.0766   # with propeller
r_motor_m: 0.014
h_motor_m: 0.03      # NOT in Table 2.2: assumed (2216 motor with propeller hub); adds 2e-5 to Ixx
l_m: 0.225           # h, centre to motor
n_arms: 1            # as printed: the arm terms of eq. 2.35-2.36 appear once (the frame has 4)
n_motors: 4
arm_model: printed  # or offset-rod: rods ending at the motors (lands within 3 % of Table 2.2 with 4 arms)
