# The digital link of a real arm: the torque sampled every 0.25-2 ms and held, with 0 or 1
# sample of delay (control.sample_period, control.delay_samples), every controller,
# noise-free. Which controllers survive a 1 kHz loop with one sample of delay?
# bounded-force sweep --study studies/rate_delay.yaml --out studies_results/rate_delay
axes:
  - key: controller
    values: [gsf, ref17, osc, qp, qp_dir]
  - key: control.sample_period
    values: [0.00025, 0.0005, 0.001, 0.002]
  - key: control.delay_samples
    values: [0, 1]
figures: [force_error_l2_ss, steady_force_std, peak_u_over_T]
