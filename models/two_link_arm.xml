<!-- The two-link arm of Schuitema et al. 2010, Sec. IV-B (eq. 13), for the MuJoCo plant engine.
     Horizontal plane (no gravity), hinges about z, joint2 relative to link 1, angles 0 along +x.
     Every number repeats delay_rl_ros/core/envs/two_link_arm.py (ArmParameters, TORQUE_LIMITS,
     DEFAULT_MAX_SUBSTEP); test/test_mujoco_plant.py checks that they agree. -->
<mujoco model="two_link_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <!-- RK4 with 10 ms steps: the analytic plant's integrator and sub-step -->
  <option timestep="0.01" integrator="RK4" gravity="0 0 0"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <!-- m1 = 1.25 kg at c1 = 0.2 m, I1 = 0.066 kg m^2 about z; b1 = 0.08 N m s; |tau1| <= 1.5 -->
      <joint name="joint1" type="hinge" axis="0 0 1" damping="0.08"
             actuatorfrclimited="true" actuatorfrcrange="-1.5 1.5"/>
      <inertial pos="0.2 0 0" mass="1.25" diaginertia="0.066 0.066 0.066"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"/>
      <!-- l1 = 0.4 m -->
      <body name="link2" pos="0.4 0 0">
        <!-- m2 = 0.8 kg at c2 = 0.2 m, I2 = 0.043 kg m^2 about z; b2 = 0.02 N m s; |tau2| <= 1 -->
        <joint name="joint2" type="hinge" axis="0 0 1" damping="0.02"
               actuatorfrclimited="true" actuatorfrcrange="-1 1"/>
        <inertial pos="0.2 0 0" mass="0.8" diaginertia="0.043 0.043 0.043"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <!-- goal pose of eq. (14): both angles 0 -->
    <key name="goal" qpos="0 0"/>
  </keyframe>
</mujoco>
