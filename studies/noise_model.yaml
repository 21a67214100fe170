# The readings docs/model.md §5 leaves open, GSF white-noise runs: force sampled at the
# encoders' 2.5 ms or at 0.5 ms (2 kHz), force noise Gaussian (std 1.5 %) or uniform
# (within +-1.5 %); 5 seeds each. Which comes closest to the paper's WN column
# (force error SS 0.071 N, max |u3| 7.15 N m)?
set:
  noise.kind: white
axes:
  - key: noise.force_sample_period
    values: [0.0025, 0.0005]
  - key: noise.force_distribution
    values: [gaussian, uniform]
  - key: noise.seed
    start: 0
    stop: 5
figures: [force_error_l2_ss, force_error_l2_ts, commanded_torque_linf_3, position_error_l2_ss]
