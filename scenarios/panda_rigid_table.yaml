# The Panda on a rigid table (issue 40): it presses 10 N with a compliant tip sphere on a
# steel-like box table, holds it 2 s, then slides 10 cm along x at 5 cm/s with Coulomb friction
# mu = 0.3 and holds 2 s. Drake's way for real arms: a discrete plant at the 1 kHz control
# period with SAP, hydroelastic contact between the tip (E = 1e8 Pa) and the rigid box, the
# links' capsules colliding with the table too. The link, the drive, the reflexes and the noise
# are panda_table.yaml's. docs/conditions.md ("A rigid table") says where each number comes from.
robot_urdf: panda.urdf
q0_deg: [0.0, -13.62, 0.0, -135.47, 0.0, 121.85, 45.0]  # the tool 2 cm above the pad, pointing down
x_d: [0.4635, 0.0, 0.29975]  # 0.25 mm inside the table: where the tip's mesh carries 10 N (0.246 mm)
f_d: [0.0, 0.0, -10.0]
t_final: 6.0  # 2 s to press, 2 s sliding, 2 s holding (1 s had left the force 0.11 N short once the drive was in)
controller: gsf
target:
  kind: line
  direction: [1.0, 0.0, 0.0]
  speed: 0.05
  start: 2.0
  length: 0.10
  rpy_deg: [180.0, 0.0, -45.0]
plane:  # the table's top face: z = 0.30 m, normal +z; the box spans x 0.2-0.8 m, y -0.4-0.4 m
  origin: [0.5, 0.0, 0.30]
  rotation: [1, 0, 0, 0, 1, 0, 0, 0, 1]
  geometry: box
  box_size: [0.6, 0.8, 0.05]
  contact_model: hydroelastic
  tip_modulus: 1.0e+8
  tip_resolution_hint: 0.002
  friction: 0.3
  links_collide: true
  # The controllers' nominal k: the secant f_d / delta of the tip's law at 10 N on its mesh
  # (arm_plant.tip_contact_at: 0.246 mm deep), where their linear model k delta is exact. The
  # tip's own stiffness there, d f / d delta, is 1.15e5 N/m (2 sqrt(pi E f) = 1.12e5 for the exact
  # sphere). The links touch the table at this k too (point contact).
  stiffness: 40690.0
plant:
  time_step: 0.001
control:
  sample_period: 0.001
  delay_samples: 1
actuator_rate_limit: [1000, 1000, 1000, 1000, 1000, 1000, 1000]
# The Panda's other reflexes (docs/arms.md, Reflexes): its URDF's joint limits; the collision
# thresholds of libfranka's examples (communication_test, the impedance examples) and
# franka_ros's franka_control collision_config, nominal = acceleration phase; libfranka's
# communication_constraints_violation after 20 control samples in a row without a command.
reflexes:
  joint_limits: true
  collision_torque: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]
  collision_force: [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]
  missed_commands: 20
# The drive's joint friction as identified on a Panda: Gaz, Cognetti, Oliva, Robuffo Giordano,
# De Luca, RA-L 4(4) 2019, the parameters of the authors' model code
# (github.com/marcocognetti/FrankaEmikaPandaDynModel, franka_model.h: FI_1, FI_2, FI_3).
joint_friction:
  kind: identified
  sigmoid_amplitude: [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489]
  sigmoid_steepness: [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336]
  sigmoid_offset: [0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526]
  source: Gaz et al., RA-L 2019 (FrankaEmikaPandaDynModel, FrictionTorque.cpp)
noise:
  kind: white
  sample_period: 0.001
  force_sample_period: 0.001
  derivative_time_constant: 0.002
  force_std_floor: 0.05
# What the certificate covers (docs/arms.md, "The uncertainty set"): any payload up to 0.5 kg
# whose centre of mass is within 5 cm of the tool point, every link's mass and first moment
# within 10 % of Gaz et al.'s, and the table's stiffness within a factor 1.2 of plane.stiffness.
uncertainty:
  kind: stated
  payload_mass_max: 0.5
  payload_com_radius: 0.05
  link_parameter_band: 0.1
# panda_table.yaml's certified gains, with the stiffness terms moved to this table's k: the
# stiffness bound M_a, L_a and its start theta_hat0, the deformation bound M_e, L_e (1.2 f_d / k).
# check-tuning --strict passes for them; a collision reflex fires at the impact (docs/conditions.md).
gsf:
  K_P: [95.5739, 70.2857, 413.999]
  K_F: [91.1052, 41.2638, 13.7583]
  K_D: [721.594, 14.803, 50.0263]
  M_P: [1.93983, 4.57148, 1.62599]
  M_F: [0.00194177, 0.00457606, 0.720278]
  M_D: [0.997219, 2.35009, 1.20495]
  M_a: [0.0221466, 35.8249, 7.86529, 0.502841, 5.75005, 20.7494, 0.15971, 0.739716, 2.23393, 2.0234, 0.332011, 0.28179, 0.0, 0.0, 48828.0]
  L_a: [0.0199319, 32.2424, 7.07876, 0.452554, 5.17504, 18.6744, 0.143739, 0.665744, 2.01053, 1.82105, 0.29881, 0.253609, 0.0, 0.0, 43945.2]
  M_e: [0.0, 0.0, 0.000294913]
  L_e: [0.0, 0.0, 0.000206439]
  Gamma: [0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 0.0960544, 1.26141, 1.26141, 65593200.0]
  epsilon: 7.2266e-10
  theta_hat0: [-0.0199339, -30.4536, 6.71159, 0.276908, -4.80769, 16.8799, -0.143753, 0.665811, 1.61833, -0.675249, 0.0758851, -0.0306802, 0.0, 0.0, 40690.0]
  K_R: [20.0, 20.0, 20.0]
  M_R: [0.5, 0.5, 0.5]
  K_W: [2.0, 2.0, 2.0]
  M_W: [0.25, 0.25, 0.25]
  K_N: 10.0
  M_N: 0.15
  K_Nd: 1.0
  M_Nd: 0.1
  u_M: 29.742
  gravity_parameters: given
# The baselines share one set of gains (the shared law of systems/explicit_force.py), chosen
# by hand for the Panda with the GSF's effort (docs/arms.md). ref17's PID: libfranka's joint
# impedance example's stiffness and damping, with an integral (ref17 has no gravity model).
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
  K_p: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
  K_i: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
  K_d: [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0]
