# Surface following: the target moves along the plane on a line or a circle (radius 5 cm) at
# 1, 3 or 10 cm/s, every controller, noise-free, 10 s. For the GSF law: does the motion excite
# its estimates enough that theta_hat converges (theta_converged: every non-zero component
# within 5 % of the true value at t_f)?
# bounded-force sweep --study studies/surface_following.yaml --out studies_results/surface_following
set:
  t_final: 10.0
  target.radius: 0.05
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: target.kind
    values: [line, circle]
  - key: target.speed
    values: [0.01, 0.03, 0.1]
figures: [position_error_l2_ss, force_error_l2_ss, theta_converged, peak_u_over_T]
