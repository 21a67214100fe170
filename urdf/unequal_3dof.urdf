<?xml version="1.0"?>
<!-- A second 3-DOF arm, not the paper's: the same joint layout (joint 1 about z, joints
     2 and 3 about x), but a 0.20 m shoulder offset, a 0.50 m upper arm and a 0.38 m
     forearm, other masses, centres of mass (off the link axes), inertias, friction and
     torque limits. It exists to show that the controllers take any 3-DOF arm from its
     URDF (bounded_force/robot_model.py). World z points up; at q = 0 it hangs down. -->
<robot name="unequal_3dof">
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
      <mass value="8.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.9"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.2"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.005 0.012 -0.23" rpy="0 0 0"/>
      <mass value="11.0"/>
      <inertia ixx="0.3" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.04"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.5"/></geometry>
      <material name="blue"/>
    </visual>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0 0.02 -0.17" rpy="0 0 0"/>
      <mass value="2.2"/>
      <inertia ixx="0.035" ixy="0" ixz="0" iyy="0.035" iyz="0" izz="0.006"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.19" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.38"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <!-- Tool point: (0, 0, -0.38) in link 3. Its sphere is the only collision geometry;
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
    <limit effort="40" velocity="100"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="120" velocity="100"/>
    <dynamics damping="1.8" friction="0"/>
  </joint>
  <joint name="joint3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="20" velocity="100"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.38" rpy="0 0 0"/>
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
