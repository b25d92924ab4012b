<!-- A two-link arm in the vertical plane, with gravity: swing up and hold.
     Hinges about y; angle 0 points along +x (horizontal), so hanging at rest is
     joint1 = -pi/2 and the upright goal pose is joint1 = +pi/2, joint2 = 0 (not at the wrap
     boundary). Links as in the paper's arm (Sec. IV-B), torque limits 4 and 2 N m: the
     shoulder cannot lift the stretched arm directly (about 7.2 N m of gravity torque when
     horizontal), so it must swing up; the elbow can lift link 2 (1.6 N m). -->
<mujoco model="vertical_two_link_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.8 0.5 0.3 1"/>
  </default>
  <worldbody>
    <!-- joint axis -y: a positive angle turns +x towards +z (up) -->
    <body name="link1" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="0.08"
             actuatorfrclimited="true" actuatorfrcrange="-4 4"/>
      <inertial pos="0.2 0 0" mass="1.25" diaginertia="0.066 0.066 0.066"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"/>
      <body name="link2" pos="0.4 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0" damping="0.02"
               actuatorfrclimited="true" actuatorfrcrange="-2 2"/>
        <inertial pos="0.2 0 0" mass="0.8" diaginertia="0.043 0.043 0.043"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <key name="home" qpos="-1.5707963267948966 0"/>
    <key name="goal" qpos="1.5707963267948966 0"/>
  </keyframe>
</mujoco>
