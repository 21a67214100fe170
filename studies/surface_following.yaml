# Surface following: the target moves along the plane, on a line at 1 or 2 cm/s (faster, a
# 10 s line leaves the arm's workspace) or around a 5 cm circle at 1, 3 or 10 cm/s; every
# controller, noise-free, 10 s. For the GSF law: does the motion excite its estimates enough
# that theta_hat converges (theta_converged: every non-zero component within 5 % at t_f)?
# bounded-force sweep --study studies/surface_following.yaml --out studies_results/surface_following
set:
  t_final: 10.0
  target.radius: 0.05
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: target
    values: [{kind: line, speed: 0.01}, {kind: line, speed: 0.02}, {kind: circle, speed: 0.01},
             {kind: circle, speed: 0.03}, {kind: circle, speed: 0.1}]
figures: [position_error_l2_ss, force_error_l2_ss, final_normal_force, theta_converged]
