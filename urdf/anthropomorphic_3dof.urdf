<?xml version="1.0"?>
<!-- The 3-DOF anthropomorphic arm of the paper (its Ref. [30]), as fixed by docs/model.md §1.
     Kinematics and gravity are the paper's; masses, centres of mass (each in its own
     link frame), inertias and viscous friction are this project's choice, made so that
     gravity reproduces theta_g = (55.628, 0.273, 1.996, 0.696) N m exactly.
     World z points up; at q = 0 the arm hangs straight down. -->
<robot name="anthropomorphic_3dof">
  <material name="grey"><color rgba="0.55 0.55 0.6 1"/></material>
  <material name="orange"><color rgba="0.95 0.5 0.1 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="red"><color rgba="0.85 0.1 0.1 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.9"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.96" rpy="0 0 0"/>
      <geometry><cylinder radius="0.15" length="0.04"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.7" ixy="0" ixz="0" iyy="0.7" iyz="0" izz="1.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.25"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0 0.0019877675840978596 -0.35682430464540554" rpy="0 0 0"/>
      <mass value="14.0"/>
      <inertia ixx="0.35" ixy="0" ixz="0" iyy="0.35" iyz="0" izz="0.05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.45"/></geometry>
      <material name="blue"/>
    </visual>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0 0.0472986748216106 -0.13564390078151548" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.45"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <!-- Tool point: (0, 0, -a) in link 3. Its sphere is the only collision geometry;
       the plane in diagrams/arm_plant.py is offset by the radius so that the contact
       force depends on the penetration of the tool point itself. -->
  <link name="tool">
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="red"/>
    </visual>
    <collision name="tool_sphere">
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>

  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="50" velocity="100"/>
    <dynamics damping="1.5" friction="0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="150" velocity="100"/>
    <dynamics damping="2.288" friction="0"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 -0.45" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="15" velocity="100"/>
    <dynamics damping="0.175" friction="0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.45" rpy="0 0 0"/>
  </joint>

  <transmission name="transmission1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="motor1"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>

  <transmission name="transmission2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="motor2"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>

  <transmission name="transmission3">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="motor3"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>
