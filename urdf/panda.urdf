<?xml version="1.0"?>
<!-- The Franka Emika Panda (7 revolute joints) with a sphere-tipped stylus at its flange.
     Kinematics: franka_ros franka_description/robots/common/franka_arm.xacro (joint origins,
     axes, the flange 0.107 m along link 7's z). Limits: franka_description/robots/panda/
     joint_limits.yaml (position, velocity, torque 87 x 4 and 12 x 3 N m). Inertials: franka_ros
     common/inertial.yaml, the identified values of C. Gaz, M. Cognetti, A. Oliva, P. Robuffo
     Giordano, A. De Luca, "Dynamic identification of the Franka Emika Panda robot with retrieval
     of feasible parameters using penalty-based optimization", IEEE RA-L 4(4), 2019 (not Franka's
     official values). Joint damping 0.003 N m s/rad (franka_arm.xacro's <dynamics>). Reflected
     rotor inertia (drake:rotor_inertia, gear ratio 1): Franka's values for the FR-3's drives,
     as Drake's own Panda model carries them (drake manipulation/models/franka_description,
     README "Rotor Inertia and Gear Ratio"; Franka publishes none for the Panda itself).
     Visuals: the coarse self-collision capsules of franka_arm.xacro (not the meshes: see
     docs/arms.md); the same capsules are the links' collision geometry (drake:capsule), which
     touches the surface only where the scenario says plane.links_collide. The tool: a massless
     stylus 0.1 m beyond the flange along its z; the tool point is the centre of its sphere,
     the tool's one collision geometry (as on the paper's arm).
     World z up; the base (link0) at the origin. -->
<robot name="panda" xmlns:drake="http://drake.mit.edu">
  <material name="white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <material name="red"><color rgba="0.85 0.1 0.1 1"/></material>

  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.041018 -0.00014 0.049974" rpy="0 0 0"/>
      <mass value="0.629769"/>
      <inertia ixx="0.00315" ixy="8.2904e-07" ixz="0.00015" iyy="0.00388" iyz="8.2299e-06" izz="0.004285"/>
    </inertial>
    <visual>
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.03"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="-0.06 0 0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="-0.09 0 0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><drake:capsule radius="0.06" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.283"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.05"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.333"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.06" length="0.283"/></geometry>
    </collision>
  </link>
  <link name="panda_link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link3">
    <inertial>
      <origin xyz="2.7518e-02 3.9252e-02 -6.6502e-02" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.07"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.22"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-5.317e-02 1.04419e-01 2.7454e-02" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-1.1953e-02 4.1065e-02 -3.8437e-02" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.21"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.31"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0.08 -0.06"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0.08 -0.2"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.06" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.025" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="panda_link6">
    <inertial>
      <origin xyz="6.0149e-02 -1.4117e-02 -1.0517e-02" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.01"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.07"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="panda_link7">
    <inertial>
      <origin xyz="1.0517e-02 -4.252e-03 6.1597e-02" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.14"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.08"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06"/>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.04" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="panda_link8"/>
  <link name="tool">
    <visual>
      <origin xyz="0 0 -0.05"/>
      <geometry><cylinder radius="0.006" length="0.1"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="red"/>
    </visual>
    <collision name="tool_sphere">
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="87" lower="-2.8973" upper="2.8973" velocity="2.175"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="87" lower="-1.7628" upper="1.7628" velocity="2.175"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="87" lower="-2.8973" upper="2.8973" velocity="2.175"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="87" lower="-3.0718" upper="-0.0698" velocity="2.175"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" lower="-2.8973" upper="2.8973" velocity="2.61"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" lower="-0.0175" upper="3.7525" velocity="2.61"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="12" lower="-2.8973" upper="2.8973" velocity="2.61"/>
    <dynamics damping="0.003" friction="0"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="panda_link8"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
  <transmission name="panda_transmission1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor1"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.605721456"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor2"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.605721456"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission3">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor3"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.462474144"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission4">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint4"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor4"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.462474144"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission5">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint5"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor5"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.205544064"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission6">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint6"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor6"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.205544064"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
  <transmission name="panda_transmission7">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint7"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="panda_motor7"><mechanicalReduction>1</mechanicalReduction>
      <drake:rotor_inertia value="0.205544064"/><drake:gear_ratio value="1.0"/></actuator>
  </transmission>
</robot>
