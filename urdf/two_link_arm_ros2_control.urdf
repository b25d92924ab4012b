<?xml version="1.0"?>
<!--
  The two-link arm of Schuitema et al. 2010 (Sec. IV-B) as a ros2_control robot: the same links,
  inertias and limits as two_link_arm.urdf, with continuous joints (the arm turns freely, so
  joint_state_broadcaster reports unwrapped positions: the learner wraps them, see
  core/joint_state_filter.py) and a <ros2_control> system whose joints take an effort command
  and report position and velocity.

  The hardware plugin is mock_components/GenericSystem (it echoes commands into states; useful
  to check a controller configuration without an arm). For a real arm replace the <hardware>
  block with your driver's plugin and its parameters, and keep the interfaces: effort commands
  (effort_controllers/JointGroupEffortController on <controller>/commands), position states
  (velocity states optional: the learner estimates missing ones). Set the driver's own
  command watchdog there (docs/REAL_ARM.md, "What no software can do").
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

  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="1.5"
           velocity="6.283185307179586"/>
    <dynamics damping="0.08" friction="0"/>
  </joint>

  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.4 0 0.035" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="1.0"
           velocity="6.283185307179586"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>

  <joint name="tool0_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool0"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>

  <ros2_control name="TwoLinkArm" type="system">
    <hardware>
      <plugin>mock_components/GenericSystem</plugin>
    </hardware>
    <joint name="joint1">
      <command_interface name="effort">
        <param name="min">-1.5</param>
        <param name="max">1.5</param>
      </command_interface>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="joint2">
      <command_interface name="effort">
        <param name="min">-1.0</param>
        <param name="max">1.0</param>
      </command_interface>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
  </ros2_control>
</robot>
