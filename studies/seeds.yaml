# The paper's white-noise runs of both controllers over 20 noise seeds (docs/model.md §5).
# bounded-force sweep --study studies/seeds.yaml --out studies_results/seeds
set:
  noise.kind: white
axes:
  - key: controller
    values: [gsf, ref17]
  - key: noise.seed
    start: 0
    stop: 20
figures: [force_error_l2_ss, force_error_l2_ts, position_error_l2_ts, commanded_torque_linf_2,
          commanded_torque_linf_3, applied_torque_linf_3]
