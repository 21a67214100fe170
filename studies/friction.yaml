# Coulomb friction on the plane, mu in {0, 0.1, 0.3, 0.6}, every controller following a line
# target that slides along the plane at 5 cm/s (noise-free). What does friction cost each
# controller in force regulation and tracking?
# bounded-force sweep --study studies/friction.yaml --out studies_results/friction
set:
  target.kind: line
  target.speed: 0.05
  target.direction: [1.0, 0.0, 0.0]
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: plane.friction
    values: [0.0, 0.1, 0.3, 0.6]
figures: [force_error_l2_ss, position_error_l2_ss, final_normal_force, peak_u_over_T]
