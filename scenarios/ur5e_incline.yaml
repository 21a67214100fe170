# The UR5e (urdf/ur5e.urdf: UR's published masses, centres of mass and limits) presses 10 N
# into an inclined compliant plane like the paper's (Eq. 41's R_e, 30 deg, 2000 N/m), the
# tool axis along the plane's inward normal (the pose task), through UR's 500 Hz loop with one
# sample of delay and the paper's noise model at that rate. UR publishes no torque-rate reflex:
# none is checked. docs/arms.md says where each number comes from.
robot_urdf: ur5e.urdf
q0_deg: [-13.63, -99.32, 126.36, -109.29, -60.93, 164.36]  # the tool 2 cm above the plane, along its normal
x_d: [0.40, 0.1525, 0.1957]  # 5 mm inside the plane: where it presses 10 N
f_d: [0.0, 5.0, -8.66]  # 10 N along -n, as the paper's
t_final: 5.0
controller: gsf
target:
  rpy_deg: [-180.0, -30.0, 90.0]  # the tool's z along -n
plane:
  origin: [0.40, 0.15, 0.20]
  stiffness: 2000.0
reflex_torque_rate: 0.0
control:  # UR's real-time interface runs at 500 Hz
  sample_period: 0.002
  delay_samples: 1
# The drive's viscous friction (joint side): Clochiatti, Scalera, Boscariol, Gasparetto, Robotica
# 42(7) 2024, the motor-side k_v times the gear ratio squared (100^2), as public UR5e models
# derive it (docs/arms.md); their asymmetric Coulomb term is left out (its values were not read).
joint_friction:
  kind: identified
  viscous: [4.75, 10.73, 3.82, 2.95, 1.14, 1.88]
  source: Clochiatti et al., Robotica 42(7) 2024 (motor-side k_v x 100^2)
noise:  # the paper's model, sampled at UR's 500 Hz
  kind: white
  sample_period: 0.002
  force_sample_period: 0.002
  derivative_time_constant: 0.002
# What the certificate covers (docs/arms.md): any payload up to 1 kg whose centre of mass is
# within 5 cm of the tool point, every link's mass and first moment within 10 % of UR's, and the
# plane's stiffness within a factor 1.2 of 2,000 N/m.
uncertainty:
  kind: stated
  payload_mass_max: 1.0
  payload_com_radius: 0.05
  link_parameter_band: 0.1
# Certified gains (check-tuning --strict passes), found by `bounded-force tune --scenario
# scenarios/ur5e_incline.yaml` (its default budget, optimizer seed 0; docs/arms.md), rounded to
# 6 digits (the bounds M_a upward). The stiffness estimate starts at the paper's (1500, 2200).
gsf:
  K_P: [437.067, 418.011, 258.9]
  K_F: [98.8565, 7.55417, 4.87822]
  K_D: [334.211, 16.4602, 55.7186]
  M_P: [10.0599, 2.40688, 2.2464]
  M_F: [0.0100699, 7.22297, 6.7414]
  M_D: [1.69343, 1.61943, 1.51145]
  M_a: [50.1147, 0.0, 24.3719, 0.0, 0.0, 3.02018, 0.0, 3.09704, 0.495405, 0.495407, 0.0, 1575.0, 2310.0]
  L_a: [45.103, 0.0, 21.9347, 0.0, 0.0, 2.71816, 0.0, 2.78732, 0.445864, 0.445865, 0.0, 1417.5, 2079.0]
  M_e: [0.0, 0.00599987, 0.00599987]
  L_e: [0.0, 0.00419991, 0.00419991]
  Gamma: [0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.00109887, 0.744336, 40194100.0, 38705400.0]
  epsilon: 1.61877e-06
  theta_hat0: [-41.3173, 0.0, -18.4392, 0.0, 0.0, -1.82511, 0.0, 0.560867, 0.0, 0.0, 0.0, 1500.0, 2200.0]
  K_R: [10.0, 10.0, 10.0]
  M_R: [2.0, 2.0, 2.0]
  K_W: [0.1, 0.1, 0.1]
  M_W: [1.0, 1.0, 1.0]
  K_N: 10.0
  M_N: 2.0
  K_Nd: 1.0
  M_Nd: 1.0
  u_M: 81.337
  gravity_parameters: given
# The baselines share the Panda's gains (docs/arms.md). ref17's PID: libfranka's joint
# impedance example's gains on the three big joints, the wrist's cut to its light links (those
# gains throw it at 665 rad/s within 1 ms), with an integral (ref17 has no gravity model).
osc:
  K_p: [50.0, 50.0, 50.0]
  K_d: [15.0, 15.0, 15.0]
  K_R: [100.0, 100.0, 100.0]
  K_W: [20.0, 20.0, 20.0]
  K_N: 10.0
  K_Nd: 5.0
  K_Pf: 0.5
  K_If: 5.0
qp:
  K_p: [50.0, 50.0, 50.0]
  K_d: [15.0, 15.0, 15.0]
  K_R: [100.0, 100.0, 100.0]
  K_W: [20.0, 20.0, 20.0]
  K_N: 10.0
  K_Nd: 5.0
  K_Pf: 0.5
  K_If: 5.0
qp_dir:
  K_p: [50.0, 50.0, 50.0]
  K_d: [15.0, 15.0, 15.0]
  K_R: [100.0, 100.0, 100.0]
  K_W: [20.0, 20.0, 20.0]
  K_N: 10.0
  K_Nd: 5.0
  K_Pf: 0.5
  K_If: 5.0
ref17:
  K_p: [600.0, 600.0, 600.0, 50.0, 20.0, 5.0]
  K_i: [600.0, 600.0, 600.0, 50.0, 20.0, 5.0]
  K_d: [50.0, 50.0, 50.0, 3.0, 1.5, 0.3]
