<?xml version="1.0"?>
<!--
  xArm6 with a two-finger parallel gripper for MoveBench (ManiSkill 3 / SAPIEN / Pinocchio).

  Written from UFACTORY's published xArm6 kinematics (SPEC section 6): joint origins,
  axes (local z), position and velocity limits, and link masses. Geometry is primitive
  (cylinders and boxes) and the inertias are those of the primitives (uniform density,
  scaled to the published link mass). Gripper: two prismatic fingers, 0 .. 0.043 m each
  (total opening 0 .. 0.086 m as the xArm gripper); q_finger is the distance of the pad's
  inner face from the tool axis. The `tcp` link is 0.17 m beyond the joint6 flange
  along the tool axis, between the finger pads; the fingertips reach 0.18 m.
  Generated once by a small script from the numbers above; see docs/robot.md.
-->
<robot name="movebench_xarm6">
  <material name="white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="dark"><color rgba="0.12 0.12 0.12 1"/></material>

  <!-- base: a 0.13 m pedestal under the joint1 column -->
  <link name="link_base">
    <inertial>
      <origin xyz="0 0 0.065" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.00665438" ixy="0" ixz="0" iyy="0.00665438" iyz="0" izz="0.00570375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.13"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.065" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.13"/></geometry>
    </collision>
  </link>
  <!-- joint1 column up to the shoulder (frame at z = 0.267) -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 -0.046" rpy="0 0 0"/>
      <mass value="2.16"/>
      <inertia ixx="0.00731232" ixy="0" ixz="0" iyy="0.00731232" iyz="0" izz="0.0027"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.046" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.182"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.046" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.182"/></geometry>
    </collision>
  </link>
  <!-- shoulder housing (along the joint2 axis) and upper arm to the elbow -->
  <link name="link2">
    <inertial>
      <origin xyz="0.0176946 -0.0940955 0" rpy="0 0 0"/>
      <mass value="1.71"/>
      <inertia ixx="0.0170263" ixy="0.00278776" ixz="0" iyy="0.00272594" iyz="0" izz="0.0172177"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.02675 -0.14225 0" rpy="0 1.5708 -1.38492"/>
      <geometry><cylinder radius="0.045" length="0.289487"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.02675 -0.14225 0" rpy="0 1.5708 -1.38492"/>
      <geometry><cylinder radius="0.045" length="0.289487"/></geometry>
    </collision>
  </link>
  <!-- elbow housing, elbow offset and forearm (along the joint4 axis) -->
  <link name="link3">
    <inertial>
      <origin xyz="0.0520831 0.0892746 0" rpy="0 0 0"/>
      <mass value="1.384"/>
      <inertia ixx="0.014646" ixy="-0.00314042" ixz="0" iyy="0.0028287" iyz="0" izz="0.0160664"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.03875 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.04" length="0.0775"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.03875 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.04" length="0.0775"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0775 0.15 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.0775 0.15 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision>
  </link>
  <!-- forearm end and wrist housing (along the joint5 axis) -->
  <link name="link4">
    <inertial>
      <origin xyz="0 0 -0.00574609" rpy="0 0 0"/>
      <mass value="1.115"/>
      <inertia ixx="0.00114901" ixy="0" ixz="0" iyy="0.00096306" iyz="0" izz="0.00114311"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.04"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.042" length="0.09"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.042" length="0.09"/></geometry>
    </collision>
  </link>
  <!-- wrist offset to the joint6 axis -->
  <link name="link5">
    <inertial>
      <origin xyz="0.0580621 0.0224379 0" rpy="0 0 0"/>
      <mass value="1.275"/>
      <inertia ixx="0.00165678" ixy="-0.000513173" ixz="0" iyy="0.00145181" iyz="0" izz="0.00218804"/>
    </inertial>
    <visual>
      <origin xyz="0.038 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.038" length="0.076"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.038 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.038" length="0.076"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.076 0.0425 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.038" length="0.085"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.076 0.0425 0" rpy="0 1.5708 1.5708"/>
      <geometry><cylinder radius="0.038" length="0.085"/></geometry>
    </collision>
  </link>
  <!-- flange (tool axis = +z) -->
  <link name="link6">
    <inertial>
      <origin xyz="0 0 -0.006" rpy="0 0 0"/>
      <mass value="0.11"/>
      <inertia ixx="3.89675e-05" ixy="0" ixz="0" iyy="3.89675e-05" iyz="0" izz="7.5295e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.037" length="0.012"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.006" rpy="0 0 0"/>
      <geometry><cylinder radius="0.037" length="0.012"/></geometry>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link_base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.267" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="50" velocity="3.14"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.059" upper="2.0944" effort="50" velocity="3.14"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.0535 -0.2845 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.8" upper="0.19198" effort="32" velocity="3.14"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0775 0.3425 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="32" velocity="3.14"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.69297" upper="3.14159" effort="32" velocity="3.14"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.076 0.097 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="20" velocity="3.14"/>
  </joint>
  <!-- parallel-gripper body, 0.095 m long, fixed to the flange -->
  <link name="gripper_base">
    <inertial>
      <origin xyz="0 0 0.0475" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00129625" ixy="0" ixz="0" iyy="0.00063125" iyz="0" izz="0.001025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0475" rpy="0 0 0"/>
      <geometry><box size="0.06 0.13 0.095"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0475" rpy="0 0 0"/>
      <geometry><box size="0.06 0.13 0.095"/></geometry>
    </collision>
  </link>
  <joint name="gripper_fix" type="fixed">
    <parent link="link6"/>
    <child link="gripper_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- left finger pad: inner face at the joint value from the tool axis -->
  <link name="left_finger">
    <inertial>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="3.07042e-05" ixy="0" ixz="0" iyy="3.17708e-05" iyz="0" izz="2.26667e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.085"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.085"/></geometry>
    </collision>
  </link>
  <joint name="left_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="left_finger"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.043" effort="100" velocity="0.2"/>
  </joint>
  <!-- right finger pad: inner face at the joint value from the tool axis -->
  <link name="right_finger">
    <inertial>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="3.07042e-05" ixy="0" ixz="0" iyy="3.17708e-05" iyz="0" izz="2.26667e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.085"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0.006 0.1375" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.085"/></geometry>
    </collision>
  </link>
  <joint name="right_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="right_finger"/>
    <origin xyz="0 0 0" rpy="0 0 3.14159"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.043" effort="100" velocity="0.2"/>
  </joint>
  <!-- tool centre point: 0.17 m beyond the flange on the tool axis, between the pads -->
  <link name="tcp"/>
  <joint name="tcp_fix" type="fixed">
    <parent link="link6"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.17" rpy="0 0 0"/>
  </joint>
</robot>
