# The thesis gains: Table 3.2 (controller and NDO) and Table 4.1 as corrected in DESIGN 4
# (STO lambda_p = 15, lambda_Theta = 20, alpha = 15). Fields left out keep the defaults of
# offboard.core.gains.
schema: offboard.gains/1
description: "Thesis Table 3.2 + corrected Table 4.1"
controller:
  position:
    k1: [2.0313, 2.0313, 2.216]      # k_x, k_y, k_z
    k2: [0.0313, 0.0313, 0.216]      # k_xx, k_yy, k_zz (K1 - K2 = 2: critically damped, ch-3 form)
    form: ch3
  attitude:
    k1: [12.861, 12.861, 12.861]     # k_phi, k_theta, k_psi
    k2: [10.861, 10.861, 10.861]     # k_phiphi, k_thetatheta, k_psipsi
    a: [0.7, 0.7, 0.7]               # A_phi, A_theta, A_psi
observer:
  ndo: {l_p: 15.0, l_theta: 20.0}    # L_p, L_Theta (Table 3.2)
  sto: {lambda_p: 15.0, lambda_theta: 20.0, alpha_p: 15.0, alpha_theta: 15.0}   # DESIGN 4
