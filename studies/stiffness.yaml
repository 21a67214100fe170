# Environment stiffness from 500 to 20000 N/m (log-spaced), both controllers, noise-free.
# Does the adaptive stiffness estimate keep 10 N regulated with the torques inside T?
# (theta_hat(0) and M_a of the stiffness components stay Table 1's; M_a6, M_a7 = 2400
# bound the estimate of k_e times the normal's components: a stiffness above ~2770 N/m
# puts the true theta_7 outside M_a7, so Eq. (10) fails there by design of the test.)
axes:
  - key: controller
    values: [gsf, ref17]
  - key: plane.stiffness
    low: 500
    high: 20000
    scale: log
    count: 10
figures: [force_error_l2_ss, final_normal_force, peak_contact_force, commanded_torque_linf_2,
          commanded_torque_linf_3]
