# Where to filter a noisy force sensor: a first-order low-pass on the measured force, cut off
# at 200, 50 or 20 Hz or none, under white noise over 10 seeds, every controller.
# bounded-force sweep --study studies/force_filter.yaml --out studies_results/force_filter
set:
  noise.kind: white
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: noise.force_filter_cutoff
    values: [0.0, 200.0, 50.0, 20.0]
  - key: noise.seed
    start: 0
    stop: 10
figures: [force_error_l2_ss, steady_force_std, peak_u_over_T, commanded_torque_linf_3]
