<!-- A three-link arm in the vertical plane, with gravity: from hanging at rest, reach a bent
     pose that needs all three joints against gravity, and hold it.
     Hinges about -y; angle 0 points along +x (horizontal), so a positive angle turns +x
     towards +z (up); each joint's angle is relative to its parent link. Hanging at rest is
     joint1 = -pi/2, joint2 = joint3 = 0. The goal pose (keyframe "goal"): the upper arm up
     (joint1 = pi/2), the forearm horizontal (joint2 = -pi/2), the hand up again
     (joint3 = pi/2); holding it takes about 2.2 N m at the shoulder and the elbow.
     Links 0.3 m; masses 1.0, 0.7, 0.4 kg. Torque comes from three motors (gear x ctrlrange):
     4, 3 and 1.5 N m. Stretched out horizontally, gravity pulls the shoulder with about
     7.5 N m, so the arm must swing up rather than lift. Written for delay_rl_ros (issue 28);
     plausible for a small arm, not measured on one. -->
<mujoco model="three_link_vertical_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.8 0.5 0.3 1"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="0.08"/>
      <inertial pos="0.15 0 0" mass="1.0" diaginertia="0.0075 0.0075 0.0075"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
      <body name="link2" pos="0.3 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0" damping="0.04"/>
        <inertial pos="0.15 0 0" mass="0.7" diaginertia="0.0053 0.0053 0.0053"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
        <body name="link3" pos="0.3 0 0">
          <joint name="joint3" type="hinge" axis="0 -1 0" damping="0.02"/>
          <inertial pos="0.15 0 0" mass="0.4" diaginertia="0.003 0.003 0.003"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.015"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="joint1" gear="1" ctrllimited="true" ctrlrange="-4 4"/>
    <motor name="elbow" joint="joint2" gear="1" ctrllimited="true" ctrlrange="-3 3"/>
    <motor name="wrist" joint="joint3" gear="1" ctrllimited="true" ctrlrange="-1.5 1.5"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="-1.5707963267948966 0 0"/>
    <key name="goal" qpos="1.5707963267948966 -1.5707963267948966 1.5707963267948966"/>
  </keyframe>
</mujoco>
