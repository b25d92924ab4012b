<?xml version="1.0"?>
<!--
  Two-link manipulator of Schuitema et al. 2010 (Sec. IV-B), moving in the horizontal x-y plane
  (no gravity). Values mirror delay_rl_ros/core/envs/two_link_arm.py (ArmParameters, TORQUE_LIMITS,
  VELOCITY_LIMIT), which is what the simulator integrates; this file is for visualisation
  (robot_state_publisher, RViz) and for tools that read the robot description.

  joint1 turns link1 about the base's z axis; joint2 (relative angle) sits at l1 = 0.4 m along
  link1. Centres of mass at c1 = c2 = 0.2 m from each link's joint; izz = I1, I2 about the centre
  of mass (only izz enters the planar dynamics; ixx/iyy are those of a thin rod along x). The
  joints turn freely: the simulator wraps angles to [-pi, pi), hence the position limits.
  Link 2's length (0.4 m) only matters for drawing; the dynamics need c2, not l2.
  Viscous damping b1 = 0.08, b2 = 0.02 N·m·s/rad.
-->
<robot name="two_link_arm">
  <material name="base_grey"><color rgba="0.3 0.3 0.3 1.0"/></material>
  <material name="link1_blue"><color rgba="0.15 0.35 0.8 1.0"/></material>
  <material name="link2_orange"><color rgba="0.9 0.5 0.1 1.0"/></material>

  <link name="base_link">
    <visual>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1.25"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.066" iyz="0" izz="0.066"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.04 0.03"/></geometry>
      <material name="link1_blue"/>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.043" iyz="0" izz="0.043"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.03 0.03"/></geometry>
      <material name="link2_orange"/>
    </visual>
  </link>

  <link name="tool0"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1.5"
           velocity="6.283185307179586"/>
    <dynamics damping="0.08" friction="0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.4 0 0.035" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1.0"
           velocity="6.283185307179586"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>

  <joint name="tool0_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool0"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>
</robot>
