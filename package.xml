<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>delay_rl_ros</name>
  <version>0.1.0</version>
  <description>
    Memoryless TD learning under control delay (dSARSA(lambda), dQ(lambda); Schuitema et al.,
    IROS 2010) as a ROS 2 control stack: two-link arm simulator, delay injection, a learner that
    measures the real control delay, MCAP recording, replay and offline analysis.
  </description>
  <maintainer email="maintainers@delay-rl-ros.org">delay_rl_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>rcl_interfaces</depend>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- launch/closed_loop.launch.py imports launch and launch_ros; `ros2 launch` is ros2launch. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <!-- pip only (no rosdep keys): mcap, gymnasium, rosbags, mcap-ros2-support (tests), ray
       (optional: the Ray backend of experiment and sweep, imported only when asked for), mujoco
       (tests and `delay-rl bench identify`: a plant that is not our own model);
       `pip install -r requirements.txt`. test/test_dependencies.py keeps this file, setup.py
       and requirements.txt in step with the imports. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
