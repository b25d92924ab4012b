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
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <!-- launch/closed_loop.launch.py imports launch and launch_ros; `ros2 launch` is ros2launch. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <!-- pip only (no rosdep keys on Ubuntu 24.04 Noble): numba (with llvmlite), zstandard,
       lz4 (the mcap package reads lz4-compressed chunks with it), mcap, gymnasium, rosbags
       (sqlite3 bags, message definitions); mcap-ros2-support (tests); ray (optional: the Ray
       backend of experiment and sweep, imported only when asked for); mujoco (optional: the `mujoco`
       plant engine, imported only when that plant is made); foxglove-sdk (the live view's
       WebSocket server, foxglove_node); websockets (the view's front, which also accepts the
       protocol's original name; tests, the foxglove benchmark's client). On an apt-installed Jazzy:
       `pip install -r requirements-runtime.txt` in a venv that sees the system's site packages
       (docs/NODES.md); the full pinned venv: requirements.txt. test/test_dependencies.py keeps
       this file, setup.py and both requirements files in step with the imports. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
