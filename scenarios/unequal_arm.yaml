# The GSF law on a second arm, not the paper's (urdf/unequal_3dof.urdf): a 0.20 m shoulder
# offset, a 0.50 m upper arm and a 0.38 m forearm, other masses, friction and torque
# limits (40, 120, 20) N m, all read from its URDF. Its four gravity parameters are the
# URDF's identifiable ones, with bounds by the rule of gsf.gravity_parameters: urdf
# (README). It starts at the paper's q(0) and presses 10 N into the paper's plane at the
# paper's x_d (20 mm inside the surface).
robot_urdf: unequal_3dof.urdf
q0_deg: [-10.0, 110.0, -75.0]
x_d: [0.307, 0.658, -0.335]
f_d: [0.0, 5.0, -8.66]
t_final: 5.0
controller: gsf
plane:
  origin: [0.5, 0.35, -0.49]
  stiffness: 2000.0
