<!-- A seven-joint arm with gravity, for learning a subset of its joints while the plant holds
     the others (issue 28): base yaw, shoulder pitch, upper-arm roll, elbow pitch, forearm
     roll, wrist pitch, wrist roll. Pitch hinges turn about -y (a positive angle lifts the
     link towards +z), roll hinges about the link's own axis (+x), the yaw about +z; angle 0
     everywhere: the arm stretched out horizontally along +x. Links 0.3 m (the wrist 0.15 m);
     masses 1.2, 1.0, 0.8, 0.6, 0.4, 0.3, 0.2 kg. Motors (gear x ctrlrange): 6, 6, 2, 4, 1.5,
     1.5, 0.5 N m. With the rolls and the yaw held at 0 the three pitch joints move the arm
     in the vertical plane, like the three-link arm: the keyframe "goal" puts the upper arm
     up, the forearm horizontal and the hand up; "home" hangs at rest. Written for
     delay_rl_ros; plausible for a small arm, not measured on one. -->
<mujoco model="seven_joint_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.5 0.6 0.8 1"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0">
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="0.2"/>
      <inertial pos="0 0 0" mass="1.2" diaginertia="0.01 0.01 0.01"/>
      <body name="upper_arm" pos="0 0 0">
        <joint name="shoulder_pitch" type="hinge" axis="0 -1 0" damping="0.08"/>
        <inertial pos="0.15 0 0" mass="1.0" diaginertia="0.0075 0.0075 0.0075"/>
        <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.025"/>
        <body name="upper_arm_outer" pos="0.15 0 0">
          <joint name="upper_arm_roll" type="hinge" axis="1 0 0" damping="0.05"/>
          <inertial pos="0.075 0 0" mass="0.8" diaginertia="0.004 0.004 0.004"/>
          <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.022"/>
          <body name="forearm" pos="0.15 0 0">
            <joint name="elbow_pitch" type="hinge" axis="0 -1 0" damping="0.04"/>
            <inertial pos="0.15 0 0" mass="0.6" diaginertia="0.0045 0.0045 0.0045"/>
            <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.02"/>
            <body name="forearm_outer" pos="0.15 0 0">
              <joint name="forearm_roll" type="hinge" axis="1 0 0" damping="0.03"/>
              <inertial pos="0.075 0 0" mass="0.4" diaginertia="0.002 0.002 0.002"/>
              <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.018"/>
              <body name="hand" pos="0.15 0 0">
                <joint name="wrist_pitch" type="hinge" axis="0 -1 0" damping="0.02"/>
                <inertial pos="0.075 0 0" mass="0.3" diaginertia="0.0015 0.0015 0.0015"/>
                <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.015"/>
                <body name="fingers" pos="0.1 0 0">
                  <joint name="wrist_roll" type="hinge" axis="1 0 0" damping="0.01"/>
                  <inertial pos="0.025 0 0" mass="0.2" diaginertia="0.0005 0.0005 0.0005"/>
                  <geom type="box" size="0.025 0.02 0.01" pos="0.025 0 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="base_yaw" ctrllimited="true" ctrlrange="-6 6"/>
    <motor joint="shoulder_pitch" ctrllimited="true" ctrlrange="-6 6"/>
    <motor joint="upper_arm_roll" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="elbow_pitch" ctrllimited="true" ctrlrange="-4 4"/>
    <motor joint="forearm_roll" ctrllimited="true" ctrlrange="-1.5 1.5"/>
    <motor joint="wrist_pitch" ctrllimited="true" ctrlrange="-1.5 1.5"/>
    <motor joint="wrist_roll" ctrllimited="true" ctrlrange="-0.5 0.5"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 -1.5707963267948966 0 0 0 0 0"/>
    <key name="goal" qpos="0 1.5707963267948966 0 -1.5707963267948966 0 1.5707963267948966 0"/>
  </keyframe>
</mujoco>
