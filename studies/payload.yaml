# A payload the controllers do not know: a point mass of 0 to 2 kg at the tool point, in the
# plant only, every controller, noise-free and with white noise over 10 seeds. Which steady
# force error does the unmodelled weight leave, and does the GSF's adaptation remove it?
# bounded-force sweep --study studies/payload.yaml --out studies_results/payload
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: plant_model.payload_mass
    values: [0.0, 0.5, 1.0, 2.0]
  - key: noise
    values: [{kind: none}, {kind: white, seed: 0}, {kind: white, seed: 1}, {kind: white, seed: 2},
             {kind: white, seed: 3}, {kind: white, seed: 4}, {kind: white, seed: 5}, {kind: white, seed: 6},
             {kind: white, seed: 7}, {kind: white, seed: 8}, {kind: white, seed: 9}]
figures: [force_error_l2_ss, position_error_l2_ss, final_normal_force, peak_u_over_T]
