<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_sim</name>
  <version>0.1.0</version>
  <description>
    Simulation of Raibert and Brown's (1984) planar one-legged hopper:
    physics core, three-part hopping controller, rosbag writer, CLI and ROS 2 nodes.
  </description>
  <maintainer email="hopper_sim@example.org">hopper_sim developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 runtime (test/test_packaging.py checks this list against the imports) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- launch/hopper.launch.py, run by `ros2 launch` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python libraries (rosdep keys) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- rosbags has no Debian/Ubuntu package: rosdep installs it from PyPI
       through the pip key python3-rosbags-pip. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- zstd for MCAP chunks before Python 3.14's compression.zstd: from PyPI too -->
  <exec_depend>python3-backports-zstd-pip</exec_depend>
  <!-- the MCAP record reader (run/rawbag.py): from PyPI too -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <!-- hopper viz (ros/viz_node.py): the Foxglove WebSocket server, from PyPI too -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <!-- live /tf from the sim (a guarded import: no PyPI wheel, a Jazzy install has it) -->
  <exec_depend>tf2_msgs</exec_depend>
  <!-- progress bars (hopper sweep, run, analyze); hopper sweep's local or remote Dask cluster -->
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-distributed</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- tools/derive_eom.py (test_eom_derivation: the equations of motion re-derived) -->
  <test_depend>python3-sympy</test_depend>
  <!-- test_viz: the URDF read back from a bag (urdf_parser_py is ROS's urdfdom_py;
       yourdfpy's forward kinematics from PyPI) and the Foxglove WebSocket client -->
  <!-- test_analysis builds builtin_interfaces/msg/Time stamps (through rosbags' typestore) -->
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>urdfdom_py</test_depend>
  <test_depend>python3-yourdfpy-pip</test_depend>
  <test_depend>python3-websockets</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
